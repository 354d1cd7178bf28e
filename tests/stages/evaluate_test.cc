// Metrics and the environment on hand-made data.
#include "stages/eval/evaluate.h"

#include <gtest/gtest.h>

#include "data/env/offline_env.h"

namespace zsnav::stages {
namespace {

TEST(Metrics, SplAndAggregationByKindAndBucket) {
  EpisodeResult ok{0, 5, 10, true, {}, {}}, fail{0, 3, 100, false, {}, {}}, perfect{1, 2, 2, true, {}, {}};
  EXPECT_DOUBLE_EQ(EpisodeSpl(ok), 0.5);
  EXPECT_DOUBLE_EQ(EpisodeSpl(fail), 0.0);
  EXPECT_DOUBLE_EQ(EpisodeSpl(perfect), 1.0);
  EXPECT_DOUBLE_EQ(EpisodeSpl({0, 6, 4, true, {}, {}}), 1.0);  // shorter than L*: capped
  // Two seeds over the same three episodes; seed 1 fails the first.
  EpisodeResult ok_failed{0, 5, 100, false, {}, {}};
  std::vector<std::vector<EpisodeResult>> r = {{ok, fail, perfect}, {ok_failed, fail, perfect}};
  auto rows = Aggregate(r);
  ASSERT_EQ(rows.size(), 8u);
  const MetricRow& known1 = rows[0];
  EXPECT_EQ(known1.kind, "known");
  EXPECT_EQ(known1.bucket, "L>=1");
  EXPECT_EQ(known1.episodes, 2);
  EXPECT_DOUBLE_EQ(known1.sr, 25.0);  // seeds: 50%, 0%
  EXPECT_NEAR(known1.sr_std, 35.355, 1e-3);
  EXPECT_DOUBLE_EQ(known1.spl, 12.5);
  const MetricRow& known5 = rows[1];
  EXPECT_EQ(known5.episodes, 1);  // only L* >= 5
  EXPECT_DOUBLE_EQ(known5.sr, 50.0);
  const MetricRow& all = rows[6];
  EXPECT_EQ(all.kind, "all");
  EXPECT_EQ(all.episodes, 3);
  EXPECT_NEAR(all.sr, (200.0 / 3 + 100.0 / 3) / 2, 1e-9);
  EXPECT_EQ(rows[2].kind, "unknown");
  EXPECT_DOUBLE_EQ(rows[2].sr, 100.0);
}

// A corridor of 3 cells, target visible only from the last cell.
data::NavData Corridor() {
  data::NavData d;
  d.scene = "corridor";
  // states: cell 0..2, rotation 0 only (enough for the table lookup).
  for (int c = 0; c < 3; ++c) d.states.insert(d.states.end(), {c, 0, 0, 0});
  d.next = {1, -1, -1, -1, -1, 2, -1, -1, -1, -1, -1, -1, -1, -1, -1};
  d.targets = {7, 0};
  d.dist = {2, 1, 0};
  d.optimal_action = {0, 0, 5};
  return d;
}

TEST(OfflineEnv, RewardsDoneAndStepLimit) {
  std::vector<data::NavData> scenes{Corridor()};
  data::OfflineEnv env(&scenes);
  data::Episode ep;
  ep.target_class = 7;
  ep.max_steps = 10;
  env.Reset(ep);
  auto r = env.Step(1);  // RotateLeft fails here: stays
  EXPECT_FALSE(r.moved);
  EXPECT_FLOAT_EQ(r.reward, -0.01f);
  EXPECT_EQ(env.state(), 0);
  r = env.Step(0);
  EXPECT_TRUE(r.moved);
  EXPECT_EQ(r.state, 1);
  r = env.Step(5);  // Done too early: ends, no success
  EXPECT_TRUE(r.done);
  EXPECT_FALSE(r.success);
  EXPECT_FLOAT_EQ(r.reward, -0.01f);
  env.Reset(ep);
  env.Step(0);
  env.Step(0);
  r = env.Step(5);
  EXPECT_TRUE(r.success);
  EXPECT_FLOAT_EQ(r.reward, 5.0f - 0.01f);
  ep.max_steps = 3;
  env.Reset(ep);
  env.Step(1);
  env.Step(1);
  r = env.Step(1);
  EXPECT_TRUE(r.done);  // limit
  EXPECT_FALSE(r.success);
}

TEST(OfflineEnv, OracleScoresFullSplAndRandomIsSeeded) {
  std::vector<data::NavData> scenes{Corridor()};
  data::Episode ep;
  ep.target_class = 7;
  ep.lstar = 3;  // two moves and Done
  std::vector<data::Episode> eps(5, ep);
  models::OracleAgent oracle;
  auto res = RunEpisodes(scenes, eps, &oracle, 0);
  for (const auto& r : res) {
    EXPECT_TRUE(r.success);
    EXPECT_EQ(r.length, 3);
    EXPECT_DOUBLE_EQ(EpisodeSpl(r), 1.0);
  }
  models::RandomAgent a, b, c;
  std::vector<data::Episode> many(40, ep);
  auto ra = RunEpisodes(scenes, many, &a, 4), rb = RunEpisodes(scenes, many, &b, 4);
  auto rc = RunEpisodes(scenes, many, &c, 5);
  std::vector<int> la, lb, lc;
  for (size_t i = 0; i < ra.size(); ++i)
    la.push_back(ra[i].length), lb.push_back(rb[i].length), lc.push_back(rc[i].length);
  EXPECT_EQ(la, lb);  // the same seed, the same episodes
  EXPECT_NE(la, lc);  // another seed, other ones
}

}  // namespace
}  // namespace zsnav::stages
