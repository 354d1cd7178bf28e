// Backbone and detector settings: every profile's defaults are valid, each
// field out of range is refused by name with its value and range, JSON
// round-trips, unknown keys are errors, and --config files override the
// profile (through ResolveBackboneSettings / ResolveDetectorSettings).
#include "stages/perception/perception_settings.h"

#include <gtest/gtest.h>

#include <fstream>

#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

using pipeline::Json;

data::WorldConfig World(const char* profile) { return data::WorldConfig::ForProfile("thor", profile).value(); }

TEST(PerceptionSettings, DefaultsAreValidForEveryProfile) {
  for (const char* profile : {"tiny", "default", "paper"}) {
    std::string err;
    EXPECT_TRUE(BackboneSettings::ForProfile(profile).Validate(&err)) << profile << ": " << err;
    EXPECT_TRUE(DetectorSettings::ForProfile(profile).Validate(&err)) << profile << ": " << err;
  }
  EXPECT_EQ(BackboneFor(World("default")).steps, 8000);
  EXPECT_EQ(BackboneFor(World("tiny")).input, 64);
  EXPECT_EQ(DetectorFor(World("default")).steps, 32000);
  EXPECT_EQ(DetectorFor(World("default")).net.fine_layers, 2);
  EXPECT_EQ(DetectorFor(World("paper")).net.queries, 100);
}

TEST(PerceptionSettings, JsonRoundTripsOnAnotherProfile) {
  const BackboneSettings b = BackboneSettings::ForProfile("default");
  BackboneSettings b2 = BackboneSettings::ForProfile("tiny");
  ASSERT_TRUE(b2.MergeJson(b.ToJson(), "test").ok());
  EXPECT_EQ(b2.ToJson(), b.ToJson());
  const DetectorSettings d = DetectorSettings::ForProfile("default");
  DetectorSettings d2 = DetectorSettings::ForProfile("tiny");
  ASSERT_TRUE(d2.MergeJson(d.ToJson(), "test").ok());
  EXPECT_EQ(d2.ToJson(), d.ToJson());
  EXPECT_EQ(d2.net.d, 128);
  EXPECT_TRUE(d2.net.focal);
}

TEST(PerceptionSettings, EachBadFieldIsNamedWithItsValueAndRange) {
  struct Case {
    Json j;
    const char* expect;
  };
  const std::vector<Case> backbone = {
      {{{"steps", -1}}, "steps: expected 0..100000000, got -1"},
      {{{"batch", 0}}, "batch: expected 1..4096, got 0"},
      {{{"fine_layer", 4}}, "fine_layer: expected 2 or 3, got 4"},
      {{{"lr", 0.0}}, "lr: expected in (0, 1], got 0"},
      {{{"crop_min", 1.5}}, "crop_min: expected in (0, 1], got 1.5"},
      {{{"low_input", 128}}, "low_input: expected 8..64, got 128"},
      {{{"stepz", 5}}, "stepz"},
      {{{"flip", 3}}, "flip"},
  };
  for (const auto& c : backbone) {
    BackboneSettings s = BackboneSettings::ForProfile("tiny");
    const auto st = s.MergeJson(c.j, "bb.json");
    ASSERT_FALSE(st.ok()) << c.j.dump();
    EXPECT_NE(st.message().find(c.expect), std::string::npos) << st.message();
    EXPECT_NE(st.message().find("bb.json"), std::string::npos) << st.message();
  }
  const std::vector<Case> detector = {
      {{{"net", {{"heads", 3}}}}, "net.heads: expected a divisor of net.d 64, got 3"},
      {{{"net", {{"fine_layers", 3}}}}, "net.fine_layers: expected 0..2, got 3"},
      {{{"net", {{"queriez", 3}}}}, "queriez"},
      {{{"present_threshold", 2.0}}, "present_threshold: expected 0..1, got 2"},
      {{{"repeat_threshold", -0.5}}, "repeat_threshold: expected 0..1, got -0.5"},
      {{{"net", 5}}, "field 'net': expected an object, got integer 5"},
  };
  for (const auto& c : detector) {
    DetectorSettings s = DetectorSettings::ForProfile("tiny");
    const auto st = s.MergeJson(c.j, "det.json");
    ASSERT_FALSE(st.ok()) << c.j.dump();
    EXPECT_NE(st.message().find(c.expect), std::string::npos) << st.message();
  }
}

TEST(PerceptionSettings, ConfigFilesOverrideTheProfile) {
  const std::string dir = testing::FreshDir("perception_settings");
  const std::string bb = dir + "/bb.json", det = dir + "/det.json";
  std::ofstream(bb) << R"({"steps": 7, "flip": true})";
  std::ofstream(det) << R"({"steps": 9, "net": {"queries": 5}})";
  const auto cfg = World("tiny");
  auto b = ResolveBackboneSettings(cfg, bb);
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  EXPECT_EQ(b.value().steps, 7);
  EXPECT_TRUE(b.value().flip);
  EXPECT_EQ(b.value().width, BackboneFor(cfg).width);  // the rest is the profile's
  auto d = ResolveDetectorSettings(cfg, det);
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  EXPECT_EQ(d.value().steps, 9);
  EXPECT_EQ(d.value().net.queries, 5);
  EXPECT_EQ(d.value().net.d, DetectorFor(cfg).net.d);
  EXPECT_EQ(ResolveBackboneSettings(cfg, "").value().ToJson(), BackboneFor(cfg).ToJson());
  auto missing = ResolveDetectorSettings(cfg, dir + "/none.json");
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("none.json"), std::string::npos) << missing.status().message();
}

}  // namespace
}  // namespace zsnav::stages
