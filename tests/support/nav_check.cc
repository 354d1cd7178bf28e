#include "tests/support/nav_check.h"

namespace zsnav::testing {

using models::Mat;
using F = Mat<float>;

models::NavObs NavRolloutData::obs(int t) const {
  const size_t k = size_t(t);
  return {&maps[k], &target[k], &det[k], &prev[k], &uoi[k], &pose[k]};
}

NavRolloutData MakeNavRollout(const models::NavShape& s, int T, uint64_t seed) {
  NavRolloutData d;
  const int B = d.B, I = s.classes, D = s.det_dim, dr = D + 5;
  pipeline::Rng rng(seed);
  for (int t = 0; t < T; ++t) {
    const uint64_t k = seed * 1000 + uint64_t(t) * 10;
    d.maps.push_back(RandomMat(B, s.map_dim(), k + 1).cast<float>());
    F tg = F::Zero(B, s.target_dim());
    tg(0, I) = 1, tg(1, std::min(1, I - 1)) = 1;
    if (s.attributes > 0) tg.rightCols(s.attributes) = RandomMat(B, s.attributes, k + 2).cast<float>();
    d.target.push_back(tg);
    F det = F::Zero(B, s.det_input());
    for (int n = 0; n < B; ++n)
      for (int c = 0; c < I; ++c)
        if ((t + n + c) % 3 != 0) {
          det.row(n).segment(c * dr, D) = RandomMat(1, D, k + 3 + uint64_t(n * 7 + c)).cast<float>();
          det.row(n).segment(c * dr + D, 4) << 0.1f, 0.2f, 0.5f, 0.6f;
          det(n, c * dr + D + 4) = 0.5f + 0.1f * float(c);
        }
    d.det.push_back(det);
    F prev = F::Zero(B, models::kNumActions);
    if (t > 0) prev(0, t % models::kNumActions) = 1, prev(1, (t + 2) % models::kNumActions) = 1;
    d.prev.push_back(prev);
    F u = RandomMat(B, 1 + D, k + 4).cast<float>();
    u(0, 0) = t == 1 ? 0.2f : 0.9f, u(1, 0) = 0;
    d.uoi.push_back(u);
    F p(B, 4);
    for (int n = 0; n < B; ++n)
      p.row(n) << float(rng.Uniform(0, 2)), float(rng.Uniform(0, 2)), float(45 * rng.Below(8)), float(30 * rng.Below(2));
    d.pose.push_back(p);
    d.resets.push_back(std::vector<uint8_t>(size_t(B), 0));
  }
  d.resets[0].assign(size_t(B), 1);
  d.resets[size_t(std::min(2, T - 1))][1] = 1;
  return d;
}

void RunNavRollout(const models::NavNet& net, const NavRolloutData& d, models::NavRollout* r, F* logits, F* values,
                   std::unique_ptr<models::NavState>* state_out) {
  const int T = int(d.maps.size()), B = d.B;
  auto state = net.NewState(B);
  net.Begin(B, T, r);
  F lo, va;
  logits->resize(T * B, models::kNumActions), values->resize(T * B, 1);
  for (int t = 0; t < T; ++t) {
    for (int n = 0; n < B; ++n)
      if (d.resets[size_t(t)][size_t(n)]) net.BeginEpisode(n, state.get());
    net.Step(d.obs(t), state.get(), &lo, &va, r);
    logits->middleRows(t * B, B) = lo, values->middleRows(t * B, B) = va;
  }
  if (state_out) *state_out = std::move(state);
}

GradCheckReport CheckNavRollout(models::NavNet* net, const NavRolloutData& d, const GradCheckOptions& o,
                                const std::function<double(models::NavState*)>& extra,
                                const std::vector<std::string>& frozen) {
  const int T = int(d.maps.size());
  const Mat<double> rl = RandomMat(T * d.B, models::kNumActions, 4), rv = RandomMat(T * d.B, 1, 5);
  std::vector<models::Param<float>*> ps = models::NavParams(net);
  std::vector<Mat<double>> val(ps.size()), grad(ps.size());
  for (size_t k = 0; k < ps.size(); ++k) val[k] = ps[k]->value.cast<double>();
  std::vector<GradCheckEntry> entries;
  auto is_frozen = [&](const std::string& name) {
    for (const auto& f : frozen)
      if (name.rfind(f, 0) == 0) return true;
    return false;
  };
  for (size_t k = 0; k < ps.size(); ++k)
    if (!is_frozen(ps[k]->name)) entries.push_back({ps[k]->name, &val[k], &grad[k]});
  auto r = net->NewRollout();
  auto loss = [&] {
    for (size_t k = 0; k < ps.size(); ++k) ps[k]->value = val[k].cast<float>();
    F lo, va;
    std::unique_ptr<models::NavState> st;
    RunNavRollout(*net, d, r.get(), &lo, &va, &st);
    double j = lo.cast<double>().cwiseProduct(rl).sum() + va.cast<double>().cwiseProduct(rv).sum();
    if (extra) j += extra(st.get());
    return j;
  };
  auto grads = [&] {
    for (size_t k = 0; k < ps.size(); ++k) ps[k]->value = val[k].cast<float>(), ps[k]->ZeroGrad();
    F lo, va;
    RunNavRollout(*net, d, r.get(), &lo, &va);
    net->Backward(*r, rl.cast<float>(), rv.cast<float>(), d.resets);
    for (size_t k = 0; k < ps.size(); ++k) grad[k] = ps[k]->grad.cast<double>();
  };
  GradCheckReport rep = GradCheck(o).Check(entries, loss, grads);
  for (size_t k = 0; k < ps.size(); ++k)
    if (is_frozen(ps[k]->name) && grad[k].cwiseAbs().maxCoeff() != 0) {
      rep.ok = false;
      rep.table += ps[k]->name + ": frozen, but got a gradient\n";
    }
  return rep;
}

}  // namespace zsnav::testing
