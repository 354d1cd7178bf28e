#include "models/baselines/gman_net.h"

#include <algorithm>
#include <cmath>

#include "models/baselines/baseline_nav.h"
#include "models/nn/optim.h"

namespace zsnav::models {

using pipeline::Json;
using pipeline::Status;

namespace {

constexpr double kSlope = 0.2;  // GMAN's LeakyReLU

template <typename S>
Mat<S> Leaky(const Mat<S>& x) {
  return x.unaryExpr([](S v) { return v > 0 ? v : S(kSlope) * v; });
}
template <typename S>
Mat<S> LeakySlope(const Mat<S>& x) {
  return x.unaryExpr([](S v) { return v > 0 ? S(1) : S(kSlope); });
}
template <typename S>
Mat<S> Cat(const Mat<S>& a, const Mat<S>& b) {
  Mat<S> out(a.rows(), a.cols() + b.cols());
  out << a, b;
  return out;
}

}  // namespace

template <typename S>
GmanGan<S>::GmanGan(int attributes, int feature, int gen_hidden, int critic_hidden, pipeline::Rng* rng)
    : A(attributes),
      C(feature),
      g1(2 * attributes, gen_hidden, rng),
      g2(gen_hidden, feature, rng),
      d1(feature + attributes, critic_hidden, rng),
      d2(critic_hidden, 1, rng) {}

template <typename S>
void GmanGan<S>::Generate(const Mat<S>& z, const Mat<S>& a, Mat<S>* x, GenCache* cache) const {
  Mat<S> pre;
  g1.Forward(Cat(z, a), &pre, cache ? &cache->c1 : nullptr);
  g2.Forward(Leaky(pre), x, cache ? &cache->c2 : nullptr);
  if (cache) cache->pre = std::move(pre);
}

template <typename S>
void GmanGan<S>::GeneratorBackward(const Mat<S>& dx, const GenCache& cache) {
  Mat<S> dact;
  g2.Backward(dx, cache.c2, &dact);
  g1.Backward(Mat<S>(dact.cwiseProduct(LeakySlope(cache.pre))), cache.c1, nullptr);
}

template <typename S>
void GmanGan<S>::Critic(const Mat<S>& x, const Mat<S>& a, Mat<S>* d) const {
  Mat<S> pre;
  d1.Forward(Cat(x, a), &pre, nullptr);
  d2.Forward(Leaky(pre), d, nullptr);
}

template <typename S>
void GmanGan<S>::CriticBackward(const Mat<S>& x, const Mat<S>& a, const Mat<S>& dd, Mat<S>* dx, bool grads) {
  const Mat<S> in = Cat(x, a);
  Mat<S> pre;
  d1.Forward(in, &pre, nullptr);
  const Mat<S> act = Leaky(pre);
  const Mat<S> dpre = (dd * d2.weight.value).cwiseProduct(LeakySlope(pre));
  if (grads) {
    d2.weight.grad.noalias() += dd.transpose() * act;
    d2.bias.grad.row(0) += dd.colwise().sum();
    d1.weight.grad.noalias() += dpre.transpose() * in;
    d1.bias.grad.row(0) += dpre.colwise().sum();
  }
  if (dx) *dx = dpre * d1.weight.value.leftCols(C);
}

template <typename S>
S GmanGan<S>::CriticLoss(const Mat<S>& real, const Mat<S>& fake, const Mat<S>& a, const Mat<S>& alpha,
                         double lambda) {
  const Eigen::Index N = real.rows();
  Mat<S> dr, df;
  Critic(real, a, &dr), Critic(fake, a, &df);
  S loss = df.mean() - dr.mean();
  CriticBackward(fake, a, Mat<S>::Constant(N, 1, S(1) / S(N)), nullptr, true);
  CriticBackward(real, a, Mat<S>::Constant(N, 1, S(-1) / S(N)), nullptr, true);
  // The penalty at x̂: ∇_x D = (s ⊙ w2) W1x with s the LeakyReLU's slopes.
  const Mat<S> xh = alpha.replicate(1, C).cwiseProduct(real) +
                    (Mat<S>::Ones(N, 1) - alpha).replicate(1, C).cwiseProduct(fake);
  Mat<S> pre;
  d1.Forward(Cat(xh, a), &pre, nullptr);
  const Mat<S> s = LeakySlope(pre);
  const Mat<S> u = s.cwiseProduct(d2.weight.value.replicate(N, 1));  // (N, dh)
  const auto w1x = d1.weight.value.leftCols(C);
  const Mat<S> g = u * w1x;  // (N, C)
  Mat<S> v(N, C);
  for (Eigen::Index i = 0; i < N; ++i) {
    const S n = std::max(g.row(i).norm(), S(1e-12));
    loss += S(lambda) * (n - 1) * (n - 1) / S(N);
    v.row(i) = S(2 * lambda) * (n - 1) / n / S(N) * g.row(i);
  }
  d1.weight.grad.leftCols(C).noalias() += u.transpose() * v;
  d2.weight.grad.row(0) += (v * w1x.transpose()).cwiseProduct(s).colwise().sum();
  return loss;
}

template <typename S>
S GmanGan<S>::GeneratorLoss(const Mat<S>& z, const Mat<S>& a) {
  GenCache cache;
  Mat<S> x, d, dx;
  Generate(z, a, &x, &cache);
  Critic(x, a, &d);
  CriticBackward(x, a, Mat<S>::Constant(x.rows(), 1, S(-1) / S(x.rows())), &dx, false);
  GeneratorBackward(dx, cache);
  return -d.mean();
}

template <typename S>
void GmanGan<S>::VisitGenerator(ParameterVisitor<S>* v, const std::string& p) {
  g1.VisitParameters(v, Join(p, "fc1")), g2.VisitParameters(v, Join(p, "fc2"));
}
template <typename S>
void GmanGan<S>::VisitCritic(ParameterVisitor<S>* v, const std::string& p) {
  d1.VisitParameters(v, Join(p, "fc1")), d2.VisitParameters(v, Join(p, "fc2"));
}

template struct GmanGan<float>;
template struct GmanGan<double>;

Json GmanConfigToJson(const GmanConfig& c) {
  Json j = Json::object();
  AdaptiveToJson(c, &j);
  j["gen_hidden"] = c.gen_hidden, j["critic_hidden"] = c.critic_hidden, j["gan_steps"] = c.gan_steps;
  j["gan_batch"] = c.gan_batch, j["gan_lr"] = c.gan_lr, j["gp"] = c.gp;
  return j;
}

pipeline::StatusOr<GmanConfig> GmanConfigFromJson(const Json& j, const std::string& where) {
  GmanConfig c;
  pipeline::JsonFields f(j, where);
  ZSNAV_RETURN_IF_ERROR(AdaptiveFromJson(&f, &c, where + ": gman"));
  f.Get("gen_hidden", &c.gen_hidden), f.Get("critic_hidden", &c.critic_hidden), f.Get("gan_steps", &c.gan_steps);
  f.Get("gan_batch", &c.gan_batch), f.Get("gan_lr", &c.gan_lr);
  f.Get("gp", &c.gp);
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  for (auto [k, v] : {std::pair{"gen_hidden", c.gen_hidden}, std::pair{"critic_hidden", c.critic_hidden},
                      std::pair{"gan_batch", c.gan_batch}})
    if (v < 1) return Status::InvalidArgument(where + ": gman." + k + " = " + std::to_string(v) + ": expected >= 1");
  if (c.gan_steps < 0) return Status::InvalidArgument(where + ": gman.gan_steps: expected >= 0");
  if (!(c.gan_lr > 0 && c.gan_lr < 1) || !(c.gp >= 0 && c.gp < 1e3))
    return Status::InvalidArgument(where + ": gman.gan_lr in (0, 1) and gman.gp in [0, 1000) expected");
  if (c.policy.det_dim < 1 || c.policy.attributes < 1)
    return Status::InvalidArgument(where + ": gman needs a detector and attribute vectors (det_dim, attributes >= 1)");
  if (c.policy.det_width == 0) c.policy.det_width = c.det_width();
  if (c.policy.det_width != c.det_width())
    return Status::InvalidArgument(where + ": gman.policy.det_width = " + std::to_string(c.policy.det_width) +
                                   ": expected " + std::to_string(c.det_width()) + " (the DETR rows + channels)");
  return c;
}

Json GmanSettingsFor(const std::string& profile) {
  GmanConfig c;  // paper: GMAN's 20-step windows, SAVN's 4 inner steps and lr 1e-4
  c.inner_every = 20;
  if (profile == "tiny") {
    c.inner_every = 4, c.gen_hidden = 32, c.critic_hidden = 32, c.gan_steps = 200;
  } else if (profile == "paper") {
    c.gen_hidden = 4096, c.critic_hidden = 1024, c.gan_steps = 10000;
  }
  if (profile != "paper") c.inner_lr = 1e-2;  // as SAVN's: only the actor adapts
  Json j = GmanConfigToJson(c);
  j["policy"] = BaselineSettingsFor(profile);
  return j;
}

GmanNet::GmanNet(const GmanConfig& c, pipeline::Rng* init)
    : AdaptiveActorNet(c, init), c_(c), gan_(c.policy.attributes, c.feature(), c.gen_hidden, c.critic_hidden, init) {}

void GmanNet::VisitParameters(ParameterVisitor<float>* v) {
  policy_.VisitParameters(v, "policy");
  gan_.VisitGenerator(v, "generator");  // frozen: no gradient reaches them
  gan_.VisitCritic(v, "critic");
}

Mat<float> GmanNet::Imagine(const Mat<float>& a) const {
  Mat<float> x;
  gan_.Generate(Mat<float>::Zero(a.rows(), a.cols()), a, &x, nullptr);
  return x;
}

void GmanNet::DetInput(const NavObs& in, Mat<float>* det) const {
  const int A = c_.policy.attributes, w = int(in.det->cols());
  det->resize(in.det->rows(), c_.policy.det_width);
  det->leftCols(w) = *in.det;
  det->rightCols(c_.feature()) = Imagine(in.target->rightCols(A));
}

double GmanNet::InnerLoss(const Mat<double>& target, const Mat<double>& h, const Mat<double>& w,
                          const Mat<double>& b, Mat<double>* dw, Mat<double>* db, Mat<double>* dh,
                          std::vector<Mat<double>>* /*dphi*/) const {
  const Mat<float> a = target.rightCols(c_.policy.attributes).cast<float>();
  Mat<float> d;
  gan_.Critic(Imagine(a), a, &d);
  const double cost = std::fabs(double(d(0, 0)));  // |−D(G(0, a), a)|
  Mat<double> pi = h * w.transpose();
  pi.rowwise() += b.row(0);
  for (Eigen::Index r = 0; r < pi.rows(); ++r) {
    pi.row(r) = (pi.row(r).array() - pi.row(r).maxCoeff()).exp();
    pi.row(r) /= pi.row(r).sum();
  }
  const Mat<double> sum = pi.colwise().sum();
  const double norm = sum.norm(), loss = cost * norm;
  const Mat<double> g = cost * sum / norm;  // ∂L/∂π_t, the same for every t
  Mat<double> dl(pi.rows(), pi.cols());
  for (Eigen::Index r = 0; r < pi.rows(); ++r)
    dl.row(r) = pi.row(r).cwiseProduct(g - Mat<double>::Constant(1, g.cols(), pi.row(r).cwiseProduct(g).sum()));
  *dw = dl.transpose() * h;
  *db = dl.colwise().sum();
  if (dh) *dh = dl * w;
  return loss;
}

pipeline::StatusOr<GanReport> GmanNet::PretrainGan(const NavPretrainData& data, uint64_t seed) {
  const Eigen::Index N = data.features.rows();
  const int A = c_.policy.attributes, C = c_.feature(), nb = c_.gan_batch;
  if (N < 1) return Status::DataError("gman pretraining: no training frame with a known class in view");
  if (data.features.cols() != C || data.attributes.cols() != A || data.attributes.rows() != N)
    return Status::DataError("gman pretraining: expected features (N, " + std::to_string(C) + ") and attributes (N, " +
                             std::to_string(A) + "), got (" + std::to_string(N) + ", " +
                             std::to_string(data.features.cols()) + ") and (" + std::to_string(data.attributes.rows()) +
                             ", " + std::to_string(data.attributes.cols()) + ")");
  std::vector<Param<float>*> gp, dp;
  LambdaVisitor<float> gv([&](Param<float>* p) { gp.push_back(p); }), dv([&](Param<float>* p) { dp.push_back(p); });
  gan_.VisitGenerator(&gv, "g"), gan_.VisitCritic(&dv, "d");
  AdamOptions o;
  o.lr = c_.gan_lr, o.beta1 = 0.5, o.beta2 = 0.999, o.eps = 1e-8, o.amsgrad = false;
  Adam<float> gopt(gp, o), dopt(dp, o);
  pipeline::Rng rng(seed);
  auto batch = [&](Mat<float>* x, Mat<float>* a) {
    x->resize(nb, C), a->resize(nb, A);
    for (int i = 0; i < nb; ++i) {
      const Eigen::Index k = Eigen::Index(rng.Below(uint64_t(N)));
      x->row(i) = data.features.row(k), a->row(i) = data.attributes.row(k);
    }
  };
  auto noise = [&](int rows) {
    Mat<float> z(rows, A);
    for (Eigen::Index k = 0; k < z.size(); ++k) z.data()[k] = float(rng.Normal());
    return z;
  };
  GanReport rep;
  rep.samples = int(N);
  const int tail = std::max(1, c_.gan_steps / 10);
  for (int step = 0; step < c_.gan_steps; ++step) {
    for (int k = 0; k < 5; ++k) {  // WGAN-GP's critic steps per generator step
      Mat<float> real, a, fake;
      batch(&real, &a);
      gan_.Generate(noise(nb), a, &fake, nullptr);
      Mat<float> alpha(nb, 1);
      for (int i = 0; i < nb; ++i) alpha(i, 0) = float(rng.Uniform());
      for (auto* p : dp) p->ZeroGrad();
      const float l = gan_.CriticLoss(real, fake, a, alpha, c_.gp);
      dopt.Step();
      if (step >= c_.gan_steps - tail && k == 4) rep.critic_loss += double(l) / tail;
    }
    Mat<float> real, a;
    batch(&real, &a);
    for (auto* p : gp) p->ZeroGrad();
    const float l = gan_.GeneratorLoss(noise(nb), a);
    gopt.Step();
    if (step >= c_.gan_steps - tail) rep.generator_loss += double(l) / tail;
  }
  for (auto* p : gp) p->ZeroGrad();
  for (auto* p : dp) p->ZeroGrad();
  std::vector<int> ids;
  for (int c : data.classes)
    if (std::find(ids.begin(), ids.end(), c) == ids.end()) ids.push_back(c);
  Mat<float> mean = Mat<float>::Zero(Eigen::Index(ids.size()), C), attr(Eigen::Index(ids.size()), A);
  std::vector<int> count(ids.size(), 0);
  for (Eigen::Index i = 0; i < N && i < Eigen::Index(data.classes.size()); ++i) {
    const size_t k = size_t(std::find(ids.begin(), ids.end(), data.classes[size_t(i)]) - ids.begin());
    mean.row(Eigen::Index(k)) += data.features.row(i), attr.row(Eigen::Index(k)) = data.attributes.row(i);
    count[k] += 1;
  }
  for (size_t k = 0; k < ids.size(); ++k) mean.row(Eigen::Index(k)) /= float(count[k]);
  const Mat<float> imagined = Imagine(attr);
  rep.classes = int(ids.size());
  for (Eigen::Index k = 0; k < imagined.rows(); ++k) {
    Eigen::Index best = 0;
    (mean.rowwise() - imagined.row(k)).rowwise().squaredNorm().minCoeff(&best);
    rep.nearest_own += best == k;
  }
  if (!std::isfinite(rep.critic_loss) || !std::isfinite(rep.generator_loss))
    return Status::Internal("gman pretraining diverged (non-finite WGAN-GP losses)");
  return rep;
}

Status PretrainGmanNavNet(NavNet* net, const NavPretrainData& data, uint64_t seed, std::string* log) {
  auto* g = dynamic_cast<GmanNet*>(net);
  if (!g) return Status::Internal("PretrainGmanNavNet(): not a gman net");
  auto r = g->PretrainGan(data, seed);
  if (!r.ok()) return r.status();
  if (log)
    *log = "gman: WGAN-GP on " + std::to_string(r.value().samples) + " known-class frames, " +
           std::to_string(g->config().gan_steps) + " generator steps: critic loss " +
           std::to_string(r.value().critic_loss) + ", generator loss " + std::to_string(r.value().generator_loss) +
           "; G(0, a) nearest its own class's mean frame feature for " + std::to_string(r.value().nearest_own) + " of " +
           std::to_string(r.value().classes) + " classes";
  return Status::Ok();
}

pipeline::StatusOr<std::unique_ptr<NavNet>> MakeGmanNavNet(const Json& settings, const NavShape& shape,
                                                           pipeline::Rng* init, const std::string& where) {
  auto full = WithPolicyShape(settings, shape, "gman", where);
  if (!full.ok()) return full.status();
  return BuildNavNet<GmanNet>(full.value(), where, GmanConfigFromJson, init);
}

pipeline::StatusOr<std::unique_ptr<NavNet>> LoadGmanNavNet(const Json& model_config, const std::string& where) {
  return BuildNavNet<GmanNet>(model_config, where, GmanConfigFromJson);
}

}  // namespace zsnav::models
