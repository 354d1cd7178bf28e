// The navigation-network interface: a test-only linear policy trains,
// resumes, is selected and evaluated through the same code as the
// Baseline; gradients through the interface match finite differences;
// select ranks by the kinds a run trained on; evaluation on the training
// scenes draws starts as val and test do.
#include <gtest/gtest.h>

#include <algorithm>

#include "data/env/episode_sampler.h"
#include "models/baselines/baseline_nav.h"
#include "models/nav/registry.h"
#include "pipeline/artifact.h"
#include "stages/eval/evaluate.h"
#include "stages/nav/train.h"
#include "stages/world/world_stages.h"
#include "tests/support/linear_nav.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

using models::Mat;
using F = Mat<float>;

// L = Σ_t <r_t, logits_t> + <q_t, values_t> over a T-step rollout of B
// slots; its derivative along a random direction of every parameter,
// analytic (Backward; times `bias`, to
// prove the check fails on a wrong one) against central differences.
// Returns |analytic − numeric| / (|analytic| + |numeric|).
double DirectionalMismatch(models::NavNet* net, double bias = 1.0) {
  const models::NavShape s = net->shape();
  const int B = 3, T = 4;
  pipeline::Rng rng(7);
  auto rnd = [&](int r, int c, double scale) {
    F m(r, c);
    for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = float(scale * (rng.Uniform() - 0.5));
    return m;
  };
  std::vector<F> maps, tgt, det, prev;
  for (int t = 0; t < T; ++t) {
    maps.push_back(rnd(B, s.map_dim(), 2)), tgt.push_back(rnd(B, s.target_dim(), 2));
    det.push_back(rnd(B, s.det_input(), 2)), prev.push_back(rnd(B, models::kNumActions, 2));
  }
  const F r = rnd(T * B, models::kNumActions, 2), q = rnd(T * B, 1, 2);
  std::vector<std::vector<uint8_t>> resets(T, std::vector<uint8_t>(B, 0));
  resets[2][1] = 1;  // slot 1 begins an episode at step 2
  auto loss = [&](models::NavRollout* ro) {
    auto st = net->NewState(B);
    net->Begin(B, T, ro);
    double L = 0;
    F lo, va;
    for (int t = 0; t < T; ++t) {
      for (int n = 0; n < B; ++n)
        if (resets[t][n]) net->BeginEpisode(n, st.get());
      net->Step({&maps[t], &tgt[t], &det[t], &prev[t]}, st.get(), &lo, &va, ro);
      L += double((lo.array() * r.middleRows(t * B, B).array()).sum()) +
           double((va.array() * q.middleRows(t * B, B).array()).sum());
    }
    return L;
  };
  auto params = models::NavParams(net);
  for (auto* p : params) p->ZeroGrad();
  auto ro = net->NewRollout();
  loss(ro.get());
  net->Backward(*ro, r, q, resets);
  std::vector<F> dir;
  double analytic = 0;
  for (auto* p : params) {
    dir.push_back(rnd(int(p->value.rows()), int(p->value.cols()), 2));
    analytic += bias * double((p->grad.array() * dir.back().array()).sum());
  }
  const float eps = 1e-3f;
  auto shifted = [&](float h) {
    for (size_t i = 0; i < params.size(); ++i) params[i]->value += h * dir[i];
    auto r2 = net->NewRollout();
    const double L = loss(r2.get());
    for (size_t i = 0; i < params.size(); ++i) params[i]->value -= h * dir[i];
    return L;
  };
  const double numeric = (shifted(eps) - shifted(-eps)) / (2 * eps);
  return std::abs(analytic - numeric) / (std::abs(analytic) + std::abs(numeric) + 1e-3);
}

models::NavShape SmallShape() {
  models::NavShape s;
  s.channels = 6, s.side = 2, s.classes = 3, s.attributes = 4, s.det_dim = 5;
  return s;
}

TEST(NavNetInterface, LinearGradientsMatchFiniteDifferences) {
  testing::RegisterLinearNav();
  pipeline::Rng init(3);
  auto net = models::FindNavNet("linear-test")->make({{"scale", 0.5}}, SmallShape(), &init, "test");
  ASSERT_TRUE(net.ok()) << net.status().ToString();
  EXPECT_LT(DirectionalMismatch(net.value().get()), 1e-3);
  EXPECT_GT(DirectionalMismatch(net.value().get(), 1.5), 1e-2) << "the check accepts a wrong gradient";
}

// The Baseline through its adapter (BaselineNet<double> has the full
// element-wise check in baseline_test; this one checks the wiring).
TEST(NavNetInterface, BaselineGradientsThroughTheAdapter) {
  pipeline::Rng init(3);
  const pipeline::Json sizes{{"img_emb", 4}, {"tgt_emb", 3}, {"det_emb", 3}, {"act_emb", 2}, {"mix", 3}, {"hidden", 5}};
  auto net = models::FindNavNet("baseline")->make(sizes, SmallShape(), &init, "test");
  ASSERT_TRUE(net.ok()) << net.status().ToString();
  EXPECT_LT(DirectionalMismatch(net.value().get()), 2e-2);
  EXPECT_GT(DirectionalMismatch(net.value().get(), 1.5), 5e-2) << "the check accepts a wrong gradient";
  // A world size given as a setting is refused, naming it.
  auto bad = models::FindNavNet("baseline")->make({{"channels", 3}}, SmallShape(), &init, "test");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().ToString().find("'channels'"), std::string::npos) << bad.status().ToString();
  auto unknown = models::FindNavNet("baseline")->make({{"hiden", 3}}, SmallShape(), &init, "test");
  ASSERT_FALSE(unknown.ok());
  EXPECT_NE(unknown.status().ToString().find("hiden"), std::string::npos) << unknown.status().ToString();
}

TEST(NavNetInterface, RegistryNamesEveryModel) {
  testing::RegisterLinearNav();
  EXPECT_NE(models::FindNavNet("baseline"), nullptr);
  EXPECT_NE(models::FindNavNet("linear-test"), nullptr);
  EXPECT_EQ(models::FindNavNet("nope"), nullptr);
  EXPECT_NE(models::NavNetNames().find("baseline"), std::string::npos);
  TrainOptions o;
  o.model = "nope";
  data::WorldConfig cfg;
  auto s = ResolveTrainSettings(cfg, o);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.status().ToString().find("'nope'"), std::string::npos) << s.status().ToString();
}

class AgentInterfaceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ZSNAV_SKIP_WITHOUT_OSMESA();
    testing::RegisterLinearNav();
    world_ = testing::PerceivedTinyWorld();
  }
  TrainOptions Options(const std::string& out, int64_t steps) {
    TrainOptions o;
    o.world = world_, o.model = "linear-test", o.out = out, o.steps = steps, o.workers = 1, o.quiet = true;
    o.checkpoint_every = 800;
    return o;
  }
  std::string world_;
};

TEST_F(AgentInterfaceTest, ALinearPolicyTrainsResumesIsSelectedAndEvaluated) {
  const std::string dir = testing::FreshDir("agent_linear");
  const auto hooks0 = testing::LinearNavHookCounts();
  TrainReport r;
  ASSERT_TRUE(Train(Options(dir + "/a.h5", 3200), &r).ok());
  const auto hooks1 = testing::LinearNavHookCounts();
  EXPECT_GT(hooks1.begin - hooks0.begin, 0);
  EXPECT_GT(hooks1.end - hooks0.end, 0);
  EXPECT_GE(hooks1.begin - hooks0.begin, hooks1.end - hooks0.end);
  ASSERT_TRUE(Train(Options(dir + "/b.h5", 1600), &r).ok());
  ASSERT_TRUE(Train(Options(dir + "/b.h5", 3200), &r).ok());
  EXPECT_EQ(r.start_step, 1600);
  auto a = LoadModel(dir + "/a.h5"), b = LoadModel(dir + "/b.h5");
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  ASSERT_TRUE(b.ok());
  EXPECT_EQ(a.value().model, "linear-test");
  const auto pa = a.value().Params(), pb = b.value().Params();
  ASSERT_EQ(pa.size(), 4u);
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(pa[i] == pb[i]) << "parameter " << i << " differs after resume";
  // Training moved the weights away from their initial draw.
  pipeline::Rng init(pipeline::SplitSeed(1, "linear-test-init", 0));
  auto fresh = models::FindNavNet("linear-test")->make({{"scale", 0.02}}, a.value().net->shape(), &init, "t");
  EXPECT_FALSE(models::NavParams(fresh.value().get())[0]->value == pa[0]);

  std::string md;
  auto sel = SelectCheckpoint(world_, dir + "/b.h5", &md);
  ASSERT_TRUE(sel.ok()) << sel.status().ToString();
  EXPECT_EQ(sel.value()["ranked_by_kinds"], pipeline::Json::array({"known"}));
  EXPECT_EQ(sel.value()["checkpoints"].size(), ListSnapshots(dir + "/b.h5").size());
  ASSERT_TRUE(pipeline::FileExists(dir + "/b.h5.best.h5"));
  // The ranking is the known-target SR of each snapshot: unseen (and
  // unknown) targets take no part.
  for (const auto& c : sel.value()["checkpoints"]) {
    EvalOptions e;
    e.world = world_, e.agent = "linear-test", e.split = "val", e.seeds = 1, e.checkpoint = c["path"];
    auto ev = Evaluate(e, nullptr);
    ASSERT_TRUE(ev.ok()) << ev.status().ToString();
    for (const auto& row : ev.value()["rows"])
      if (row["kind"] == "known" && row["bucket"] == "L>=1") {
        EXPECT_DOUBLE_EQ(row["sr"].get<double>(), c["sr"].get<double>());
        EXPECT_DOUBLE_EQ(row["spl"].get<double>(), c["spl"].get<double>());
      }
  }
  EvalOptions e;
  e.world = world_, e.agent = "linear-test", e.split = "test", e.seeds = 1, e.checkpoint = dir + "/b.h5.best.h5";
  auto ev = Evaluate(e, &md);
  ASSERT_TRUE(ev.ok()) << ev.status().ToString();
  EXPECT_NE(md.find("linear-test"), std::string::npos);
  // A checkpoint evaluated as another agent is refused, naming both.
  e.agent = "baseline";
  auto wrong = Evaluate(e, nullptr);
  ASSERT_FALSE(wrong.ok());
  EXPECT_NE(wrong.status().ToString().find("linear-test"), std::string::npos) << wrong.status().ToString();
}

TEST_F(AgentInterfaceTest, SelectRanksByTheKindsTrainedOn) {
  const std::string dir = testing::FreshDir("agent_kinds");
  TrainOptions o = Options(dir + "/u.h5", 1600);
  o.targets = "known+unknown";
  TrainReport r;
  ASSERT_TRUE(Train(o, &r).ok());
  auto sel = SelectCheckpoint(world_, dir + "/u.h5", nullptr);
  ASSERT_TRUE(sel.ok()) << sel.status().ToString();
  EXPECT_EQ(sel.value()["ranked_by_kinds"], pipeline::Json::array({"known", "unknown"}));
}

// `evaluate --split train` draws starts with L* >= 2, as val and test have.
TEST_F(AgentInterfaceTest, TrainingSplitEvaluationStartsOutOfView) {
  auto w = LoadNavSplit(world_, 0, false);
  ASSERT_TRUE(w.ok());
  data::TrainingEpisodeSampler training(&w.value().scenes, {0, 1}, 30, 5);
  data::TrainingEpisodeSampler eval(&w.value().scenes, {0, 1}, 100, 5, data::SamplerRule{2, 0, 0});
  int in_view = 0;
  for (int i = 0; i < 2000; ++i) {
    in_view += training.Next().lstar == 1;
    EXPECT_GE(eval.Next().lstar, 2);
  }
  EXPECT_GT(in_view, 0) << "training draws never started in view: the test shows nothing";
}

}  // namespace
}  // namespace zsnav::stages
