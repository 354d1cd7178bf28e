// TrainSettings: every profile's defaults are valid for every model, each
// field out of range is refused by name, JSON round-trips, unknown keys
// are errors, and --config and flags override in that order.
#include "stages/nav/train_settings.h"

#include <gtest/gtest.h>

#include "models/nav/registry.h"
#include "pipeline/artifact.h"
#include "stages/nav/train.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

using pipeline::Json;

TEST(TrainSettings, DefaultsAreValidForEveryProfile) {
  for (const char* profile : {"tiny", "default", "paper", "imported"}) {
    auto s = TrainSettings::ForProfile(profile, "baseline");
    ASSERT_TRUE(s.ok()) << profile;
    std::string err;
    EXPECT_TRUE(s.value().Validate(&err)) << profile << ": " << err;
  }
  EXPECT_EQ(TrainSettings::ForProfile("tiny", "baseline").value().steps, 300000);
  EXPECT_EQ(TrainSettings::ForProfile("default", "baseline").value().steps, 2000000);
  EXPECT_EQ(TrainSettings::ForProfile("default", "baseline").value().net["hidden"], 256);
  EXPECT_EQ(TrainSettings::ForProfile("paper", "baseline").value().net["hidden"], 512);
  EXPECT_FALSE(TrainSettings::ForProfile("tiny", "lwmcm-typo").ok());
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
