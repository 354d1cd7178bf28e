// TrainSettings: every profile's defaults are valid for every model, each
// field out of range is refused by name, JSON round-trips, unknown keys
// are errors, and --config and flags override in that order.
#include "stages/nav/train_settings.h"

#include <gtest/gtest.h>

#include "models/nav/registry.h"
#include "pipeline/artifact.h"
#include "stages/nav/curves.h"
#include "stages/nav/train.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

using pipeline::Json;

// Curves with a model's own columns read back as written; a non-finite
// value (a diverged loss) is written and plotted without harm (the plot
// once divided by it inside OpenCV).
TEST(Curves, ExtraColumnsRoundTripAndNonFiniteValuesPlot) {
  const std::string dir = testing::FreshDir("curves_extra");
  std::vector<CurveRow> rows(3);
  for (int k = 0; k < 3; ++k) {
    rows[size_t(k)].step = 100 * (k + 1), rows[size_t(k)].episodes = k, rows[size_t(k)].reward = 0.5 * k;
    rows[size_t(k)].a3c_loss = 1.5;
    rows[size_t(k)].extra = {{"mcfm_loss", k == 1 ? INFINITY : 2.0 + k}, {"cca_rate", 0.25}};
  }
  ASSERT_TRUE(WriteCurves(dir + "/c.csv", dir + "/c.png", rows).ok());
  EXPECT_TRUE(pipeline::FileExists(dir + "/c.png"));
  auto back = ReadCurves(dir + "/c.csv");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  ASSERT_EQ(back.value().size(), 3u);
  EXPECT_EQ(back.value()[2].extra[0].first, "mcfm_loss");
  EXPECT_DOUBLE_EQ(back.value()[2].extra[0].second, 4.0);
  EXPECT_DOUBLE_EQ(back.value()[0].a3c_loss, 1.5);
  EXPECT_FALSE(std::isfinite(back.value()[1].extra[0].second));
  // A run's curves from before the A3C loss column still resume.
  ASSERT_TRUE(pipeline::WriteFileAtomic(dir + "/old.csv", "step,episodes,reward,success_rate,episode_length,seconds\n"
                                                          "100,2,0.5,10.0,9.0,1.00\n")
                  .ok());
  auto old = ReadCurves(dir + "/old.csv");
  ASSERT_TRUE(old.ok()) << old.status().ToString();
  EXPECT_EQ(old.value()[0].step, 100);
}

TEST(TrainSettings, DefaultsAreValidForEveryProfile) {
  for (const char* profile : {"tiny", "default", "paper", "imported"}) {
    auto s = TrainSettings::ForProfile(profile, "baseline");
    ASSERT_TRUE(s.ok()) << profile;
    std::string err;
    EXPECT_TRUE(s.value().Validate(&err)) << profile << ": " << err;
  }
  EXPECT_EQ(TrainSettings::ForProfile("tiny", "baseline").value().steps, 300000);
  EXPECT_EQ(TrainSettings::ForProfile("default", "baseline").value().steps, 2000000);
  EXPECT_EQ(TrainSettings::ForProfile("default", "baseline", "robothor").value().steps, 6000000);
  EXPECT_EQ(TrainSettings::ForProfile("tiny", "baseline", "robothor").value().steps, 300000);
  EXPECT_EQ(TrainSettings::ForProfile("default", "baseline").value().net["hidden"], 256);
  EXPECT_EQ(TrainSettings::ForProfile("paper", "baseline").value().net["hidden"], 512);
  EXPECT_FALSE(TrainSettings::ForProfile("tiny", "lwmcm-typo").ok());
  // The training reward: the model's own (sparse, GMAN's shaping) on both
  // families, a collision penalty on robothor only (thor's runs unchanged).
  for (const char* profile : {"tiny", "default", "paper"}) {
    const TrainSettings thor = TrainSettings::ForProfile(profile, "baseline").value();
    EXPECT_EQ(thor.reward, "sparse");
    EXPECT_EQ(thor.collision_penalty, 0);
    EXPECT_TRUE(thor.EpisodeJson().empty());
    const TrainSettings robo = TrainSettings::ForProfile(profile, "lwmcm", "robothor").value();
    EXPECT_EQ(robo.reward, "sparse");
    EXPECT_EQ(robo.collision_penalty, 0.1);
    EXPECT_EQ(robo.EpisodeJson(), (Json{{"collision_penalty", 0.1}}));
  }
  EXPECT_EQ(TrainSettings::ForProfile("default", "gman", "robothor").value().reward, "gman");
}

TEST(TrainSettings, EpisodeSettingsAreRecordedOnlyWhenSet) {
  TrainSettings s = TrainSettings::ForProfile("default", "baseline").value();
  EXPECT_TRUE(s.EpisodeJson().empty());  // runs from before these settings resume
  ASSERT_TRUE(s.MergeJson(Json{{"scenes_per_room_type", 8}, {"starts", "within_limit"}}, "over.json").ok());
  EXPECT_EQ(s.EpisodeJson(), (Json{{"scenes_per_room_type", 8}, {"starts", "within_limit"}}));
  ASSERT_TRUE(s.MergeJson(Json{{"reward", "progress"}}, "over.json").ok());
  EXPECT_EQ(s.EpisodeJson()["reward"], "progress");
  ASSERT_TRUE(s.MergeJson(Json{{"new_place_bonus", 0.02}}, "over.json").ok());
  EXPECT_EQ(s.EpisodeJson()["new_place_bonus"], 0.02);
  // Against the model's own default: GMAN's shaped reward is not recorded.
  TrainSettings g = TrainSettings::ForProfile("default", "gman").value();
  EXPECT_EQ(g.reward, "gman");
  EXPECT_TRUE(g.EpisodeJson().empty());
}

TEST(TrainSettings, EachBadFieldIsNamedWithItsValueAndRange) {
  const TrainSettings good = TrainSettings::ForProfile("tiny", "baseline").value();
  struct Case {
    Json j;
    const char* expect;
  };
  const std::vector<Case> cases = {
      {{{"steps", 0}}, "steps: expected >= 1, got 0"},
      {{{"envs", 0}}, "envs: expected 1..4096, got 0"},
      {{{"rollout", -3}}, "rollout: expected 1..10000, got -3"},
      {{{"lr", 2.0}}, "lr: expected in (0, 1), got 2"},
      {{{"clip", 0.0}}, "clip: expected > 0"},
      {{{"checkpoints", 0}}, "checkpoints: expected >= 1"},
      {{{"log_points", 0}}, "log_points: expected >= 1"},
      {{{"targets", "unseen"}}, "targets: expected known | known+unknown, got 'unseen'"},
      {{{"gemm", "fp8"}}, "gemm: expected fp32 | bf16, got 'fp8'"},
      {{{"scenes_per_room_type", -1}}, "scenes_per_room_type: expected >= 0 (0: all), got -1"},
      {{{"max_steps", -2}}, "max_steps: expected 0..100000 (0: the world's), got -2"},
      {{{"starts", "near"}}, "starts: expected reachable | within_limit, got 'near'"},
      {{{"reward", "dense"}}, "reward: expected sparse | gman | progress, got 'dense'"},
      {{{"collision_penalty", -0.1}}, "collision_penalty: expected 0..5, got -0.1"},
      {{{"new_place_bonus", 2.0}}, "new_place_bonus: expected 0..1, got 2"},
      {{{"stepz", 3}}, "stepz"},
      {{{"steps", "many"}}, "steps"},
      {{{"model", "sp"}}, "--model"},
  };
  for (const auto& c : cases) {
    TrainSettings s = good;
    auto st = s.MergeJson(c.j, "over.json");
    ASSERT_FALSE(st.ok()) << c.j.dump();
    EXPECT_NE(st.ToString().find(c.expect), std::string::npos) << st.ToString();
    EXPECT_NE(st.ToString().find("over.json"), std::string::npos) << st.ToString();
  }
}

TEST(TrainSettings, JsonRoundTripsAndNetMerges) {
  TrainSettings s = TrainSettings::ForProfile("default", "baseline").value();
  ASSERT_TRUE(s.MergeJson({{"lr", 1e-3}, {"net", {{"hidden", 128}}}}, "over").ok());
  EXPECT_EQ(s.lr, 1e-3);
  EXPECT_EQ(s.net["hidden"], 128);
  EXPECT_EQ(s.net["mix"], 16);  // the rest of the model's defaults kept
  TrainSettings t = TrainSettings::ForProfile("default", "baseline").value();
  ASSERT_TRUE(t.MergeJson(s.ToJson(), "round trip").ok());
  EXPECT_EQ(t.ToJson(), s.ToJson());
}

// --config then the flags, on top of the world's profile.
TEST(TrainSettings, ConfigFileThenFlagsOverrideTheProfile) {
  const std::string dir = testing::FreshDir("train_settings");
  ASSERT_TRUE(pipeline::WriteFileAtomic(dir + "/over.json", R"({"lr": 0.002, "envs": 3, "rollout": 7})").ok());
  data::WorldConfig cfg = data::WorldConfig::ForProfile("thor", "tiny").value();
  TrainOptions o;
  o.config = dir + "/over.json";
  o.rollout = 5;
  auto s = ResolveTrainSettings(cfg, o);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s.value().lr, 0.002);
  EXPECT_EQ(s.value().envs, 3);
  EXPECT_EQ(s.value().rollout, 5);        // the flag wins
  EXPECT_EQ(s.value().steps, 300000);     // the profile's
  o.lr = -1.0;
  auto bad = ResolveTrainSettings(cfg, o);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().ToString().find("lr: expected in (0, 1)"), std::string::npos) << bad.status().ToString();
  o = TrainOptions{};
  o.config = dir + "/missing.json";
  EXPECT_NE(ResolveTrainSettings(cfg, o).status().ToString().find("missing.json"), std::string::npos);
}

}  // namespace
}  // namespace zsnav::stages
