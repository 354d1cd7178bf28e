// The detector's forward and backward passes, compiled once for float and
// double (detector.h declares them extern).
#include "models/perception/detector.h"

namespace zsnav::models {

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

template class Detector<float>;
template class Detector<double>;

}  // namespace zsnav::models
