// The crops stage on the tiny world: only known-class instances of training
// scenes are cut (the frames hold unknown ones too), each crop is its
// instance on the neutral background, the stage is byte-deterministic and
// skips when up to date, and bad settings are refused by name.
#include "stages/pretrain/crops_stage.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>

#include "data/catalog/catalog.h"
#include "data/store/frames.h"
#include "pipeline/h5.h"
#include "stages/perception/perception_common.h"
#include "stages/world/render_context.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

std::string CopyOfTinyWorld(const std::string& name) {
  std::string src = testing::TinyWorld("thor"), dst = testing::FreshDir(name);
  EXPECT_EQ(std::system(("cp -r '" + src + "/.' '" + dst + "'").c_str()), 0);
  return dst;
}

std::string Bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::vector<std::string> Split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  for (std::string x; std::getline(in, x, ',');) out.push_back(x);
  return out;
}

TEST(Crops, OnlyKnownInstancesOfTrainingScenesAreCut) {
  ZSNAV_SKIP_WITHOUT_OSMESA();
  const std::string dir = CopyOfTinyWorld("crops_a");
  const auto cfg = LoadWorld(dir).value();
  const CropsSettings cs = CropsFor(cfg);
  bool skipped = true;
  Status s = RunCropsStage(dir, cfg, cs, {}, &skipped);
  ASSERT_TRUE(s.ok()) << s.ToString();
  EXPECT_FALSE(skipped);
  const auto& cat = data::Catalog::Embedded();
  auto f = pipeline::H5File::Open(CropsPath(dir)).take();
  const auto shape = f.Shape<uint8_t>("/images").take();
  ASSERT_EQ(shape.size(), 4u);
  const size_t N = shape[0];
  ASSERT_GT(N, 10u);
  EXPECT_EQ(shape[1], hsize_t(cs.side));
  std::vector<int32_t> cls(N), source(N * 3);
  ASSERT_TRUE(f.Read("/class", &cls).ok());
  ASSERT_TRUE(f.ReadBlock("/source", 0, pipeline::Dims{N, 3}, source.data()).ok());
  std::vector<uint8_t> images(N * cs.side * cs.side * 3), attributes(N * size_t(cat.num_attributes()));
  ASSERT_TRUE(f.ReadBlock("/images", 0, pipeline::Dims{N, hsize_t(cs.side), hsize_t(cs.side), 3}, images.data()).ok());
  ASSERT_TRUE(f.ReadBlock("/attributes", 0, pipeline::Dims{N, hsize_t(cat.num_attributes())}, attributes.data()).ok());
  const auto scenes = Split(f.GetAttrString("/", "scenes").take());
  std::set<int> classes;
  size_t background = 0;
  for (size_t i = 0; i < N; ++i) {
    EXPECT_EQ(cat.Kind("thor", cls[i]), data::TargetKind::kKnown) << cat.cls(cls[i]).name;
    const std::string& scene = scenes[size_t(source[3 * i])];
    EXPECT_EQ(FindScene(cfg, scene).value().split, 0) << scene << " is not a training scene";
    // The source instance is of the crop's class, and the attributes are its.
    auto sc = LoadSceneArtifact(dir, scene, nullptr).take();
    EXPECT_EQ(sc.instances[size_t(source[3 * i + 2] - 1)].class_id, cls[i]);
    for (int a = 0; a < cat.num_attributes(); ++a)
      EXPECT_EQ(attributes[i * size_t(cat.num_attributes()) + size_t(a)], cat.cls(cls[i]).attributes[size_t(a)]);
    classes.insert(cls[i]);
    for (size_t k = 0; k < size_t(cs.side) * cs.side * 3; ++k)
      background += images[i * size_t(cs.side) * cs.side * 3 + k] == cs.background;
  }
  EXPECT_GT(classes.size(), 3u);
  EXPECT_GT(background, 0u) << "the crops' margins are the neutral background";
  // The training frames do hold unknown instances this large: they were left out, not absent.
  int unknown_large = 0;
  std::vector<std::string> names;
  ASSERT_TRUE(ForEachLabelledFrame(dir, cfg, 0, true, &names, [&](const LabelledFrame& fr) {
                for (const auto& o : fr.objects)
                  unknown_large += o.pixels >= cs.min_pixels && cat.Kind("thor", o.cls) == data::TargetKind::kUnknown;
              }).ok());
  EXPECT_GT(unknown_large, 0);
  for (int c : classes) EXPECT_TRUE(pipeline::FileExists(CropSheetPath(dir, cat.cls(c).name))) << cat.cls(c).name;
  // Up to date the second time; the same bytes in another copy.
  ASSERT_TRUE(RunCropsStage(dir, cfg, cs, {}, &skipped).ok());
  EXPECT_TRUE(skipped);
  const std::string dir2 = CopyOfTinyWorld("crops_b");
  ASSERT_TRUE(RunCropsStage(dir2, cfg, cs, {}, &skipped).ok());
  EXPECT_EQ(Bytes(CropsPath(dir)), Bytes(CropsPath(dir2)));
  const std::string sheet = CropSheetPath(dir, cat.cls(*classes.begin()).name);
  EXPECT_EQ(Bytes(sheet), Bytes(CropSheetPath(dir2, cat.cls(*classes.begin()).name)));
}

TEST(Crops, BadSettingsAreRefusedByName) {
  CropsSettings cs = CropsSettings::ForProfile("tiny");
  Status s = cs.MergeJson(pipeline::Json{{"side", 2}}, "crops.json");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("crops.json: side: expected 4..512, got 2"), std::string::npos) << s.message();
  s = cs.MergeJson(pipeline::Json{{"sides", 8}}, "crops.json");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("sides"), std::string::npos) << s.message();
  for (const char* p : {"tiny", "default", "paper"}) {
    std::string err;
    EXPECT_TRUE(CropsSettings::ForProfile(p).Validate(&err)) << p << ": " << err;
  }
}

}  // namespace
}  // namespace zsnav::stages
