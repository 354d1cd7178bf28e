#include "models/tfg/tfg.h"

#include <algorithm>

namespace zsnav::models {

const char* TfgConditioningName(TfgConditioning m) { return m == TfgConditioning::kJoint ? "joint" : "composable"; }

bool ParseTfgConditioning(const std::string& name, TfgConditioning* m) {
  if (name == "joint") return *m = TfgConditioning::kJoint, true;
  if (name == "composable") return *m = TfgConditioning::kComposable, true;
  return false;
}

template <typename S>
Tfg<S>::Tfg(const TfgConfig& c, pipeline::Rng* rng)
    : cfg_(c),
      schedule_(c.cosine ? DdpmSchedule::Cosine(c.diffusion_steps)
                         : DdpmSchedule(c.diffusion_steps, 1e-4 * 1000.0 / c.diffusion_steps,
                                        0.02 * 1000.0 / c.diffusion_steps)),
      unet_(c.unet, rng),
      t1_(c.unet.emb, c.unet.emb, rng),
      t2_(c.unet.emb, c.unet.emb, rng),
      c1_(c.attributes, c.unet.emb, rng),
      c2_(c.unet.emb, c.unet.emb, rng) {
  null_.Init("null", 1, c.unet.emb);
  for (Eigen::Index i = 0; i < null_.value.size(); ++i) null_.value.data()[i] = static_cast<S>(0.1 * rng->Normal());
}

template <typename S>
void Tfg<S>::Predict(const Mat<S>& x, const std::vector<int>& t, const Mat<S>& cond, const std::vector<uint8_t>& null,
                     Mat<S>* eps, Cache* c) const {
  ZSNAV_CHECK(size_t(x.rows()) == t.size() && cond.rows() == x.rows() && null.size() == t.size())
      << "Tfg::Predict(): batch";
  Mat<S> h, a, temb, cemb;
  t1_.Forward(TimestepEmbedding<S>(t, cfg_.unet.emb), &h, c ? &c->t1 : nullptr);
  act_.Forward(h, &a, c ? &c->ta : nullptr);
  t2_.Forward(a, &temb, c ? &c->t2 : nullptr);
  c1_.Forward(cond, &h, c ? &c->c1 : nullptr);
  act_.Forward(h, &a, c ? &c->ca : nullptr);
  c2_.Forward(a, &cemb, c ? &c->c2 : nullptr);
  for (size_t i = 0; i < null.size(); ++i)
    if (null[i]) cemb.row(Eigen::Index(i)) = null_.Eff().row(0);
  if (c) c->null = null;
  unet_.Forward(x, temb + cemb, eps, c ? &c->unet : nullptr);
}

template <typename S>
void Tfg<S>::Backward(const Mat<S>& deps, const Cache& c) {
  Mat<S> demb, d, da;
  unet_.Backward(deps, c.unet, nullptr, &demb);
  t2_.Backward(demb, c.t2, &d);
  act_.Backward(d, c.ta, &da);
  t1_.Backward(da, c.t1, nullptr);
  Mat<S> dc = demb;
  for (size_t i = 0; i < c.null.size(); ++i)
    if (c.null[i]) null_.grad.row(0) += dc.row(Eigen::Index(i)), dc.row(Eigen::Index(i)).setZero();
  c2_.Backward(dc, c.c2, &d);
  act_.Backward(d, c.ca, &da);
  c1_.Backward(da, c.c1, nullptr);
}

template <typename S>
void Tfg<S>::TrainingCondition(const uint8_t* attrs, pipeline::Rng* rng, S* row) const {
  const int A = cfg_.attributes;
  std::fill(row, row + A, S(0));
  if (cfg_.mode == TfgConditioning::kJoint) {
    for (int a = 0; a < A; ++a) row[a] = attrs[a] ? S(1) : S(0);
    return;
  }
  std::vector<int> held;
  for (int a = 0; a < A; ++a)
    if (attrs[a]) held.push_back(a);
  if (!held.empty()) row[held[size_t(rng->Below(held.size()))]] = S(1);
}

template <typename S>
typename Tfg<S>::Batch Tfg<S>::DrawBatch(const Mat<S>& x0, const std::vector<uint8_t>& attrs, double drop,
                                         pipeline::Rng* rng) const {
  const Eigen::Index N = x0.rows();
  const int A = cfg_.attributes;
  ZSNAV_CHECK(attrs.size() == size_t(N) * size_t(A)) << "Tfg::DrawBatch(): attributes";
  Batch b;
  b.t.resize(size_t(N)), b.null.resize(size_t(N));
  b.cond.resize(N, A), b.xt.resize(N, x0.cols()), b.target.resize(N, x0.cols());
  Mat<S> noise(N, x0.cols());
  for (Eigen::Index n = 0; n < N; ++n) {
    b.t[size_t(n)] = int(rng->Below(uint64_t(schedule_.steps())));
    b.null[size_t(n)] = rng->Uniform() < drop;
    TrainingCondition(&attrs[size_t(n) * size_t(A)], rng, b.cond.row(n).data());
    for (Eigen::Index k = 0; k < x0.cols(); ++k) noise(n, k) = static_cast<S>(rng->Normal());
    const double ab = schedule_.alpha_bar(b.t[size_t(n)]);
    const S a = S(std::sqrt(ab)), c = S(std::sqrt(1 - ab));
    b.xt.row(n) = a * x0.row(n) + c * noise.row(n);
    b.target.row(n) = cfg_.v_prediction ? Mat<S>(a * noise.row(n) - c * x0.row(n)) : Mat<S>(noise.row(n));
  }
  return b;
}

template <typename S>
S Tfg<S>::BatchLoss(const Batch& b, Eigen::Index r0, Eigen::Index n, S weight) {
  ZSNAV_CHECK(r0 >= 0 && n > 0 && r0 + n <= b.xt.rows()) << "Tfg::BatchLoss(): rows " << r0 << " + " << n;
  const bool all = r0 == 0 && n == b.xt.rows();  // a whole batch is not copied
  Mat<S> part[3];
  const auto rows = [&](const Mat<S>& m, int k) -> const Mat<S>& { return all ? m : (part[k] = m.middleRows(r0, n)); };
  const std::vector<int> t(b.t.begin() + r0, b.t.begin() + r0 + n);
  const std::vector<uint8_t> null(b.null.begin() + r0, b.null.begin() + r0 + n);
  Cache c;
  Mat<S> eps, deps;
  Predict(rows(b.xt, 0), t, rows(b.cond, 1), null, &eps, &c);
  const S loss = DdpmLoss(eps, rows(b.target, 2), &deps) * weight;
  if (weight != S(1)) deps *= weight;
  Backward(deps, c);
  return loss;
}

template <typename S>
S Tfg<S>::TrainBatch(const Mat<S>& x0, const std::vector<uint8_t>& attrs, double drop, pipeline::Rng* rng) {
  return BatchLoss(DrawBatch(x0, attrs, drop, rng), 0, x0.rows(), S(1));
}

template <typename S>
Mat<S> Tfg<S>::GuidedNoise(const Mat<S>& x, int t, const std::vector<uint8_t>& attrs, double w) const {
  const Eigen::Index K = x.rows();
  const int A = cfg_.attributes;
  // Conditions: ∅, then the whole vector (joint) or each held attribute (composable).
  std::vector<Mat<S>> conds;
  if (cfg_.mode == TfgConditioning::kJoint) {
    Mat<S> c = Mat<S>::Zero(1, A);
    for (int a = 0; a < A; ++a) c(0, a) = attrs[size_t(a)] ? S(1) : S(0);
    conds.push_back(c);
  } else {
    for (int a = 0; a < A; ++a)
      if (attrs[size_t(a)]) {
        Mat<S> c = Mat<S>::Zero(1, A);
        c(0, a) = S(1);
        conds.push_back(c);
      }
  }
  const Eigen::Index R = K * Eigen::Index(1 + conds.size());
  Mat<S> xs(R, x.cols()), cs = Mat<S>::Zero(R, A), eps;
  std::vector<uint8_t> null(size_t(R), 0);
  for (Eigen::Index j = 0; j <= Eigen::Index(conds.size()); ++j)
    for (Eigen::Index n = 0; n < K; ++n) {
      xs.row(j * K + n) = x.row(n);
      if (j == 0)
        null[size_t(n)] = 1;
      else
        cs.row(j * K + n) = conds[size_t(j - 1)];
    }
  Predict(xs, std::vector<int>(size_t(R), t), cs, null, &eps, nullptr);
  Mat<S> out = eps.topRows(K);
  for (size_t j = 1; j <= conds.size(); ++j) out += S(w) * (eps.middleRows(Eigen::Index(j) * K, K) - eps.topRows(K));
  if (!cfg_.v_prediction) return out;
  const double ab = schedule_.alpha_bar(t);
  return S(std::sqrt(1 - ab)) * x + S(std::sqrt(ab)) * out;
}

template <typename S>
Mat<S> Tfg<S>::Sample(const std::vector<uint8_t>& attrs, int k, int steps, double w, pipeline::Rng* rng) const {
  ZSNAV_CHECK(int(attrs.size()) == cfg_.attributes) << "Tfg::Sample(): attributes";
  const std::vector<int> ts = RespacedSteps(schedule_.steps(), steps);
  Mat<S> x(k, image_size());
  for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = static_cast<S>(rng->Normal());
  for (size_t i = 0; i < ts.size(); ++i) {
    const int t = ts[i];
    const double ab = schedule_.alpha_bar(t), ab_prev = i + 1 < ts.size() ? schedule_.alpha_bar(ts[i + 1]) : 1.0;
    Mat<S> eps = GuidedNoise(x, t, attrs, w);
    DdimStep(&x, eps, ab, ab_prev);
  }
  return x.cwiseMax(S(-1)).cwiseMin(S(1));
}

template <typename S>
void Tfg<S>::VisitParameters(ParameterVisitor<S>* v, const std::string& prefix) {
  unet_.VisitParameters(v, Join(prefix, "unet"));
  t1_.VisitParameters(v, Join(prefix, "time.0"));
  t2_.VisitParameters(v, Join(prefix, "time.1"));
  c1_.VisitParameters(v, Join(prefix, "cond.0"));
  c2_.VisitParameters(v, Join(prefix, "cond.1"));
  null_.name = Join(prefix, "cond.null");
  v->Visit(&null_);
}

template class Tfg<float>;
template class Tfg<double>;

}  // namespace zsnav::models
