// The DETR-style detector of known objects (Carion et al. 2020), trained on
// frozen backbone maps:
//
//   map (C, h, w) -> 1x1 projection to d -> + sine position -> encoder x E
//   Q learned queries -> decoder x D over the memory -> shared LayerNorm
//   -> class head (known classes + no-object) and box MLP (3 layers, sigmoid
//      cx, cy, w, h in [0, 1] of the image) at every decoder layer
//
// The set loss (DETR's SetCriterion) per decoder layer, summed over layers
// (the auxiliary losses): Hungarian matching with cost
// −p(class) + 5·L1 + 2·(−GIoU); cross-entropy with no-object weight 0.1
// (normalised by the sum of weights, as PyTorch's weighted mean); L1 and
// 1 − GIoU summed over matched boxes and divided by the number of boxes.
// Normalisers are batch-wide and known before the forward pass, so images
// go forward and backward one at a time.
//
// Denoising training (DN-DETR, Li et al. 2022), when dn_groups > 0: beside
// the matching queries, every ground-truth box enters the decoder in
// dn_groups noised copies (corners moved by up to dn_box_noise of half the
// box's width / height, the label replaced by a random class with
// probability dn_label_noise / 2), with the noised class's learned
// embedding as content, the noised box's centre as position and its logit
// as the anchor; each copy learns to reconstruct its own ground truth
// (class and box, no matching). A self-attention mask keeps the matching
// queries from seeing them and each group from seeing the others.
// Inference has the matching queries alone.
//
// With `focal` (Deformable DETR's and DINO's classification): the class
// head has one sigmoid output per known class and no no-object column; the
// class loss is the sigmoid focal loss (Lin et al. 2017; α 0.25, γ 2) over
// every (query, class) pair, summed and divided by the batch's boxes, and
// the matching's class cost is its positive minus its negative term for the
// target's class. Unmatched queries are negatives of every class, and
// confident wrong ones weigh most, where the softmax's no-object weight of
// 0.1 pushes them all alike.
//
// The detector has an output for each known class (and, with the softmax,
// one for no-object), none for unlabeled objects: unknown and unseen classes
// are background to it.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include "models/nn/attention.h"
#include "models/nn/detection.h"
#include "models/nn/layers.h"
#include "models/perception/detector_loss.h"
#include "models/perception/detector_metrics.h"

namespace zsnav::models {

struct DetectorConfig {
  int channels = 128, map_side = 3;  // the backbone map
  int classes = 20;                  // known classes; the head has classes + 1
  int d = 256, heads = 8, ffn = 512, enc_layers = 2, dec_layers = 2, queries = 16;
  // Anchor queries (after Anchor-DETR/DAB-DETR, with fixed anchors): query q
  // owns a point of a grid of ceil(sqrt(Q)) columns over the image; its positional
  // embedding starts as the sine embedding of that point (in the memory's
  // convention) and its box is sigmoid(z + logit(anchor box)), so each query
  // predicts offsets near its own place. DETR's slow convergence comes
  // largely from queries having to learn where to look; this removes it.
  bool anchors = true;
  int dn_groups = 0;  // denoising groups in training (0: none)
  double dn_box_noise = 0.4, dn_label_noise = 0.2;
  bool focal = false;  // sigmoid focal classification (K outputs) instead of the softmax (K + 1)
  // The finer map (the backbone's layer3: fine_side = r·map_side, r an
  // integer, usually 2). With fine_layers > 0 the last fine_layers decoder
  // layers cross-attend to fine tokens instead of the encoder's memory: a
  // 1x1 projection of the finer map plus the encoder's memory upsampled
  // (nearest, an FPN's top-down path), with sine positions in the queries'
  // convention. A small object covers a fraction of one map cell; its box
  // needs the finer grid. The input row is then the map followed by the
  // finer map (input_size()).
  int fine_channels = 0, fine_side = 0, fine_layers = 0;
  // Iterative box refinement (Deformable DETR's): decoder layer l > 0
  // predicts offsets from layer l − 1's box, sigmoid(z_l + logit(box_{l−1})),
  // instead of from the query's fixed anchor, so each layer corrects the
  // last. refine_detach holds the previous box constant in the gradient, as
  // Deformable DETR does (false: the full gradient, which the gradient check
  // tests; detaching drops exactly that path).
  bool refine = false, refine_detach = true;
};

template <typename S>
class Detector {
 public:
  struct Output {
    std::vector<Mat<S>> logits, boxes;  // per decoder layer; back() is the prediction
    Mat<S> features;  // (Q, d) the last layer's normalised decoder output (Q + denoising rows in training)
  };
  // Denoising queries of one training image (MakeDenoising): per group g and
  // target t, row g·T + t of content (the noised label's embedding),
  // position (sine of the noised centre) and anchor (logit of the noised
  // box), and the self-attention mask over matching + denoising queries.
  struct Denoising {
    int groups = 0, targets = 0;
    std::vector<int> labels;  // the noised label of each row
    Mat<S> content, pos, anchor, mask;
    int rows() const { return groups * targets; }
  };
  // The rows of a batch (ForwardBatch): image b's tokens are memory rows
  // [b·tokens, (b+1)·tokens), its decoder rows [rows[b], rows[b+1]): the Q
  // matching queries, then its denoising rows.
  struct Layout {
    std::vector<Eigen::Index> rows{0};
    std::vector<AttentionBlock<S>> enc, self, cross, cross_fine;
    int images() const { return int(rows.size()) - 1; }
  };
  struct Cache {
    Layout layout;
    typename Linear<S>::Cache proj, fine_proj;
    std::vector<typename TransformerEncoderLayer<S>::Cache> enc;
    std::vector<typename TransformerDecoderLayer<S>::Cache> dec;
    std::vector<typename LayerNorm<S>::Cache> norm;
    std::vector<typename Linear<S>::Cache> cls, b1, b2, b3;
    std::vector<Mat<S>> h1, h2;  // box MLP pre-activations
  };

  Detector() = default;
  Detector(const DetectorConfig& c, pipeline::Rng* rng)
      : cfg_(c),
        proj_(c.channels, c.d, rng),
        norm_(c.d),
        cls_(c.d, c.classes + (c.focal ? 0 : 1), rng),
        b1_(c.d, c.d, rng),
        b2_(c.d, c.d, rng),
        b3_(c.d, 4, rng) {
    for (int i = 0; i < c.enc_layers; ++i) enc_.emplace_back(c.d, c.heads, c.ffn, rng);
    for (int i = 0; i < c.dec_layers; ++i) dec_.emplace_back(c.d, c.heads, c.ffn, rng);
    query_.Init("query_embed.weight", c.queries, c.d);
    for (Eigen::Index i = 0; i < query_.value.size(); ++i) query_.value.data()[i] = S(rng->Normal());
    if (c.dn_groups > 0) {  // drawn after every other weight: dn_groups = 0 gives the same network as before
      label_.Init("label_enc.weight", c.classes, c.d);
      for (Eigen::Index i = 0; i < label_.value.size(); ++i) label_.value.data()[i] = S(rng->Normal());
    }
    if (c.fine_layers > 0) {  // drawn after every other weight, as the denoising embedding
      ZSNAV_CHECK(c.fine_layers <= c.dec_layers && c.fine_channels > 0 && c.map_side > 0 && c.fine_side >= c.map_side &&
                  c.fine_side % c.map_side == 0)
          << "Detector: fine map " << c.fine_channels << "x" << c.fine_side << "² for " << c.fine_layers << " of "
          << c.dec_layers << " decoder layers over a " << c.map_side << "² map";
      fine_proj_ = Linear<S>(c.fine_channels, c.d, rng);
      fine_pos_.resize(c.fine_side * c.fine_side, c.d);
      for (int y = 0; y < c.fine_side; ++y)
        for (int x = 0; x < c.fine_side; ++x)
          EmbedPoint((x + 0.5) / c.fine_side, (y + 0.5) / c.fine_side, fine_pos_.row(y * c.fine_side + x));
    }
    // Focal: every class starts at probability 0.01 (RetinaNet's prior), so
    // the many negatives do not swamp the first steps.
    if (c.focal) cls_.bias.value.setConstant(S(-std::log((1 - 0.01) / 0.01)));
    pos_ = SinePositionEmbedding<S>(c.map_side, c.map_side, c.d / 2);
    anchor_logit_ = Mat<S>::Zero(c.queries, 4);
    if (c.anchors) {
      const int g = int(std::ceil(std::sqrt(double(c.queries)))), rows = (c.queries + g - 1) / g;
      const double logit_wh = Logit(1.0 / g);
      for (int q = 0; q < c.queries; ++q) {
        const double u = ((q % g) + 0.5) / g, v = ((q / g) + 0.5) / rows;
        anchor_logit_(q, 0) = S(Logit(u)), anchor_logit_(q, 1) = S(Logit(v));
        anchor_logit_(q, 2) = anchor_logit_(q, 3) = S(logit_wh);
        EmbedPoint(u, v, query_.value.row(q));
      }
    }
  }
  const DetectorConfig& config() const { return cfg_; }
  int classes() const { return cfg_.classes; }  // known classes
  int outputs() const { return cls_.out(); }    // classes + 1 (no-object), or classes with focal
  int tokens() const { return cfg_.map_side * cfg_.map_side; }
  int fine_tokens() const { return cfg_.fine_layers > 0 ? cfg_.fine_side * cfg_.fine_side : 0; }
  // The values of one image's input row: the map, then the finer map.
  int64_t input_size() const { return int64_t(cfg_.channels) * tokens() + int64_t(cfg_.fine_channels) * fine_tokens(); }

  // Noised copies of `targets` (DN-DETR) from `rng`; none without targets.
  Denoising MakeDenoising(const std::vector<DetTarget>& targets, pipeline::Rng* rng) const;

  // One image: `map` is its channel-major row of C*h*w values (then the
  // finer map's, with fine_layers; input_size() in all). With `dn`,
  // the outputs have the Q matching rows then dn->rows() denoising rows.
  void Forward(const S* map, Output* out, Cache* c, const Denoising* dn = nullptr) const {
    ForwardBatch({map}, out, c, dn ? std::vector<const Denoising*>{dn} : std::vector<const Denoising*>{});
  }

  // B images in one pass: every projection, FFN and head is one GEMM over
  // the batch's rows, attention stays within each image (Layout). `dns` is
  // empty or has one entry per image (null: no denoising rows). Output rows
  // are image-major, as the layout's; `features` has them all.
  void ForwardBatch(const std::vector<const S*>& maps, Output* out, Cache* c,
                    const std::vector<const Denoising*>& dns = {}) const;

  // Gradients of every layer's logits and (post-sigmoid) boxes; accumulates
  // into the parameters. `out` is the Forward's output.
  void Backward(const Output& out, const std::vector<Mat<S>>& dlogits, const std::vector<Mat<S>>& dboxes,
                const Cache& c, const Denoising* dn = nullptr) {
    BackwardBatch(out, dlogits, dboxes, c, dn ? std::vector<const Denoising*>{dn} : std::vector<const Denoising*>{});
  }
  // The same for ForwardBatch (its `dns`).
  void BackwardBatch(const Output& out, const std::vector<Mat<S>>& dlogits, const std::vector<Mat<S>>& dboxes,
                     const Cache& c, const std::vector<const Denoising*>& dns = {});

  // Forward, set loss of every layer, backward, for one image of a batch;
  // returns the last layer's terms (the auxiliary ones are trained too).
  // With dn_groups > 0 and `noise`, the denoising queries are drawn from it
  // and trained too (their loss in the result's `dn`).
  SetLossTerms TrainImage(const S* map, const std::vector<DetTarget>& targets, const SetLossWeights& w, double ce_norm,
                          double num_boxes, pipeline::Rng* noise = nullptr) {
    return TrainBatch({map}, {&targets}, w, ce_norm, num_boxes,
                      noise ? std::vector<pipeline::Rng*>{noise} : std::vector<pipeline::Rng*>{})[0];
  }
  // TrainImage for several images of a batch in one pass (ForwardBatch):
  // the same losses and, up to the order of sums, the same gradients as
  // TrainImage image by image. `noise` is empty or one per image.
  std::vector<SetLossTerms> TrainBatch(const std::vector<const S*>& maps,
                                       const std::vector<const std::vector<DetTarget>*>& targets,
                                       const SetLossWeights& w, double ce_norm, double num_boxes,
                                       const std::vector<pipeline::Rng*>& noise = {});

  void VisitParameters(ParameterVisitor<S>* v, const std::string& p) {
    proj_.VisitParameters(v, Join(p, "input_proj"));
    for (size_t i = 0; i < enc_.size(); ++i)
      enc_[i].VisitParameters(v, Join(p, ("transformer.encoder.layers." + std::to_string(i)).c_str()));
    for (size_t i = 0; i < dec_.size(); ++i)
      dec_[i].VisitParameters(v, Join(p, ("transformer.decoder.layers." + std::to_string(i)).c_str()));
    norm_.VisitParameters(v, Join(p, "transformer.decoder.norm"));
    query_.name = Join(p, "query_embed.weight");
    v->Visit(&query_);
    if (cfg_.dn_groups > 0) {  // training only: the denoising queries' class embedding
      label_.name = Join(p, "label_enc.weight");
      v->Visit(&label_);
    }
    cls_.VisitParameters(v, Join(p, "class_embed"));
    b1_.VisitParameters(v, Join(p, "bbox_embed.layers.0"));
    b2_.VisitParameters(v, Join(p, "bbox_embed.layers.1"));
    b3_.VisitParameters(v, Join(p, "bbox_embed.layers.2"));
    if (cfg_.fine_layers > 0) fine_proj_.VisitParameters(v, Join(p, "input_proj_fine"));
  }

 private:
  static double Logit(double v) {
    v = std::clamp(v, 1e-3, 1 - 1e-3);
    return std::log(v / (1 - v));
  }
  // The sine embedding of image point (u, v) in [0, 1]² at the memory's
  // place for it (cell k of a side-h map sits at (k + 1) / h): the anchor
  // queries' initial positions and the denoising queries' fixed ones.
  template <typename Row>
  void EmbedPoint(double u, double v, Row&& out) const {
    const double h = cfg_.map_side;
    SineEmbedPoint<S>((v + 0.5 / h) * 2 * M_PI, (u + 0.5 / h) * 2 * M_PI, cfg_.d / 2, 10000.0, out);
  }

  bool IsFine(int layer) const { return layer >= cfg_.dec_layers - cfg_.fine_layers; }
  // fine token (y, x) of image b += memory token (y / r, x / r), r = fine_side / map_side.
  void UpsampleAdd(const Mat<S>& mem, int B, Mat<S>* fine) const {
    const int s = cfg_.map_side, f = cfg_.fine_side, r = f / s;
    for (int b = 0; b < B; ++b)
      for (int y = 0; y < f; ++y)
        for (int x = 0; x < f; ++x)
          fine->row(Eigen::Index(b) * f * f + y * f + x) += mem.row(Eigen::Index(b) * s * s + (y / r) * s + x / r);
  }
  // Its adjoint: each memory token gets the sum of its r² fine tokens' gradients.
  void DownsampleAdd(const Mat<S>& dfine, int B, Mat<S>* dmem) const {
    const int s = cfg_.map_side, f = cfg_.fine_side, r = f / s;
    for (int b = 0; b < B; ++b)
      for (int y = 0; y < f; ++y)
        for (int x = 0; x < f; ++x)
          dmem->row(Eigen::Index(b) * s * s + (y / r) * s + x / r) += dfine.row(Eigen::Index(b) * f * f + y * f + x);
  }

  DetectorConfig cfg_;
  Linear<S> proj_, fine_proj_;
  std::vector<TransformerEncoderLayer<S>> enc_;
  std::vector<TransformerDecoderLayer<S>> dec_;
  LayerNorm<S> norm_;
  Linear<S> cls_, b1_, b2_, b3_;
  Param<S> query_, label_;
  Mat<S> pos_, anchor_logit_;  // anchor_logit_: (Q, 4) constant, zero without anchors
  Mat<S> fine_pos_;            // (fine_side², d) with fine_layers
};

// The passes, out of the class body. Not compiled once in a models .cc with
// explicit instantiations: that put these Eigen instantiations after
// libceres.a's SSE2 copies on the link line, whose aligned_malloc then won
// over ours (AVX-512, handmade alignment) and freed into a crash
// (docs/notebook/2026-12-21-house.md).
template <typename S>
typename Detector<S>::Denoising Detector<S>::MakeDenoising(const std::vector<DetTarget>& targets, pipeline::Rng* rng) const {
  Denoising dn;
  const int G = cfg_.dn_groups, T = int(targets.size()), Q = cfg_.queries;
  if (G <= 0 || T == 0) return dn;
  dn.groups = G, dn.targets = T;
  const int N = G * T;
  dn.content.resize(N, cfg_.d), dn.pos.resize(N, cfg_.d), dn.anchor.resize(N, 4);
  dn.labels.resize(size_t(N));
  for (int r = 0; r < N; ++r) {
    const DetTarget& t = targets[size_t(r % T)];
    int label = t.cls;
    if (rng->Uniform() < 0.5 * cfg_.dn_label_noise) label = int(rng->Below(uint64_t(cfg_.classes)));
    dn.labels[size_t(r)] = label;
    dn.content.row(r) = label_.Eff().row(label);
    Box b = CxcywhToXyxy(t.cxcywh);
    const double hw2[4] = {t.cxcywh[2] / 2, t.cxcywh[3] / 2, t.cxcywh[2] / 2, t.cxcywh[3] / 2};
    for (int k = 0; k < 4; ++k)
      b[size_t(k)] = std::clamp(b[size_t(k)] + rng->Uniform(-1, 1) * cfg_.dn_box_noise * hw2[k], 0.0, 1.0);
    const double cx = 0.5 * (b[0] + b[2]), cy = 0.5 * (b[1] + b[3]);
    const double w = std::max(b[2] - b[0], 1e-3), h = std::max(b[3] - b[1], 1e-3);
    dn.anchor(r, 0) = S(Logit(cx)), dn.anchor(r, 1) = S(Logit(cy));
    dn.anchor(r, 2) = S(Logit(w)), dn.anchor(r, 3) = S(Logit(h));
    EmbedPoint(cx, cy, dn.pos.row(r));
  }
  // Matching queries see matching queries only; group g sees them and itself.
  const S blocked = S(-1e9);
  dn.mask = Mat<S>::Zero(Q + N, Q + N);
  dn.mask.block(0, Q, Q, N).setConstant(blocked);
  for (int g = 0; g < G; ++g)
    for (int h = 0; h < G; ++h)
      if (g != h) dn.mask.block(Q + g * T, Q + h * T, T, T).setConstant(blocked);
  return dn;
}

template <typename S>
void Detector<S>::ForwardBatch(const std::vector<const S*>& maps, Output* out, Cache* c,
                  const std::vector<const Denoising*>& dns) const {
  const int C = cfg_.channels, hw = tokens(), L = cfg_.dec_layers, Q = cfg_.queries;
  const int B = int(maps.size());
  ZSNAV_CHECK(dns.empty() || int(dns.size()) == B) << "Detector::ForwardBatch(): one denoising entry per image";
  Layout local;
  Layout& lay = c ? c->layout : local;
  lay.rows.assign(1, 0), lay.enc.clear(), lay.self.clear(), lay.cross.clear(), lay.cross_fine.clear();
  const int hf = fine_tokens();
  for (int b = 0; b < B; ++b) {
    const Denoising* dn = dns.empty() ? nullptr : dns[size_t(b)];
    const Eigen::Index r0 = lay.rows.back(), n = Q + (dn ? dn->rows() : 0), m0 = Eigen::Index(b) * hw;
    lay.rows.push_back(r0 + n);
    lay.enc.push_back({m0, hw, m0, hw, nullptr});
    lay.self.push_back({r0, n, r0, n, dn && dn->rows() > 0 ? &dn->mask : nullptr});
    lay.cross.push_back({r0, n, m0, hw, nullptr});
    lay.cross_fine.push_back({r0, n, Eigen::Index(b) * hf, hf, nullptr});
  }
  const Eigen::Index R = lay.rows.back();
  Mat<S> tok(Eigen::Index(B) * hw, C);
  for (int b = 0; b < B; ++b)
    tok.middleRows(Eigen::Index(b) * hw, hw) = Eigen::Map<const Mat<S>>(maps[size_t(b)], C, hw).transpose();
  const Mat<S> pos = B == 1 ? pos_ : Mat<S>(pos_.replicate(B, 1));
  Mat<S> mem;
  proj_.Forward(tok, &mem, c ? &c->proj : nullptr);
  if (c) c->enc.resize(enc_.size()), c->dec.resize(size_t(L)), c->norm.resize(size_t(L));
  if (c) c->cls.resize(size_t(L)), c->b1.resize(size_t(L)), c->b2.resize(size_t(L)), c->b3.resize(size_t(L));
  if (c) c->h1.resize(size_t(L)), c->h2.resize(size_t(L));
  for (size_t i = 0; i < enc_.size(); ++i) {
    Mat<S> next;
    enc_[i].Forward(mem, pos, &next, c ? &c->enc[i] : nullptr, &lay.enc);
    mem = std::move(next);
  }
  Mat<S> fine, fine_pos;
  if (hf > 0) {
    const int CF = cfg_.fine_channels;
    Mat<S> ftok(Eigen::Index(B) * hf, CF);
    for (int b = 0; b < B; ++b)
      ftok.middleRows(Eigen::Index(b) * hf, hf) =
          Eigen::Map<const Mat<S>>(maps[size_t(b)] + int64_t(C) * hw, CF, hf).transpose();
    fine_proj_.Forward(ftok, &fine, c ? &c->fine_proj : nullptr);
    UpsampleAdd(mem, B, &fine);
    fine_pos = B == 1 ? fine_pos_ : Mat<S>(fine_pos_.replicate(B, 1));
  }
  Mat<S> tgt = Mat<S>::Zero(R, cfg_.d), qpos(R, cfg_.d), anchor(R, 4);
  for (int b = 0; b < B; ++b) {
    const Eigen::Index r0 = lay.rows[size_t(b)], n = lay.rows[size_t(b) + 1] - r0 - Q;
    qpos.middleRows(r0, Q) = query_.Eff(), anchor.middleRows(r0, Q) = anchor_logit_;
    if (n == 0) continue;
    const Denoising& dn = *dns[size_t(b)];
    tgt.middleRows(r0 + Q, n) = dn.content, qpos.middleRows(r0 + Q, n) = dn.pos;
    anchor.middleRows(r0 + Q, n) = dn.anchor;
  }
  out->logits.resize(size_t(L));
  out->boxes.resize(size_t(L));
  for (int l = 0; l < L; ++l) {
    const size_t i = size_t(l);
    Mat<S> next, o, h1, h2, z;
    if (IsFine(l))
      dec_[i].Forward(tgt, fine, fine_pos, qpos, &next, c ? &c->dec[i] : nullptr, nullptr, &lay.self,
                      &lay.cross_fine);
    else
      dec_[i].Forward(tgt, mem, pos, qpos, &next, c ? &c->dec[i] : nullptr, nullptr, &lay.self, &lay.cross);
    tgt = std::move(next);
    norm_.Forward(tgt, &o, c ? &c->norm[i] : nullptr);
    cls_.Forward(o, &out->logits[i], c ? &c->cls[i] : nullptr);
    b1_.Forward(o, &h1, c ? &c->b1[i] : nullptr);
    Mat<S> r1 = h1.cwiseMax(S(0));
    b2_.Forward(r1, &h2, c ? &c->b2[i] : nullptr);
    Mat<S> r2 = h2.cwiseMax(S(0));
    b3_.Forward(r2, &z, c ? &c->b3[i] : nullptr);
    z += anchor;
    out->boxes[i] = z.unaryExpr([](S v) { return S(1) / (S(1) + std::exp(-v)); });
    if (cfg_.refine) anchor = z;  // the next layer starts from this box
    if (c) c->h1[i] = std::move(h1), c->h2[i] = std::move(h2);
    if (l == L - 1) out->features = std::move(o);
  }
}

template <typename S>
void Detector<S>::BackwardBatch(const Output& out, const std::vector<Mat<S>>& dlogits, const std::vector<Mat<S>>& dboxes,
                   const Cache& c, const std::vector<const Denoising*>& dns) {
  const int L = cfg_.dec_layers, Q = cfg_.queries;
  const Layout& lay = c.layout;
  const int B = lay.images();
  Mat<S> dtgt = Mat<S>::Zero(lay.rows.back(), cfg_.d), dmem = Mat<S>::Zero(Eigen::Index(B) * tokens(), cfg_.d);
  Mat<S> dfine = Mat<S>::Zero(Eigen::Index(B) * fine_tokens(), cfg_.d);
  Mat<S> dnext;  // refine without detach: the next layer's box gradient, which flows into this box
  for (int l = L - 1; l >= 0; --l) {
    const size_t i = size_t(l);
    Mat<S> dz = dboxes[i].cwiseProduct(out.boxes[i].cwiseProduct((S(1) - out.boxes[i].array()).matrix()));
    if (cfg_.refine && !cfg_.refine_detach) {
      if (dnext.size() > 0) dz += dnext;
      dnext = dz;
    }
    Mat<S> dr2, dr1, do1, do2, dO, dh;
    b3_.Backward(dz, c.b3[i], &dr2);
    dr2 = dr2.cwiseProduct((c.h2[i].array() > S(0)).template cast<S>().matrix());
    b2_.Backward(dr2, c.b2[i], &dr1);
    dr1 = dr1.cwiseProduct((c.h1[i].array() > S(0)).template cast<S>().matrix());
    b1_.Backward(dr1, c.b1[i], &do1);
    cls_.Backward(dlogits[i], c.cls[i], &do2);
    dO = do1 + do2;
    norm_.Backward(dO, c.norm[i], &dh);
    dtgt += dh;
    Mat<S> dprev, dm, dqp;
    dec_[i].Backward(dtgt, c.dec[i], &dprev, &dm, &dqp);
    (IsFine(l) ? dfine : dmem) += dm;
    for (int b = 0; b < B; ++b)  // the denoising positions are fixed
      query_.grad += dqp.middleRows(lay.rows[size_t(b)], Q);
    dtgt = std::move(dprev);
  }
  // The first layer's input: zeros for the matching queries, the label
  // embeddings for the denoising ones.
  for (int b = 0; b < B; ++b) {
    const Denoising* dn = dns.empty() ? nullptr : dns[size_t(b)];
    const Eigen::Index r0 = lay.rows[size_t(b)] + Q;
    for (int r = 0; dn && r < dn->rows(); ++r) label_.grad.row(dn->labels[size_t(r)]) += dtgt.row(r0 + r);
  }
  if (fine_tokens() > 0) {
    fine_proj_.Backward(dfine, c.fine_proj, nullptr);  // the backbone is frozen
    DownsampleAdd(dfine, B, &dmem);                    // the upsampled memory's gradient
  }
  for (size_t i = enc_.size(); i-- > 0;) {
    Mat<S> dprev;
    enc_[i].Backward(dmem, c.enc[i], &dprev);
    dmem = std::move(dprev);
  }
  proj_.Backward(dmem, c.proj, nullptr);  // the backbone is frozen
}

template <typename S>
std::vector<SetLossTerms> Detector<S>::TrainBatch(const std::vector<const S*>& maps,
                                     const std::vector<const std::vector<DetTarget>*>& targets,
                                     const SetLossWeights& w, double ce_norm, double num_boxes,
                                     const std::vector<pipeline::Rng*>& noise) {
  const int B = int(maps.size()), Q = cfg_.queries;
  ZSNAV_CHECK(int(targets.size()) == B && (noise.empty() || int(noise.size()) == B))
      << "Detector::TrainBatch(): one target list (and noise) per image";
  ZSNAV_CHECK(w.focal == cfg_.focal) << "Detector::TrainBatch(): the loss weights' focal (" << w.focal
                                     << ") differs from the head's (" << cfg_.focal << ")";
  std::vector<Denoising> dn(size_t(noise.empty() ? 0 : B));
  std::vector<const Denoising*> dns;
  for (size_t b = 0; b < dn.size(); ++b) {
    dn[b] = MakeDenoising(*targets[b], noise[b]);
    dns.push_back(dn[b].rows() > 0 ? &dn[b] : nullptr);
  }
  Output out;
  Cache c;
  ForwardBatch(maps, &out, &c, dns);
  const auto& rows = c.layout.rows;
  std::vector<Mat<S>> dl(out.logits.size()), db(out.boxes.size());
  std::vector<SetLossTerms> last(static_cast<size_t>(B));
  std::vector<double> dn_loss(size_t(B), 0.0);
  for (size_t l = 0; l < out.logits.size(); ++l) {
    dl[l].resize(out.logits[l].rows(), out.logits[l].cols()), db[l].resize(out.boxes[l].rows(), 4);
    for (int b = 0; b < B; ++b) {
      const Eigen::Index r0 = rows[size_t(b)], N = rows[size_t(b) + 1] - r0 - Q;
      const auto& t = *targets[size_t(b)];
      Mat<S> dlq, dbq;
      last[size_t(b)] = SetLoss<S>(out.logits[l].middleRows(r0, Q), out.boxes[l].middleRows(r0, Q), t, w, ce_norm,
                                   num_boxes, &dlq, &dbq);
      dl[l].middleRows(r0, Q) = dlq, db[l].middleRows(r0, Q) = dbq;
      if (N == 0) continue;
      Mat<S> dld, dbd;
      const SetLossTerms d = DenoiseLoss<S>(out.logits[l].middleRows(r0 + Q, N), out.boxes[l].middleRows(r0 + Q, N),
                                            t, dn[size_t(b)].groups, w, num_boxes, &dld, &dbd);
      dn_loss[size_t(b)] += d.ce + d.l1 + d.giou;
      dl[l].middleRows(r0 + Q, N) = dld, db[l].middleRows(r0 + Q, N) = dbd;
    }
  }
  BackwardBatch(out, dl, db, c, dns);
  for (int b = 0; b < B; ++b) last[size_t(b)].dn = dn_loss[size_t(b)];
  return last;
}

}  // namespace zsnav::models
