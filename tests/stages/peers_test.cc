// The paper's peers through the generic trainer, select and evaluate on the
// perceived tiny world: each trains on known targets only, resumes from its
// checkpoint to the same weights (one worker), is selected on val and
// evaluated on test; SP's prior holds the training scenes' known and
// unknown classes and never an unseen one (a scene of another split is
// refused); SAVN's curves carry its inner loss.
#include <gtest/gtest.h>

#include "data/catalog/catalog.h"
#include "data/store/class_prior.h"
#include "stages/eval/evaluate.h"
#include "stages/nav/curves.h"
#include "stages/nav/run_files.h"
#include "stages/nav/train.h"
#include "stages/world/world_stages.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

class PeersStageTest : public ::testing::TestWithParam<const char*> {
 protected:
  void SetUp() override {
    ZSNAV_SKIP_WITHOUT_OSMESA();
    world_ = testing::PerceivedTinyWorld();
  }
  TrainOptions Options(const std::string& out, int64_t steps) {
    TrainOptions o;
    o.world = world_, o.model = GetParam(), o.out = out, o.steps = steps, o.workers = 1, o.quiet = true;
    o.checkpoint_every = 800;
    return o;
  }
  std::string world_;
};

TEST_P(PeersStageTest, TrainsOnKnownTargetsResumesIsSelectedAndEvaluated) {
  const std::string model = GetParam(), dir = testing::FreshDir(std::string("peer_") + model);
  TrainReport r;
  pipeline::Status s = Train(Options(dir + "/a.h5", 2400), &r);
  ASSERT_TRUE(s.ok()) << s.ToString();
  for (int k : r.kinds_trained) EXPECT_EQ(k, int(data::TargetKind::kKnown)) << "the peers train on known targets";
  ASSERT_TRUE(Train(Options(dir + "/b.h5", 1600), &r).ok());
  ASSERT_TRUE(Train(Options(dir + "/b.h5", 2400), &r).ok());
  EXPECT_EQ(r.start_step, 1600);
  auto a = LoadModel(dir + "/a.h5"), b = LoadModel(dir + "/b.h5");
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  ASSERT_TRUE(b.ok());
  EXPECT_EQ(a.value().model, model);
  const auto pa = a.value().Params(), pb = b.value().Params();
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(pa[i] == pb[i]) << "parameter " << i << " differs after resume";
  auto curve = ReadCurves(dir + "/a.h5.curves.csv");
  ASSERT_TRUE(curve.ok()) << curve.status().ToString();
  ASSERT_FALSE(curve.value().empty());
  if (model == "savn") {
    const auto& last = curve.value().back();
    ASSERT_EQ(last.extra.size(), 2u);
    EXPECT_EQ(last.extra[0].first, "inner_loss");
    EXPECT_GT(last.extra[1].second, 0) << "no inner step";
  }
  std::string md;
  auto sel = SelectCheckpoint(world_, dir + "/b.h5", &md);
  ASSERT_TRUE(sel.ok()) << sel.status().ToString();
  EXPECT_EQ(sel.value()["ranked_by_kinds"], pipeline::Json::array({"known"}));
  EvalOptions e;
  e.world = world_, e.agent = model, e.split = "test", e.seeds = 1, e.checkpoint = dir + "/b.h5.best.h5";
  auto ev = Evaluate(e, &md);
  ASSERT_TRUE(ev.ok()) << ev.status().ToString();
  auto again = Evaluate(e, nullptr);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again.value()["rows"], ev.value()["rows"]);
}

INSTANTIATE_TEST_SUITE_P(Peers, PeersStageTest, ::testing::Values("sp", "savn"));

TEST(SpPrior, HoldsTrainingClassesOnlyAndRefusesOtherSplits) {
  ZSNAV_SKIP_WITHOUT_OSMESA();
  const std::string world = testing::PerceivedTinyWorld();
  auto cfg = LoadWorld(world);
  ASSERT_TRUE(cfg.ok());
  auto train = LoadNavSplit(world, 0, false);
  ASSERT_TRUE(train.ok()) << train.status().ToString();
  auto p = data::BuildClassPrior(train.value().scenes);
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  const data::Catalog& cat = data::Catalog::Embedded();
  bool unknown = false;
  for (int c : p.value().classes) {
    const data::TargetKind k = cat.Kind(cfg.value().family, c);
    EXPECT_NE(k, data::TargetKind::kUnseen) << "unseen class " << c << " in SP's prior";
    EXPECT_NE(k, data::TargetKind::kNone);
    unknown = unknown || k == data::TargetKind::kUnknown;
  }
  EXPECT_TRUE(unknown) << "the prior holds the unknown classes of the training scenes";
  int64_t co = 0;
  for (const auto& row : p.value().co)
    for (int64_t v : row) co += v;
  EXPECT_GT(co, 0);
  // Every unseen class of the world is absent.
  for (int c : cat.Targets(cfg.value().family, data::TargetKind::kUnseen))
    EXPECT_EQ(std::count(p.value().classes.begin(), p.value().classes.end(), c), 0);
  auto val = LoadNavSplit(world, 1, false);
  ASSERT_TRUE(val.ok());
  std::vector<data::NavData> mixed = train.value().scenes;
  mixed.push_back(val.value().scenes.front());
  auto bad = data::BuildClassPrior(mixed);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("training only"), std::string::npos) << bad.status().ToString();
}

}  // namespace
}  // namespace zsnav::stages
