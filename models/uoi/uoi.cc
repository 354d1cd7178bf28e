#include "models/uoi/uoi.h"

namespace zsnav::models {

template <typename S>
Uoi<S>::Uoi(const UoiConfig& c, pipeline::Rng* rng)
    : cfg_(c),
      proj_obs_(c.channels, c.d_model, rng),
      proj_gen_(c.channels, c.d_model, rng),
      m1_(c.d_model, c.feature, rng),
      m2_(c.feature, 1, rng) {
  ZSNAV_CHECK(c.d_model % 4 == 0) << "Uoi: d_model " << c.d_model << " must divide by 4 (sine positions)";
  for (int l = 0; l < c.layers; ++l) layers_.emplace_back(c.d_model, c.heads, c.ffn, rng);
  token_.Init("token", 1, c.d_model);
  type_.Init("type", 3, c.d_model);
  for (auto* p : {&token_, &type_})
    for (Eigen::Index i = 0; i < p->value.size(); ++i) p->value.data()[i] = static_cast<S>(0.1 * rng->Normal());
  pos_ = SinePositionEmbedding<S>(c.side, c.side, c.d_model / 2);
}

template <typename S>
Mat<S> Uoi<S>::Cells(const Mat<S>& maps) const {
  const int m2 = cfg_.side * cfg_.side, C = cfg_.channels;
  ZSNAV_CHECK_EQ(maps.cols(), Eigen::Index(C) * m2) << "Uoi: map width";
  Mat<S> out(maps.rows() * m2, C);
  for (Eigen::Index r = 0; r < maps.rows(); ++r)
    for (int c = 0; c < C; ++c)
      for (int p = 0; p < m2; ++p) out(r * m2 + p, c) = maps(r, c * m2 + p);
  return out;
}

template <typename S>
Mat<S> Uoi<S>::Uncells(const Mat<S>& cells, Eigen::Index rows) const {
  const int m2 = cfg_.side * cfg_.side, C = cfg_.channels;
  Mat<S> out(rows, Eigen::Index(C) * m2);
  for (Eigen::Index r = 0; r < rows; ++r)
    for (int c = 0; c < C; ++c)
      for (int p = 0; p < m2; ++p) out(r, c * m2 + p) = cells(r * m2 + p, c);
  return out;
}

template <typename S>
void Uoi<S>::Forward(const Mat<S>& obs, const Mat<S>& gen, int n, Mat<S>* ft, Mat<S>* logit, Cache* c) const {
  const Eigen::Index B = obs.rows(), R = B * n;
  ZSNAV_CHECK(n >= 1 && gen.rows() == R) << "Uoi::Forward(): " << gen.rows() << " generated maps for " << B
                                         << " observations of " << n << " classes";
  const int m2 = cfg_.side * cfg_.side, L = tokens(), d = cfg_.d_model;
  Cache local;
  Cache& k = c ? *c : local;
  Mat<S> po, pg;
  proj_obs_.Forward(Cells(obs), &po, &k.po);
  proj_gen_.Forward(Cells(gen), &pg, &k.pg);
  Mat<S> h(R * L, d), pos = Mat<S>::Zero(R * L, d);
  std::vector<AttentionBlock<S>> blocks;
  const Mat<S>& tok = token_.Eff();
  const Mat<S>& type = type_.Eff();
  for (Eigen::Index r = 0; r < R; ++r) {
    const Eigen::Index o = r * L, b = r / n;
    h.row(o) = tok.row(0) + type.row(0);
    h.middleRows(o + 1, m2) = po.middleRows(b * m2, m2).rowwise() + type.row(1);
    h.middleRows(o + 1 + m2, m2) = pg.middleRows(r * m2, m2).rowwise() + type.row(2);
    pos.middleRows(o + 1, m2) = pos_;
    pos.middleRows(o + 1 + m2, m2) = pos_;
    blocks.push_back(AttentionBlock<S>{o, L, o, L, nullptr});
  }
  k.layers.resize(layers_.size());
  k.inputs.resize(layers_.size());
  for (size_t l = 0; l < layers_.size(); ++l) {
    Mat<S> next;
    layers_[l].Forward(h, pos, &next, &k.layers[l], &blocks);
    k.inputs[l] = std::move(h);
    h = std::move(next);
  }
  Mat<S> mean = Mat<S>::Zero(B, d);
  for (Eigen::Index r = 0; r < R; ++r) mean.row(r / n) += h.row(r * L) / S(n);
  m1_.Forward(mean, &k.pre_relu, &k.m1);
  *ft = k.pre_relu.cwiseMax(S(0));
  m2_.Forward(*ft, logit, &k.m2);
  k.sequences = R, k.n = n;
}

template <typename S>
void Uoi<S>::Backward(const Mat<S>& dft, const Mat<S>& dlogit, const Cache& k, Mat<S>* dobs, Mat<S>* dgen) {
  const Eigen::Index R = k.sequences, B = R / k.n;
  const int m2 = cfg_.side * cfg_.side, L = tokens(), d = cfg_.d_model;
  Mat<S> df;
  m2_.Backward(dlogit, k.m2, &df);
  if (dft.size()) df += dft;
  Mat<S> dpre = df.cwiseProduct((k.pre_relu.array() > S(0)).template cast<S>().matrix()), dmean;
  m1_.Backward(dpre, k.m1, &dmean);
  Mat<S> dh = Mat<S>::Zero(R * L, d);
  for (Eigen::Index r = 0; r < R; ++r) dh.row(r * L) = dmean.row(r / k.n) / S(k.n);
  for (size_t l = layers_.size(); l-- > 0;) {
    Mat<S> dsrc;
    layers_[l].Backward(dh, k.layers[l], &dsrc);
    dh = std::move(dsrc);
  }
  Mat<S> dpo = Mat<S>::Zero(B * m2, d), dpg(R * m2, d);
  for (Eigen::Index r = 0; r < R; ++r) {
    const Eigen::Index o = r * L, b = r / k.n;
    token_.grad.row(0) += dh.row(o);
    type_.grad.row(0) += dh.row(o);
    dpo.middleRows(b * m2, m2) += dh.middleRows(o + 1, m2);
    type_.grad.row(1) += dh.middleRows(o + 1, m2).colwise().sum();
    dpg.middleRows(r * m2, m2) = dh.middleRows(o + 1 + m2, m2);
    type_.grad.row(2) += dh.middleRows(o + 1 + m2, m2).colwise().sum();
  }
  Mat<S> dc;
  proj_obs_.Backward(dpo, k.po, dobs ? &dc : nullptr);
  if (dobs) *dobs = Uncells(dc, B);
  proj_gen_.Backward(dpg, k.pg, dgen ? &dc : nullptr);
  if (dgen) *dgen = Uncells(dc, R);
}

template <typename S>
void Uoi<S>::VisitParameters(ParameterVisitor<S>* v, const std::string& prefix) {
  token_.name = Join(prefix, "token");
  v->Visit(&token_);
  type_.name = Join(prefix, "type");
  v->Visit(&type_);
  proj_obs_.VisitParameters(v, Join(prefix, "proj_obs"));
  proj_gen_.VisitParameters(v, Join(prefix, "proj_gen"));
  for (size_t l = 0; l < layers_.size(); ++l)
    layers_[l].VisitParameters(v, Join(prefix, ("layers." + std::to_string(l)).c_str()));
  m1_.VisitParameters(v, Join(prefix, "w_m1"));
  m2_.VisitParameters(v, Join(prefix, "w_m2"));
}

template class Uoi<float>;
template class Uoi<double>;

}  // namespace zsnav::models
