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

// Compiled once, in detector.cc: a stage that includes this header does not
// recompile the forward and backward passes.
extern template class Detector<float>;
extern template class Detector<double>;

}  // namespace zsnav::models
