// The Baseline network (label gradcheck): every parameter's gradient through
// a batched rollout with an episode reset against finite differences, and
// the batched step against one environment at a time.
#include <gtest/gtest.h>

#include "models/baselines/baseline_net.h"
#include "tests/support/grad_check.h"

namespace zsnav::models {
namespace {

using testing::GradCheck;
using testing::GradCheckEntry;
using testing::RandomMat;
using M = Mat<double>;

BaselineConfig Small() {
  BaselineConfig c;
  c.channels = 3, c.side = 2, c.classes = 2, c.attributes = 3, c.det_dim = 2;
  c.img_emb = 3, c.tgt_emb = 2, c.det_emb = 2, c.act_emb = 2, c.mix = 2, c.hidden = 3;
  return c;
}

struct Data {
  std::vector<M> maps, target, det, prev;
  std::vector<std::vector<uint8_t>> resets;
};

Data MakeData(const BaselineConfig& c, int T, int B) {
  Data d;
  for (int t = 0; t < T; ++t) {
    d.maps.push_back(RandomMat(B, c.map_dim(), 10 + uint64_t(t)));
    d.target.push_back(RandomMat(B, c.target_dim(), 20 + uint64_t(t)));
    d.det.push_back(RandomMat(B, c.det_input(), 30 + uint64_t(t)));
    d.prev.push_back(RandomMat(B, kNumActions, 40 + uint64_t(t)));
    d.resets.push_back(std::vector<uint8_t>(size_t(B), 0));
  }
  d.resets[0].assign(size_t(B), 1);
  d.resets[2][1] = 1;  // environment 1 begins a new episode at step 2
  return d;
}

// Runs the rollout; logits and values stacked (T·B rows).
void RunRollout(const BaselineNet<double>& net, const Data& d, int B, BaselineNet<double>::Rollout* r, M* logits, M* values) {
  const int T = int(d.maps.size());
  net.Begin(B, T, r);
  M h = M::Zero(B, net.config().hidden), c = h, lo, va;
  logits->resize(T * B, kNumActions), values->resize(T * B, 1);
  for (int t = 0; t < T; ++t) {
    for (int n = 0; n < B; ++n)
      if (d.resets[size_t(t)][size_t(n)]) h.row(n).setZero(), c.row(n).setZero();
    BaselineNet<double>::Input in{&d.maps[size_t(t)], &d.target[size_t(t)], &d.det[size_t(t)], &d.prev[size_t(t)]};
    net.Step(in, &h, &c, &lo, &va, r);
    logits->middleRows(t * B, B) = lo, values->middleRows(t * B, B) = va;
  }
}

TEST(GradCheck, BaselineRolloutWithReset) {
  const BaselineConfig cfg = Small();
  pipeline::Rng rng(1);
  BaselineNet<double> net(cfg, &rng);
  // Larger actor/critic weights than SAVN's init, so every path is exercised.
  net.actor.weight.value = RandomMat(kNumActions, cfg.hidden, 2);
  net.critic.weight.value = RandomMat(1, cfg.hidden, 3);
  const int T = 4, B = 2;
  Data d = MakeData(cfg, T, B);
  const M rl = RandomMat(T * B, kNumActions, 4), rv = RandomMat(T * B, 1, 5);
  BaselineNet<double>::Rollout r;
  std::vector<GradCheckEntry> entries;
  for (auto* q : CollectParams<double>(&net)) entries.push_back({q->name, &q->value, &q->grad});
  auto loss = [&] {
    M lo, va;
    RunRollout(net, d, B, &r, &lo, &va);
    return lo.cwiseProduct(rl).sum() + va.cwiseProduct(rv).sum();
  };
  auto rep = GradCheck().Check(entries, loss, [&] {
    ZeroGrad<double>(&net);
    M lo, va;
    RunRollout(net, d, B, &r, &lo, &va);
    net.Backward(r, rl, rv, d.resets);
  });
  EXPECT_TRUE(rep.ok) << rep.table;
  EXPECT_GT(rep.checked, 100);
}

TEST(Baseline, BatchedStepEqualsOneEnvironmentAtATime) {
  const BaselineConfig cfg = Small();
  pipeline::Rng rng(7);
  BaselineNet<double> net(cfg, &rng);
  const int T = 4, B = 3;
  Data d = MakeData(cfg, T, B);
  BaselineNet<double>::Rollout r;
  M lo, va;
  RunRollout(net, d, B, &r, &lo, &va);
  for (int n = 0; n < B; ++n) {
    Data one;
    for (int t = 0; t < T; ++t) {
      one.maps.push_back(d.maps[size_t(t)].row(n));
      one.target.push_back(d.target[size_t(t)].row(n));
      one.det.push_back(d.det[size_t(t)].row(n));
      one.prev.push_back(d.prev[size_t(t)].row(n));
      one.resets.push_back({d.resets[size_t(t)][size_t(n)]});
    }
    M l1, v1;
    RunRollout(net, one, 1, &r, &l1, &v1);
    for (int t = 0; t < T; ++t) {
      EXPECT_LT((l1.row(t) - lo.row(t * B + n)).cwiseAbs().maxCoeff(), 1e-12);
      EXPECT_NEAR(v1(t, 0), va(t * B + n, 0), 1e-12);
    }
  }
}

TEST(Baseline, ConfigJsonRoundTripAndRefusal) {
  BaselineConfig c = Small();
  auto back = BaselineConfigFromJson(BaselineConfigToJson(c), "test");
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(BaselineConfigToJson(back.value()), BaselineConfigToJson(c));
  pipeline::Json bad = BaselineConfigToJson(c);
  bad["hidden"] = 0;
  auto s = BaselineConfigFromJson(bad, "ckpt.h5");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.status().ToString().find("ckpt.h5"), std::string::npos);
  bad = BaselineConfigToJson(c);
  bad["hiden"] = 3;
  EXPECT_FALSE(BaselineConfigFromJson(bad, "ckpt.h5").ok());
}

}  // namespace
}  // namespace zsnav::models
