// The TFG stages on the tiny world (a few training steps: what is tested is
// the staging, not image quality): the generator trains on known crops only
// and refuses any other; tfg.h5 and tfg_images.h5 are byte-deterministic
// and skip when up to date; a generation setting regenerates the images
// without retraining; each class's images are what the generator samples
// from its attribute vector alone (so nothing else of the class is read);
// the shapes of g_t; evaluate-tfg's summary lines; bad settings are named.
#include "stages/pretrain/tfg_stage.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>

#include "data/catalog/catalog.h"
#include "pipeline/h5.h"
#include "stages/perception/backbone_stage.h"
#include "stages/pretrain/tfg_eval.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

std::string CopyOfPerceivedWorld(const std::string& name) {
  std::string src = testing::PerceivedTinyWorld(), dst = testing::FreshDir(name);
  EXPECT_EQ(std::system(("cp -r '" + src + "/.' '" + dst + "'").c_str()), 0);
  return dst;
}

TfgSettings Quick(const data::WorldConfig& cfg) {
  TfgSettings ts = TfgFor(cfg);
  ts.steps = 40, ts.batch = 8, ts.sample_steps = 4, ts.images_per_class = 2;
  return ts;
}

TEST(Tfg, TrainsOnKnownCropsGeneratesFromAttributesAloneAndIsDeterministic) {
  ZSNAV_SKIP_WITHOUT_OSMESA();
  const std::string dir = CopyOfPerceivedWorld("tfg_a");
  const auto cfg = LoadWorld(dir).value();
  bool skipped = true;
  ASSERT_TRUE(RunCropsStage(dir, cfg, CropsFor(cfg), {}, &skipped).ok());
  TfgSettings ts = Quick(cfg);
  Status s = RunTfgStage(dir, cfg, ts, {}, &skipped);
  ASSERT_TRUE(s.ok()) << s.ToString();
  EXPECT_FALSE(skipped);
  const std::string tfg1 = testing::ReadBytes(TfgPath(dir));
  s = RunTfgGenerateStage(dir, cfg, ts, {}, &skipped);
  ASSERT_TRUE(s.ok()) << s.ToString();
  const std::string images1 = testing::ReadBytes(TfgImagesPath(dir));
  // Up to date, then the same bytes when forced.
  ASSERT_TRUE(RunTfgStage(dir, cfg, ts, {}, &skipped).ok());
  EXPECT_TRUE(skipped);
  StageOptions force;
  force.force = true;
  ASSERT_TRUE(RunTfgStage(dir, cfg, ts, force, &skipped).ok());
  ASSERT_TRUE(RunTfgGenerateStage(dir, cfg, ts, force, &skipped).ok());
  EXPECT_EQ(testing::ReadBytes(TfgPath(dir)), tfg1);
  EXPECT_EQ(testing::ReadBytes(TfgImagesPath(dir)), images1);
  // Two threads (the profile's; each a share of every batch) train as one
  // does up to the float order of the summed shares: the same losses, step
  // for step. Generation splits the classes: the same bytes on one thread.
  {
    ASSERT_EQ(ts.threads, 2);
    TfgSettings one = ts;
    one.threads = 1;
    std::vector<float> two_loss, one_loss;
    ASSERT_TRUE(pipeline::H5File::Open(TfgPath(dir)).take().Read("/loss", &two_loss).ok());
    ASSERT_TRUE(RunTfgStage(dir, cfg, one, {}, &skipped).ok());
    EXPECT_FALSE(skipped) << "threads is in tfg.h5's provenance";
    ASSERT_TRUE(pipeline::H5File::Open(TfgPath(dir)).take().Read("/loss", &one_loss).ok());
    ASSERT_EQ(one_loss.size(), two_loss.size());
    for (size_t i = 0; i < one_loss.size(); ++i)
      EXPECT_NEAR(one_loss[i], two_loss[i], 1e-4 * (1 + std::abs(one_loss[i]))) << "step " << i;
    ASSERT_TRUE(RunTfgGenerateStage(dir, cfg, one, force, &skipped).ok());
    const std::string one_images = testing::ReadBytes(TfgImagesPath(dir));
    ASSERT_TRUE(RunTfgGenerateStage(dir, cfg, ts, force, &skipped).ok());
    EXPECT_EQ(testing::ReadBytes(TfgImagesPath(dir)), one_images);
    ASSERT_TRUE(RunTfgStage(dir, cfg, ts, {}, &skipped).ok());
    ASSERT_TRUE(RunTfgGenerateStage(dir, cfg, ts, force, &skipped).ok());
    EXPECT_EQ(testing::ReadBytes(TfgPath(dir)), tfg1);
    EXPECT_EQ(testing::ReadBytes(TfgImagesPath(dir)), images1);
  }
  // A generation setting regenerates without retraining.
  TfgSettings more = ts;
  more.images_per_class = 3;
  ASSERT_TRUE(RunTfgStage(dir, cfg, more, {}, &skipped).ok());
  EXPECT_TRUE(skipped);
  ASSERT_TRUE(RunTfgGenerateStage(dir, cfg, more, {}, &skipped).ok());
  EXPECT_FALSE(skipped);

  // Every unknown and unseen class, K images each, g_t the mean of its maps.
  const auto& cat = data::Catalog::Embedded();
  auto f = pipeline::H5File::Open(TfgImagesPath(dir)).take();
  std::vector<int32_t> classes, kinds;
  std::vector<float> maps, gt;
  std::vector<uint8_t> images;
  pipeline::Dims md, id;
  ASSERT_TRUE(f.Read("/classes", &classes).ok());
  ASSERT_TRUE(f.Read("/kinds", &kinds).ok());
  ASSERT_TRUE(f.Read("/maps", &maps, &md).ok());
  ASSERT_TRUE(f.Read("/g_t", &gt).ok());
  ASSERT_TRUE(f.Read("/images", &images, &id).ok());
  const size_t M = cat.Targets("thor", data::TargetKind::kUnknown).size() +
                   cat.Targets("thor", data::TargetKind::kUnseen).size();
  ASSERT_EQ(classes.size(), M);
  for (size_t m = 0; m < M; ++m) EXPECT_NE(cat.Kind("thor", classes[m]), data::TargetKind::kKnown);
  ASSERT_EQ(md[1], 3u);
  auto net = LoadBackbone(dir).take();
  const size_t D = size_t(net->channels()) * net->map_side() * net->map_side();
  ASSERT_EQ(md[2], D);
  for (size_t k = 0; k < D; k += 7)
    EXPECT_NEAR(gt[k], (maps[k] + maps[D + k] + maps[2 * D + k]) / 3, 1e-5);
  // The first class's images are the generator's samples from its attribute
  // vector with the class's seed: nothing else of the class is read.
  auto g = LoadTfg(dir).take();
  const auto& a = cat.cls(classes[0]).attributes;
  pipeline::Rng rng(pipeline::SplitSeed(cfg.seed, "tfg-generate/" + cat.cls(classes[0]).name, 0));
  models::Mat<float> x = g->Sample(std::vector<uint8_t>(a.begin(), a.end()), 3, more.sample_steps, more.guidance, &rng);
  const int S = int(id[2]);
  std::vector<uint8_t> want(size_t(3) * S * S * 3);
  ToRgb(x, S, want.data());
  EXPECT_TRUE(std::equal(want.begin(), want.end(), images.begin()));
  EXPECT_TRUE(pipeline::FileExists(TfgSheetPath(dir, cat.cls(classes[0]).name)));

  // evaluate-tfg: a row per class and the three summary lines, last.
  std::string report;
  auto r = EvaluateTfg({dir, dir + "/tfg_eval.json", 24}, &report);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r.value()["classes"].size(), M);
  const auto tail = report.substr(report.find("tfg_unseen_accuracy:"));
  EXPECT_NE(tail.find("\ntfg_chance: "), std::string::npos) << tail;
  EXPECT_NE(tail.find("\ntfg_unseen_vs_chance: "), std::string::npos) << tail;
  EXPECT_TRUE(pipeline::FileExists(dir + "/tfg_eval.json"));
  EXPECT_GT(r.value()["chance"].get<double>(), 0);
  // A newer generator makes the images stale: evaluation says so.
  TfgSettings other = ts;
  other.steps = 41;
  ASSERT_TRUE(RunTfgStage(dir, cfg, other, {}, &skipped).ok());
  auto stale = EvaluateTfg({dir, "", 24}, &report);
  ASSERT_FALSE(stale.ok());
  EXPECT_NE(stale.status().message().find("run `zsnav stage tfg-generate"), std::string::npos);
  // The weight average is a training setting (absent from the fingerprint when off).
  EXPECT_FALSE(ts.TrainJson().contains("ema"));
  TfgSettings averaged = ts;
  averaged.ema = 0.9;
  ASSERT_TRUE(RunTfgStage(dir, cfg, averaged, {}, &skipped).ok());
  EXPECT_FALSE(skipped);
  EXPECT_NE(testing::ReadBytes(TfgPath(dir)), tfg1);
}

TEST(Tfg, RefusesUnknownCropsAndBadSettings) {
  ZSNAV_SKIP_WITHOUT_OSMESA();
  const std::string dir = CopyOfPerceivedWorld("tfg_b");
  const auto cfg = LoadWorld(dir).value();
  bool skipped = false;
  ASSERT_TRUE(RunCropsStage(dir, cfg, CropsFor(cfg), {}, &skipped).ok());
  // A crops file that holds an unknown class's crop (made by hand) is refused.
  {
    auto f = pipeline::H5File::Open(CropsPath(dir), true).take();
    std::vector<int32_t> cls;
    ASSERT_TRUE(f.Read("/class", &cls).ok());
    cls[0] = data::Catalog::Embedded().FindClass("Television");
    ASSERT_TRUE(f.WriteBlock("/class", 0, pipeline::Dims{cls.size()}, cls.data()).ok());
  }
  Status s = RunTfgStage(dir, cfg, Quick(cfg), {}, &skipped);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("class 'Television' is not a known class of thor"), std::string::npos) << s.message();
  // Bad settings name the field, what was expected and what was found.
  TfgSettings bad = Quick(cfg);
  bad.mode = "mixed";
  std::string err;
  EXPECT_FALSE(bad.Validate(&err));
  EXPECT_NE(err.find("mode: expected composable or joint, got 'mixed'"), std::string::npos) << err;
  bad = Quick(cfg);
  bad.groups = 3;
  EXPECT_FALSE(bad.Validate(&err));
  EXPECT_NE(err.find("mults"), std::string::npos) << err;
  Status m = bad.MergeJson(pipeline::Json{{"guidnce", 2.0}}, "tfg.json");
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.message().find("guidnce"), std::string::npos) << m.message();
}

// The Fréchet distance: 0 between a sample and itself, ‖Δμ‖² between a
// sample and its shift, and the closed form between two diagonal Gaussians.
TEST(Tfg, FrechetDistanceByItsClosedForms) {
  Eigen::MatrixXd a = Eigen::MatrixXd::Random(50, 3);
  EXPECT_NEAR(FrechetDistance(a, a), 0, 1e-6);
  Eigen::MatrixXd b = a.rowwise() + Eigen::RowVector3d(1, 2, -2);
  EXPECT_NEAR(FrechetDistance(a, b), 9, 1e-6);
  // Scaling a centred sample by 2: tr(Σ + 4Σ − 2·2Σ) = tr(Σ).
  Eigen::MatrixXd c = a.rowwise() - a.colwise().mean();
  Eigen::MatrixXd cov = c.transpose() * c / 49.0;
  EXPECT_NEAR(FrechetDistance(c, 2 * c), cov.trace(), 1e-6);
}

}  // namespace
}  // namespace zsnav::stages
