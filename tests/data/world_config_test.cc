#include "data/world/world_config.h"

#include <gtest/gtest.h>

namespace zsnav::data {
namespace {

TEST(WorldConfig, DefaultsOfEveryProfileAreValid) {
  for (const char* fam : {"thor", "robothor"})
    for (const char* prof : {"tiny", "default", "paper"}) {
      auto c = WorldConfig::ForProfile(fam, prof);
      ASSERT_TRUE(c.ok());
      std::string err;
      EXPECT_TRUE(c.value().Validate(&err)) << fam << "/" << prof << ": " << err;
    }
}

TEST(WorldConfig, PaperProfileIsThePapersSetting) {
  auto thor = WorldConfig::ForProfile("thor", "paper").value();
  EXPECT_EQ(ListScenes(thor).size(), 120u);  // 4 room types x 30
  EXPECT_EQ(thor.image_width, 300);
  EXPECT_EQ(thor.episodes_per_room_type, 250);
  auto robo = WorldConfig::ForProfile("robothor", "paper").value();
  int counts[3] = {0, 0, 0};
  for (const auto& s : ListScenes(robo)) ++counts[s.split];
  EXPECT_EQ(counts[0], 60);
  EXPECT_EQ(counts[1], 5);
  EXPECT_EQ(counts[2], 10);
  // SAVN's scene numbering: 1-20 train, 21-25 val, 26-30 test per type.
  auto specs = ListScenes(thor);
  EXPECT_EQ(specs[0].name, "FloorPlan1");
  for (const auto& s : specs) {
    int n = std::stoi(s.name.substr(9)) % 100;
    EXPECT_EQ(s.split, n <= 20 ? 0 : n <= 25 ? 1 : 2) << s.name;
  }
}

TEST(WorldConfig, UnknownKeyAndInvalidFieldsAreRejected) {
  auto c = WorldConfig::ForProfile("thor", "tiny").value();
  auto s = c.MergeJson(pipeline::Json::parse(R"({"image_widht": 64})"), "over.json");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("unknown key 'image_widht'"), std::string::npos) << s.message();
  s = c.MergeJson(pipeline::Json::parse(R"({"fov_deg": 500})"), "over.json");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("fov_deg: expected 10..170, got 500"), std::string::npos) << s.message();
  s = c.MergeJson(pipeline::Json::parse(R"({"seed": "one"})"), "over.json");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("field 'seed'"), std::string::npos);
  EXPECT_FALSE(WorldConfig::ForProfile("thor", "huge").ok());
  EXPECT_FALSE(WorldConfig::ForProfile("habitat", "tiny").ok());
}

TEST(WorldConfig, JsonRoundTrip) {
  auto c = WorldConfig::ForProfile("robothor", "default").value();
  c.seed = 99;
  c.visibility_distance = 1.0;
  auto d = WorldConfig::ForProfile("robothor", "default").value();
  ASSERT_TRUE(d.MergeJson(c.ToJson(), "rt").ok());
  EXPECT_EQ(c.Canonical(), d.Canonical());
}

}  // namespace
}  // namespace zsnav::data
