#include "models/baselines/savn_net.h"

#include <cmath>

#include "models/baselines/baseline_nav.h"

namespace zsnav::models {

using pipeline::Json;
using pipeline::Status;

template <typename S>
LearnedLoss<S>::LearnedLoss(int k, int w, pipeline::Rng* rng)
    : steps(k),
      width(w),
      a1(k, 10, w, 2, 1, rng),
      b1(10, 10, w, 2, 1, rng),
      r1(k, 10, w, 1, 1, rng),
      a2(10, 1, w, 2, 2, rng),
      b2(1, 1, w, 2, 2, rng),
      r2(10, 1, w, 1, 1, rng) {
  // Every ReLU starts alive: a dead one at the actor's six features (the
  // causal axis ends with them) would stop the inner step and φ's only
  // gradient for good.
  for (auto* c : {&a1, &b1, &r1, &a2, &b2, &r2}) c->bias.value.setConstant(S(0.1));
}

template <typename S>
std::vector<Param<S>*> LearnedLoss<S>::params() {
  std::vector<Param<S>*> out;
  for (auto* c : {&a1, &b1, &r1, &a2, &b2, &r2}) out.push_back(&c->weight), out.push_back(&c->bias);
  return out;
}

template <typename S>
void LearnedLoss<S>::VisitParameters(ParameterVisitor<S>* v, const std::string& p) {
  a1.VisitParameters(v, Join(p, "block1.conv1")), b1.VisitParameters(v, Join(p, "block1.conv2"));
  r1.VisitParameters(v, Join(p, "block1.downsample"));
  a2.VisitParameters(v, Join(p, "block2.conv1")), b2.VisitParameters(v, Join(p, "block2.conv2"));
  r2.VisitParameters(v, Join(p, "block2.downsample"));
}

template <typename S>
template <typename T>
void LearnedLoss<S>::CopyTo(LearnedLoss<T>* out) const {
  pipeline::Rng rng(0);
  *out = LearnedLoss<T>(steps, width, &rng);
  auto dst = out->params();
  auto src = const_cast<LearnedLoss<S>*>(this)->params();
  for (size_t k = 0; k < src.size(); ++k) dst[k]->value = src[k]->value.template cast<T>();
}

template <typename S>
S LearnedLoss<S>::Loss(const Mat<S>& x, Mat<S>* dx) {
  ZSNAV_CHECK(x.rows() == steps && x.cols() == width) << "LearnedLoss::Loss(): window shape";
  const Mat<S> in = Eigen::Map<const Mat<S>>(x.data(), 1, x.size());  // channel-major: a row per step
  const auto relu = [](const Mat<S>& m) { return Mat<S>(m.cwiseMax(S(0))); };
  const auto mask = [](const Mat<S>& d, const Mat<S>& m) {
    return Mat<S>(d.cwiseProduct(m.unaryExpr([](S v) { return v > 0 ? S(1) : S(0); })));
  };
  typename TemporalConv1d<S>::Cache ca1, cb1, cr1, ca2, cb2, cr2;
  Mat<S> t, z1, z2, res, y1, w1, w2, y;
  a1.Forward(in, &t, &ca1), z1 = relu(t);
  b1.Forward(z1, &t, &cb1), z2 = relu(t);
  r1.Forward(in, &res, &cr1), y1 = relu(z2 + res);
  a2.Forward(y1, &t, &ca2), w1 = relu(t);
  b2.Forward(w1, &t, &cb2), w2 = relu(t);
  r2.Forward(y1, &res, &cr2), y = w2 + res;  // no ReLU on the output (see the header)
  const S loss = std::sqrt(y.squaredNorm() + S(1e-12));
  Mat<S> dsum = y / loss, d, dy1, dr, din;
  b2.Backward(mask(dsum, w2), cb2, &d);
  a2.Backward(mask(d, w1), ca2, &dy1);
  r2.Backward(dsum, cr2, &dr);
  dy1 += dr;
  Mat<S> dsum1 = mask(dy1, y1);
  b1.Backward(mask(dsum1, z2), cb1, &d);
  a1.Backward(mask(d, z1), ca1, &din);
  r1.Backward(dsum1, cr1, &dr);
  din += dr;
  if (dx) *dx = Eigen::Map<const Mat<S>>(din.data(), steps, width);
  return loss;
}

template <typename S>
S InnerLoss(LearnedLoss<S>* phi, const Mat<S>& h, const Mat<S>& w, const Mat<S>& b, Mat<S>* dw, Mat<S>* db,
            Mat<S>* dh) {
  Mat<S> logits = h * w.transpose();
  logits.rowwise() += b.row(0);
  Mat<S> pi = logits;
  for (Eigen::Index r = 0; r < pi.rows(); ++r) {
    const S m = pi.row(r).maxCoeff();
    pi.row(r) = (pi.row(r).array() - m).exp();
    pi.row(r) /= pi.row(r).sum();
  }
  Mat<S> x(h.rows(), h.cols() + pi.cols()), dx;
  x << h, pi;
  const S loss = phi->Loss(x, &dx);
  const Mat<S> dpi = dx.rightCols(pi.cols());
  const Mat<S> dl = pi.cwiseProduct(dpi - (dpi.cwiseProduct(pi).rowwise().sum()).replicate(1, pi.cols()));
  *dw = dl.transpose() * h;
  *db = dl.colwise().sum();
  if (dh) *dh = dx.leftCols(h.cols()) + dl * w;
  return loss;
}

template class LearnedLoss<float>;
template class LearnedLoss<double>;
template void LearnedLoss<float>::CopyTo(LearnedLoss<double>*) const;
template float InnerLoss(LearnedLoss<float>*, const Mat<float>&, const Mat<float>&, const Mat<float>&, Mat<float>*,
                         Mat<float>*, Mat<float>*);
template double InnerLoss(LearnedLoss<double>*, const Mat<double>&, const Mat<double>&, const Mat<double>&,
                          Mat<double>*, Mat<double>*, Mat<double>*);

Json SavnNet::ConfigJson() const {
  SavnConfig c;
  static_cast<AdaptiveConfig&>(c) = a_;
  return SavnConfigToJson(c);
}

Json SavnConfigToJson(const SavnConfig& c) {
  Json j = Json::object();
  AdaptiveToJson(c, &j);
  return j;
}

pipeline::StatusOr<SavnConfig> SavnConfigFromJson(const Json& j, const std::string& where) {
  SavnConfig c;
  pipeline::JsonFields f(j, where);
  ZSNAV_RETURN_IF_ERROR(AdaptiveFromJson(&f, &c, where + ": savn"));
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  if (c.policy.det_width != 0)
    return Status::InvalidArgument(where + ": savn: policy.det_width must be absent (the DETR rows)");
  return c;
}

Json SavnSettingsFor(const std::string& profile) {
  SavnConfig c;  // paper: SAVN's code (6 steps, 4 inner steps, lr 1e-4)
  // SAVN's 1e-4 moves every weight of its net; here only the actor's
  // 6 × (hidden + 1) move, so the small profiles step further.
  if (profile != "paper") c.inner_lr = 1e-2;
  Json j = Json::object();
  AdaptiveToJson(c, &j);
  j["policy"] = BaselineSettingsFor(profile);
  return j;
}

SavnNet::SavnNet(const SavnConfig& c, pipeline::Rng* init)
    : AdaptiveActorNet(c, init), loss_(c.inner_every, c.width(), init) {}

void SavnNet::VisitParameters(ParameterVisitor<float>* v) {
  policy_.VisitParameters(v, "policy");
  loss_.VisitParameters(v, "learned_loss");
}

std::vector<const Param<float>*> SavnNet::InnerParams() const {
  std::vector<const Param<float>*> out;
  for (auto* p : const_cast<LearnedLoss<float>&>(loss_).params()) out.push_back(p);
  return out;
}

double SavnNet::InnerLoss(const Mat<double>& /*target*/, const Mat<double>& h, const Mat<double>& w,
                          const Mat<double>& b, Mat<double>* dw, Mat<double>* db, Mat<double>* dh,
                          std::vector<Mat<double>>* dphi) const {
  LearnedLoss<double> phi;
  loss_.CopyTo(&phi);
  const double l = models::InnerLoss(&phi, h, w, b, dw, db, dh);
  if (dphi) {
    const auto ps = phi.params();
    for (size_t i = 0; i < ps.size(); ++i) (*dphi)[i] += ps[i]->grad;
  }
  return l;
}

pipeline::StatusOr<std::unique_ptr<NavNet>> MakeSavnNavNet(const Json& settings, const NavShape& shape,
                                                           pipeline::Rng* init, const std::string& where) {
  auto full = WithPolicyShape(settings, shape, "savn", where);
  if (!full.ok()) return full.status();
  return BuildNavNet<SavnNet>(full.value(), where, SavnConfigFromJson, init);
}

pipeline::StatusOr<std::unique_ptr<NavNet>> LoadSavnNavNet(const Json& model_config, const std::string& where) {
  return BuildNavNet<SavnNet>(model_config, where, SavnConfigFromJson);
}

}  // namespace zsnav::models
