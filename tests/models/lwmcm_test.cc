// The LWMCM network (label gradcheck): its whole rollout (episode reset,
// done reminder, MCFM, MOGL over the block-diagonal stack, CCA-SSG and
// L_mcfm as outer losses) against finite differences; the outer gradient
// after inner steps equals the gradient of a net sitting at the adapted
// parameters (first order); DAT's positions and the object graph by hand;
// a state exported mid-episode continues identically.
#include <gtest/gtest.h>

#include "models/lwmcm/lwmcm_net.h"
#include "models/lwmcm/object_graph.h"
#include "models/nav/registry.h"
#include "tests/support/grad_check.h"

namespace zsnav::models {
namespace {

using testing::RandomMat;
using F = Mat<float>;

constexpr int kI = 3, kD = 4, kA = 2;

NavShape Shape() {
  NavShape s;
  s.channels = 2, s.side = 2, s.classes = kI, s.attributes = kA, s.det_dim = kD;
  return s;
}

pipeline::Json Settings(pipeline::Json over = pipeline::Json::object()) {
  pipeline::Json j = LwmcmSettingsFor("tiny");
  j["policy"] = {{"img_emb", 2}, {"tgt_emb", 2}, {"det_emb", 3}, {"act_emb", 2}, {"mix", 2}, {"hidden", 3}};
  j["gcn_out"] = 3, j["cca_window"] = 3, j["proximity"] = 2.0;
  return MergeSettings(j, over);
}

std::unique_ptr<LwmcmNet> Make(const pipeline::Json& over) {
  pipeline::Rng rng(3);
  auto n = MakeLwmcmNavNet(Settings(over), Shape(), &rng, "test");
  EXPECT_TRUE(n.ok()) << n.status().ToString();
  return std::unique_ptr<LwmcmNet>(static_cast<LwmcmNet*>(n.take().release()));
}

// T steps of B = 2 slots: slot 0 seeks an unlabeled class (CLS high on most
// steps), slot 1 a known class and begins a new episode at step 2.
struct Data {
  std::vector<F> maps, target, det, prev, uoi, pose;
  std::vector<std::vector<uint8_t>> resets;
};

Data MakeData(int T) {
  const int B = 2, dr = kD + 5;
  Data d;
  pipeline::Rng rng(9);
  for (int t = 0; t < T; ++t) {
    d.maps.push_back(RandomMat(B, 2 * 4, 10 + uint64_t(t)).cast<float>());
    F tg = F::Zero(B, kI + 1 + kA);
    tg(0, kI) = 1, tg(1, 1) = 1;
    tg.rightCols(kA) = RandomMat(B, kA, 20 + uint64_t(t)).cast<float>();
    d.target.push_back(tg);
    F det = F::Zero(B, kI * dr);
    for (int n = 0; n < B; ++n)
      for (int c = 0; c < kI; ++c)
        if ((t + n + c) % 3 != 0) {
          det.row(n).segment(c * dr, kD) = RandomMat(1, kD, 100 + uint64_t(t * 10 + n * 3 + c)).cast<float>();
          det(n, c * dr + kD + 4) = 0.5f + 0.1f * float(c);
        }
    d.det.push_back(det);
    d.prev.push_back(F::Zero(B, kNumActions));
    F u = RandomMat(B, 1 + kD, 30 + uint64_t(t)).cast<float>();
    u(0, 0) = t == 1 ? 0.2f : 0.9f, u(1, 0) = 0;
    d.uoi.push_back(u);
    F p(B, 4);
    for (int n = 0; n < B; ++n)
      p.row(n) << float(rng.Uniform(0, 2)), float(rng.Uniform(0, 2)), float(45 * rng.Below(8)), float(30 * rng.Below(2));
    d.pose.push_back(p);
    d.resets.push_back(std::vector<uint8_t>(size_t(B), 0));
  }
  d.resets[0].assign(size_t(B), 1);
  d.resets[2][1] = 1;
  return d;
}

// Runs the rollout on a fresh state; logits and values stacked (T·B rows).
void Run(const LwmcmNet& net, const Data& d, NavRollout* r, F* logits, F* values, InnerStats* stats,
         std::unique_ptr<NavState>* state_out = nullptr) {
  const int T = int(d.maps.size()), B = 2;
  auto state = net.NewState(B);
  net.Begin(B, T, r);
  F lo, va;
  logits->resize(T * B, kNumActions), values->resize(T * B, 1);
  for (int t = 0; t < T; ++t) {
    for (int n = 0; n < B; ++n)
      if (d.resets[size_t(t)][size_t(n)]) net.BeginEpisode(n, state.get());
    NavObs in{&d.maps[size_t(t)], &d.target[size_t(t)], &d.det[size_t(t)], &d.prev[size_t(t)],
              &d.uoi[size_t(t)],  &d.pose[size_t(t)]};
    net.Step(in, state.get(), &lo, &va, r);
    logits->middleRows(t * B, B) = lo, values->middleRows(t * B, B) = va;
  }
  *stats = LwmcmNet::TakeInner(state.get());
  if (state_out) *state_out = std::move(state);
}

// Every parameter of `net` (double mirrors of the float values) against
// finite differences of J = <rl, logits> + <rv, values> + (inner losses
// trained in the outer loop) / B.
void CheckRollout(LwmcmNet* net, bool outer_inner_losses, const char* what) {
  const bool mcfm_outer = outer_inner_losses && !net->config().meta_mcfm && net->config().mcfm;
  const bool cca_outer = outer_inner_losses && !net->config().meta_mogl && net->config().mogl;
  const int T = 5;
  const Data d = MakeData(T);
  const Mat<double> rl = RandomMat(T * 2, kNumActions, 4), rv = RandomMat(T * 2, 1, 5);
  std::vector<Param<float>*> ps = NavParams(net);
  std::vector<Mat<double>> val(ps.size()), grad(ps.size());
  for (size_t k = 0; k < ps.size(); ++k) val[k] = ps[k]->value.cast<double>();
  std::vector<testing::GradCheckEntry> entries;
  for (size_t k = 0; k < ps.size(); ++k) entries.push_back({ps[k]->name, &val[k], &grad[k]});
  auto r = net->NewRollout();
  auto loss = [&] {
    for (size_t k = 0; k < ps.size(); ++k) ps[k]->value = val[k].cast<float>();
    F lo, va;
    InnerStats st;
    Run(*net, d, r.get(), &lo, &va, &st);
    double j = lo.cast<double>().cwiseProduct(rl).sum() + va.cast<double>().cwiseProduct(rv).sum();
    if (outer_inner_losses) j += (st.mcfm_loss + st.cca_loss) / 2.0;
    return j;
  };
  auto grads = [&] {
    for (size_t k = 0; k < ps.size(); ++k) ps[k]->value = val[k].cast<float>(), ps[k]->ZeroGrad();
    F lo, va;
    InnerStats st;
    Run(*net, d, r.get(), &lo, &va, &st);
    if (mcfm_outer) {
      EXPECT_GT(st.mcfm_steps, 0) << what << ": no MCFM step: the check shows nothing of it";
    }
    if (cca_outer) {
      EXPECT_GT(st.cca_steps, 0) << what << ": no CCA-SSG step";
    }
    net->Backward(*r, rl.cast<float>(), rv.cast<float>(), d.resets);
    for (size_t k = 0; k < ps.size(); ++k) grad[k] = ps[k]->grad.cast<double>();
  };
  testing::GradCheckOptions o;
  o.eps = 1e-2, o.tolerance = 4e-3, o.abs_floor = 2e-4, o.max_elements = 60;
  auto rep = testing::GradCheck(o).Check(entries, loss, grads);
  EXPECT_TRUE(rep.ok) << what << "\n" << rep.table;
  EXPECT_GT(rep.checked, 100) << what;
}

TEST(GradCheck, LwmcmRolloutWithInnerLossesInTheOuterLoop) {
  // Not meta-learned: L_mcfm trains the shared α (and the A3C loss W_R3
  // through f_t'), L_cca the shared β over each slot's block-diagonal
  // window; the inner steps are off. L_cca takes its window's nodes as
  // constants, so each is checked with the other module's path closed.
  auto a = Make({{"meta_mcfm", false}, {"l_cca", false}});
  CheckRollout(a.get(), true, "L_mcfm in the outer loop");
  auto b = Make({{"meta_mogl", false}, {"mcfm", false}, {"edge_drop", 0.3}, {"feature_mask", 0.25}});
  CheckRollout(b.get(), true, "L_cca in the outer loop");
}

TEST(GradCheck, LwmcmRolloutAttributeTargetAndNoMogl) {
  // Inner rates 0: α_i = α and β_i = β exactly; α has no outer step
  // (Algorithm 1), so only ψ and β are checked through the A3C terms.
  auto a = Make({{"tfg_uoi", false}, {"lambda1", 0.0}, {"lambda2", 0.0}, {"mcfm", false}});
  CheckRollout(a.get(), false, "attribute target");
  auto b = Make({{"mogl", false}, {"lambda1", 0.0}, {"meta_mcfm", false}, {"l_mcfm", false}});
  CheckRollout(b.get(), false, "no MOGL");
}

TEST(Lwmcm, OuterGradientIsTheGradientAtTheAdaptedParameters) {
  // A step whose inner steps (MCFM on slot 0, CCA-SSG on both) run before
  // it acts: its outer gradient equals that of a net that adapts nothing
  // stepped from the same buffers with α_i, β_i set to the adapted ones
  // (first order: ∂β_i/∂β taken as I).
  auto net = Make({{"lambda1", 0.5}, {"lambda2", 0.5}});
  Data d = MakeData(4);
  auto obs = [&](int t) {
    return NavObs{&d.maps[size_t(t)], &d.target[size_t(t)], &d.det[size_t(t)], &d.prev[size_t(t)],
                  &d.uoi[size_t(t)],  &d.pose[size_t(t)]};
  };
  // Three steps fill the episode buffer (a class seen, now out of view, makes Ô).
  auto state = net->NewState(2);
  auto warm = net->NewRollout();
  net->Begin(2, 3, warm.get());
  F lo, va;
  for (int t = 0; t < 3; ++t) net->Step(obs(t), state.get(), &lo, &va, warm.get());
  LwmcmNet::TakeInner(state.get());
  std::vector<F> a0, a1;
  F b0, b1;
  LwmcmNet::Adapted(*state, 0, &a0, &b0);
  const std::unique_ptr<NavState> before = state->Clone();
  auto r = net->NewRollout();
  net->Begin(2, 1, r.get());
  net->Step(obs(3), state.get(), &lo, &va, r.get());
  const InnerStats st = LwmcmNet::TakeInner(state.get());
  ASSERT_GT(st.cca_steps, 0);
  ASSERT_GT(st.mcfm_steps, 0);
  LwmcmNet::Adapted(*state, 0, &a1, &b1);
  EXPECT_GT((b1 - b0).norm(), 1e-6) << "the inner step did not move beta: the test shows nothing";
  EXPECT_GT((a1[2] - a0[2]).norm(), 1e-6) << "the inner step did not move W_R3";
  const F rl = RandomMat(2, kNumActions, 6).cast<float>(), rv = RandomMat(2, 1, 7).cast<float>();
  const std::vector<std::vector<uint8_t>> no_reset{{0, 0}};
  for (auto* p : NavParams(net.get())) p->ZeroGrad();
  net->Backward(*r, rl, rv, no_reset);

  auto ref = Make({{"lambda1", 0.0}, {"lambda2", 0.0}});
  const auto pn = NavParams(net.get()), pr = NavParams(ref.get());
  ASSERT_EQ(pn.size(), pr.size());
  for (size_t k = 0; k < pn.size(); ++k) pr[k]->value = pn[k]->value;
  // The state before the step with each slot's α_i, β_i replaced by the
  // adapted ones (a slot's row: sum, last pose, count, α_i, β_i, window).
  std::map<std::string, F> ex, adapted;
  before->Export(&ex, "");
  state->Export(&adapted, "");
  const Eigen::Index off = kI * kD + kI * 4 + kI, len = kD * kD + kD * kPosDim + kD * kD + Eigen::Index(b1.size());
  for (int n = 0; n < 2; ++n) ex["slots"].row(n).segment(off, len) = adapted["slots"].row(n).segment(off, len);
  auto rs = ref->NewState(2);
  ASSERT_TRUE(rs->Import(ex, "", "test").ok());
  auto rr = ref->NewRollout();
  ref->Begin(2, 1, rr.get());
  F lo2, va2;
  ref->Step(obs(3), rs.get(), &lo2, &va2, rr.get());
  EXPECT_LT((lo2 - lo).cwiseAbs().maxCoeff(), 1e-5);
  for (auto* p : pr) p->ZeroGrad();
  ref->Backward(*rr, rl, rv, no_reset);
  for (size_t k = 0; k < pn.size(); ++k) {
    const double scale = std::max(1.0f, pn[k]->grad.cwiseAbs().maxCoeff());
    EXPECT_LT((pn[k]->grad - pr[k]->grad).cwiseAbs().maxCoeff(), 1e-5 * scale) << pn[k]->name;
  }
  EXPECT_EQ(pn.back()->name, "mogl.w_g.weight");
  EXPECT_GT(pn.back()->grad.cwiseAbs().maxCoeff(), 1e-6);
}

TEST(Lwmcm, ReptileCarriesAlphaTowardsWhatAnEpisodeAdaptedTo) {
  for (const char* outer : {"none", "reptile"}) {
    auto net = Make({{"lambda1", 0.5}, {"alpha_outer", outer}});
    Data d = MakeData(5);
    auto state = net->NewState(2);
    auto r = net->NewRollout();
    net->Begin(2, 5, r.get());
    F lo, va;
    for (int t = 0; t < 4; ++t)
      net->Step({&d.maps[size_t(t)], &d.target[size_t(t)], &d.det[size_t(t)], &d.prev[size_t(t)], &d.uoi[size_t(t)],
                 &d.pose[size_t(t)]},
                state.get(), &lo, &va, r.get());
    ASSERT_GT(LwmcmNet::TakeInner(state.get()).mcfm_steps, 0);
    std::vector<F> ai;
    F beta;
    LwmcmNet::Adapted(*state, 0, &ai, &beta);
    net->BeginEpisode(0, state.get());  // slot 0's episode ends
    net->Step({&d.maps[4], &d.target[4], &d.det[4], &d.prev[4], &d.uoi[4], &d.pose[4]}, state.get(), &lo, &va,
              r.get());
    auto ps = NavParams(net.get());
    for (auto* p : ps) p->ZeroGrad();
    std::vector<std::vector<uint8_t>> resets(5, std::vector<uint8_t>(2, 0));
    resets[4][0] = 1;
    net->Backward(*r, F::Zero(10, kNumActions), F::Zero(10, 1), resets);
    for (int k = 0; k < 3; ++k) {
      const Param<float>* a = nullptr;
      for (auto* p : ps)
        if (p->name == std::string("mcfm.w_r") + char('1' + k) + ".weight") a = p;
      ASSERT_NE(a, nullptr);
      const F want = std::string(outer) == "reptile" ? F((a->value - ai[size_t(k)]) / 2.0f)
                                                     : F(F::Zero(a->value.rows(), a->value.cols()));
      EXPECT_LT((a->grad - want).cwiseAbs().maxCoeff(), 1e-6) << outer << " " << a->name;
      if (k == 2) {
        EXPECT_GT((a->value - ai[2]).norm(), 1e-6) << "the episode adapted nothing: the test shows nothing";
      }
    }
  }
}

TEST(Lwmcm, EgocentricPositionsAndObjectGraphByHand) {
  // Seen at (0, 1) facing +z; now at the origin facing +x: it lies to the left.
  const float now[4] = {0, 0, 90, 0}, then[4] = {0, 1, 0, 30};
  float p[6];
  EgocentricPosition(now, then, p);
  EXPECT_NEAR(p[0], -1, 1e-6);
  EXPECT_NEAR(p[1], 0, 1e-6);
  EXPECT_NEAR(p[2], -1, 1e-6);  // sin(-90°)
  EXPECT_NEAR(p[5], std::cos(30 * 3.14159265 / 180), 1e-6);
  EgocentricPosition(now, now, p);
  const float in_view[6] = {0, 0, 0, 1, 0, 1};
  for (int k = 0; k < 6; ++k) EXPECT_NEAR(p[k], in_view[k], 1e-6);
  // Classes 0, 1 in view; 2 seen 3 m away; 3 never seen; the target in view.
  F pos = F::Zero(4, 6);
  pos.row(0) << 0, 0, 0, 1, 0, 1;
  pos.row(1) = pos.row(0);
  pos.row(2) << 3, 0, 0, 1, 0, 1;
  auto a = ObjectAdjacency(pos, {1, 1, 1, 0}, {1, 1, 0, 0}, true, 1.5);
  F want = F::Zero(5, 5);
  want(0, 1) = want(1, 0) = 1, want(0, 4) = want(4, 0) = 1, want(1, 4) = want(4, 1) = 1;
  EXPECT_EQ(a, want);
  EXPECT_EQ(ObjectAdjacency(pos, {1, 1, 1, 0}, {1, 1, 0, 0}, true, 4.0)(0, 2), 1);
  EXPECT_EQ(ObjectAdjacency(pos, {1, 1, 1, 0}, {1, 1, 0, 0}, false, 1.5).col(4).sum(), 0);
  // Â: node 3 alone keeps its self loop (1); node 0 has degree 3 with its loop.
  const graph::SpMat n = graph::NormalizedFromDense(want);
  EXPECT_NEAR(n.coeff(3, 3), 1, 1e-6);
  EXPECT_NEAR(n.coeff(0, 1), 1.0 / 3, 1e-6);
}

TEST(Lwmcm, NormalizedFromDenseEqualsTheBoostGraphReference) {
  pipeline::Rng rng(5);
  for (int trial = 0; trial < 20; ++trial) {
    const int n = 2 + int(rng.Below(20));
    F adj = F::Zero(n, n);
    graph::UGraph g(static_cast<size_t>(n));
    for (int i = 0; i < n; ++i)
      for (int j = i + 1; j < n; ++j)
        if (rng.Bernoulli(0.3)) adj(i, j) = adj(j, i) = 1, boost::add_edge(size_t(i), size_t(j), g);
    const F fast = F(graph::NormalizedFromDense(adj)), slow = F(graph::NormalizedAdjacency(g));
    EXPECT_LT((fast - slow).cwiseAbs().maxCoeff(), 1e-6) << "trial " << trial;
    // With a drop: the same draws as graph::DropEdges over the same edges.
    pipeline::Rng r1(trial), r2(trial);
    const F dropped = F(graph::NormalizedFromDense(adj, 0.4, &r1));
    const F ref = F(graph::NormalizedAdjacency(graph::DropEdges(g, 0.4, &r2)));
    EXPECT_LT((dropped - ref).cwiseAbs().maxCoeff(), 1e-6) << "trial " << trial;
  }
}

TEST(Lwmcm, ExportedStateContinuesIdentically) {
  auto net = Make(pipeline::Json::object());
  Data d = MakeData(5);
  auto s = net->NewState(2);
  auto r = net->NewRollout();
  net->Begin(2, 5, r.get());
  F lo, va;
  auto obs = [&](int t) {
    return NavObs{&d.maps[size_t(t)], &d.target[size_t(t)], &d.det[size_t(t)], &d.prev[size_t(t)],
                  &d.uoi[size_t(t)],  &d.pose[size_t(t)]};
  };
  for (int t = 0; t < 3; ++t) net->Step(obs(t), s.get(), &lo, &va, r.get());
  std::map<std::string, F> ex;
  s->Export(&ex, "w0/");
  auto s2 = net->NewState(2);
  ASSERT_TRUE(s2->Import(ex, "w0/", "test").ok());
  auto r2 = net->NewRollout();
  net->Begin(2, 2, r2.get());
  F lo2, va2;
  for (int t = 3; t < 5; ++t) {
    net->Step(obs(t), s.get(), &lo, &va, r.get());
    net->Step(obs(t), s2.get(), &lo2, &va2, r2.get());
    EXPECT_EQ(lo, lo2) << "step " << t;
    EXPECT_EQ(va, va2);
  }
  ex["w0/slots"].resize(2, 3);
  EXPECT_FALSE(s2->Import(ex, "w0/", "ckpt.h5").ok());
}

TEST(Lwmcm, SettingsAreCheckedAndNamed) {
  pipeline::Rng rng(1);
  auto bad = MakeLwmcmNavNet(Settings({{"gcn_out", 0}}), Shape(), &rng, "over.json");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().ToString().find("gcn_out"), std::string::npos) << bad.status().ToString();
  auto unknown = MakeLwmcmNavNet(Settings({{"lambda3", 1}}), Shape(), &rng, "over.json");
  ASSERT_FALSE(unknown.ok());
  EXPECT_NE(unknown.status().ToString().find("lambda3"), std::string::npos) << unknown.status().ToString();
  NavShape no_det = Shape();
  no_det.det_dim = 0;
  EXPECT_FALSE(MakeLwmcmNavNet(Settings(), no_det, &rng, "w").ok());
  // The config round-trips through a checkpoint's model_config.
  auto net = Make(pipeline::Json::object());
  auto back = LoadLwmcmNavNet(net->ConfigJson(), "ckpt.h5");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back.value()->ConfigJson(), net->ConfigJson());
  EXPECT_EQ(back.value()->shape(), Shape());
}

}  // namespace
}  // namespace zsnav::models
