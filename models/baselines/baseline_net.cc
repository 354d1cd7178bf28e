#include "models/baselines/baseline_net.h"

namespace zsnav::models {

pipeline::Json BaselineConfigToJson(const BaselineConfig& c) {
  pipeline::Json j = {{"channels", c.channels}, {"side", c.side},       {"classes", c.classes}, {"attributes", c.attributes},
          {"det_dim", c.det_dim},   {"img_emb", c.img_emb}, {"tgt_emb", c.tgt_emb}, {"det_emb", c.det_emb},
          {"act_emb", c.act_emb},   {"mix", c.mix},         {"hidden", c.hidden}};
  if (c.det_width > 0) j["det_width"] = c.det_width;  // absent in the Baseline's checkpoints
  return j;
}

NavShape ShapeOf(const BaselineConfig& c) {
  NavShape s;
  s.channels = c.channels, s.side = c.side, s.classes = c.classes, s.attributes = c.attributes, s.det_dim = c.det_dim;
  return s;
}

pipeline::StatusOr<BaselineConfig> BaselineConfigFromJson(const pipeline::Json& j, const std::string& where) {
  BaselineConfig c;
  pipeline::JsonFields f(j, where);
  f.Get("channels", &c.channels), f.Get("side", &c.side), f.Get("classes", &c.classes);
  f.Get("attributes", &c.attributes), f.Get("det_dim", &c.det_dim), f.Get("img_emb", &c.img_emb);
  f.Get("tgt_emb", &c.tgt_emb), f.Get("det_emb", &c.det_emb), f.Get("act_emb", &c.act_emb);
  f.Get("mix", &c.mix), f.Get("hidden", &c.hidden), f.Get("det_width", &c.det_width);
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  for (int v : {c.channels, c.side, c.classes, c.img_emb, c.tgt_emb, c.det_emb, c.act_emb, c.mix, c.hidden})
    if (v < 1) return pipeline::Status::DataError(where + ": model config: sizes must be >= 1, got " + j.dump());
  if (c.attributes < 0 || c.det_dim < 0 || c.det_width < 0)
    return pipeline::Status::DataError(where + ": model config: attributes, det_dim and det_width must be >= 0");
  return c;
}

template <typename S>
void BaselineNet<S>::Begin(int B, int T, Rollout* r, const Rollout* same_weights) const {
  if (same_weights && same_weights->wt) {
    r->wt = same_weights->wt;
  } else {
    auto wt = std::make_shared<typename LSTMCell<S>::Packed>();
    lstm.Pack(wt.get());
    r->wt = std::move(wt);
  }
  const Eigen::Index rows = Eigen::Index(T) * B, cr = rows * c_.cells();
  r->B = B, r->T = T, r->steps = 0;
  r->cells.resize(cr, c_.channels), r->e1.resize(cr, c_.img_emb), r->m.resize(cr, c_.mix);
  r->target.resize(rows, c_.target_dim()), r->det.resize(rows, c_.det_input()), r->prev.resize(rows, kNumActions);
  r->ctx.resize(rows, c_.ctx_dim()), r->h.resize(rows, c_.hidden);
  r->lstm.resize(size_t(T));
}

template <typename S>
void BaselineNet<S>::Step(const Input& in, Mat<S>* h, Mat<S>* c, Mat<S>* logits, Mat<S>* values, Rollout* r) const {
  const int B = r->B, P = c_.cells(), t = r->steps;
  ZSNAV_CHECK_LT(t, r->T) << "BaselineNet::Step(): rollout full";
  ZSNAV_CHECK(in.maps->rows() == B && in.maps->cols() == c_.map_dim()) << "BaselineNet::Step(): maps shape";
  ZSNAV_CHECK(in.target->cols() == c_.target_dim() && in.det->cols() == c_.det_input() &&
              in.prev->cols() == kNumActions)
      << "BaselineNet::Step(): input widths";
  const Eigen::Index row0 = Eigen::Index(t) * B, cell0 = row0 * P, BP = Eigen::Index(B) * P;
  auto cells = r->cells.middleRows(cell0, BP);
  for (int n = 0; n < B; ++n)
    cells.middleRows(Eigen::Index(n) * P, P) =
        Eigen::Map<const Mat<S>>(in.maps->row(n).data(), c_.channels, P).transpose();
  auto e1 = r->e1.middleRows(cell0, BP);
  e1.noalias() = cells * img.weight.Eff().transpose();
  e1.rowwise() += img.bias.Eff().row(0);
  e1 = e1.cwiseMax(S(0));
  r->target.middleRows(row0, B) = *in.target;
  r->det.middleRows(row0, B) = *in.det;
  r->prev.middleRows(row0, B) = *in.prev;
  auto ctxv = r->ctx.middleRows(row0, B);
  Project(tgt, *in.target, ctxv.leftCols(c_.tgt_emb));
  Project(det, *in.det, ctxv.middleCols(c_.tgt_emb, c_.det_emb));
  Project(act, *in.prev, ctxv.rightCols(c_.act_emb));
  Mat<S> cproj = ctxv * ctx.weight.Eff().transpose();
  auto m = r->m.middleRows(cell0, BP);
  m.noalias() = e1 * mix.weight.Eff().transpose();
  m.rowwise() += mix.bias.Eff().row(0);
  for (int n = 0; n < B; ++n) m.middleRows(Eigen::Index(n) * P, P).rowwise() += cproj.row(n);
  m = m.cwiseMax(S(0));
  // Row-major (B·P, mix) is (B, P·mix): the LSTM input without a copy.
  Mat<S> x = Eigen::Map<const Mat<S>>(m.data(), B, Eigen::Index(P) * c_.mix);
  Mat<S> hn, cn;
  lstm.Forward(x, *h, *c, &hn, &cn, &r->lstm[size_t(t)], r->wt.get());
  *h = std::move(hn), *c = std::move(cn);
  r->h.middleRows(row0, B) = *h;
  actor.Forward(*h, logits, nullptr);
  critic.Forward(*h, values, nullptr);
  ++r->steps;
}

template <typename S>
void BaselineNet<S>::Backward(const Rollout& r, const Mat<S>& dlogits, const Mat<S>& dvalues,
              const std::vector<std::vector<uint8_t>>& resets, Mat<S>* ddet, const Mat<S>* dh_extra) {
  const int B = r.B, P = c_.cells(), T = r.steps;
  const Eigen::Index rows = Eigen::Index(T) * B, crows = rows * P;
  ZSNAV_CHECK(dlogits.rows() == rows && dvalues.rows() == rows) << "BaselineNet::Backward(): rollout rows";
  const auto H = r.h.topRows(rows);
  actor.weight.grad.noalias() += dlogits.transpose() * H;
  actor.bias.grad.row(0) += dlogits.colwise().sum();
  critic.weight.grad.noalias() += dvalues.transpose() * H;
  critic.bias.grad.row(0) += dvalues.colwise().sum();
  Mat<S> dH = dlogits * actor.weight.Eff();
  dH.noalias() += dvalues * critic.weight.Eff();
  if (dh_extra) dH += *dh_extra;
  std::vector<Mat<S>> dh(static_cast<size_t>(T)), dxs;
  for (int t = 0; t < T; ++t) dh[size_t(t)] = dH.middleRows(Eigen::Index(t) * B, B);
  Mat<S> dh0, dc0, zero = Mat<S>::Zero(B, c_.hidden);
  if (size_t(T) == r.lstm.size()) {
    lstm.BackwardSequence(r.lstm, dh, zero, zero, &dxs, &dh0, &dc0, &resets, r.wt.get());
  } else {  // a rollout cut short
    std::vector<typename LSTMCell<S>::Cache> caches(r.lstm.begin(), r.lstm.begin() + T);
    lstm.BackwardSequence(caches, dh, zero, zero, &dxs, &dh0, &dc0, &resets, r.wt.get());
  }
  // dM (T·B·P, mix), through the ReLU.
  Mat<S> dm(crows, c_.mix);
  for (int t = 0; t < T; ++t)
    dm.middleRows(Eigen::Index(t) * B * P, Eigen::Index(B) * P) =
        Eigen::Map<const Mat<S>>(dxs[size_t(t)].data(), Eigen::Index(B) * P, c_.mix);
  dm = dm.cwiseProduct(r.m.topRows(crows).unaryExpr([](S v) { return v > 0 ? S(1) : S(0); }));
  const auto E1 = r.e1.topRows(crows);
  mix.weight.grad.noalias() += dm.transpose() * E1;
  mix.bias.grad.row(0) += dm.colwise().sum();
  Mat<S> dcproj(rows, c_.mix);
  for (Eigen::Index q = 0; q < rows; ++q) dcproj.row(q) = dm.middleRows(q * P, P).colwise().sum();
  const auto CTX = r.ctx.topRows(rows);
  ctx.weight.grad.noalias() += dcproj.transpose() * CTX;
  Mat<S> dctx = dcproj * ctx.weight.Eff();
  dctx = dctx.cwiseProduct(CTX.unaryExpr([](S v) { return v > 0 ? S(1) : S(0); }));
  ProjectBackward(&tgt, r.target.topRows(rows), dctx.leftCols(c_.tgt_emb));
  ProjectBackward(&det, r.det.topRows(rows), dctx.middleCols(c_.tgt_emb, c_.det_emb));
  if (ddet) ddet->noalias() = dctx.middleCols(c_.tgt_emb, c_.det_emb) * det.weight.Eff();
  ProjectBackward(&act, r.prev.topRows(rows), dctx.rightCols(c_.act_emb));
  Mat<S> de1 = dm * mix.weight.Eff();
  de1 = de1.cwiseProduct(E1.unaryExpr([](S v) { return v > 0 ? S(1) : S(0); }));
  img.weight.grad.noalias() += de1.transpose() * r.cells.topRows(crows);
  img.bias.grad.row(0) += de1.colwise().sum();
}

template class BaselineNet<float>;
template class BaselineNet<double>;

}  // namespace zsnav::models
