// The UOI stage on the tiny world (a few steps: what is tested is the
// staging and the rules, not the figures): it trains on unknown classes of
// training scenes only (its pair counts are recomputed here from the
// graphs), keeps the epoch of best val AP on UNKNOWN classes, writes the
// ISR table, CSV and plot, is byte-deterministic and up to date on rerun;
// evaluate-uoi's last lines; ISR's precision, recall and AP by hand; bad
// settings are named.
#include "stages/pretrain/uoi_stage.h"

#include "stages/pretrain/uoi_buffers_stage.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <set>

#include "data/catalog/catalog.h"
#include "data/store/nav_data.h"
#include "pipeline/h5.h"
#include "stages/nav/nav_world.h"
#include "stages/pretrain/tfg_stage.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

TEST(Uoi, IsrFiguresByHand) {
  // Scores 0.9 (1), 0.8 (0), 0.6 (1), 0.3 (1), 0.1 (0); threshold 0.5.
  const IsrFigures f = ComputeIsr({0.9f, 0.8f, 0.6f, 0.3f, 0.1f}, {1, 0, 1, 1, 0}, 0.5);
  EXPECT_NEAR(f.precision, 2.0 / 3, 1e-12);
  EXPECT_NEAR(f.recall, 2.0 / 3, 1e-12);
  EXPECT_NEAR(f.ap, (1.0 + 2.0 / 3 + 3.0 / 4) / 3, 1e-12);
  EXPECT_EQ(f.positives, 3);
  EXPECT_EQ(ComputeIsr({0.2f}, {0}, 0.5).ap, 0);
}

TEST(Uoi, TrainsOnUnknownClassesKeepsTheBestUnknownEpochAndIsDeterministic) {
  ZSNAV_SKIP_WITHOUT_OSMESA();
  const std::string dir = testing::FreshDir("uoi_a");
  ASSERT_EQ(std::system(("cp -r '" + testing::PerceivedTinyWorld() + "/.' '" + dir + "'").c_str()), 0);
  const auto cfg = LoadWorld(dir).value();
  bool skipped = false;
  TfgSettings ts = TfgFor(cfg);
  ts.steps = 20, ts.batch = 8, ts.sample_steps = 3, ts.images_per_class = 2;
  ASSERT_TRUE(RunCropsStage(dir, cfg, CropsFor(cfg), {}, &skipped).ok());
  ASSERT_TRUE(RunTfgStage(dir, cfg, ts, {}, &skipped).ok());
  ASSERT_TRUE(RunTfgGenerateStage(dir, cfg, ts, {}, &skipped).ok());
  UoiSettings us = UoiFor(cfg);
  us.epochs = 3, us.samples_per_epoch = 64, us.batch = 16, us.val_states = 16;
  Status s = RunUoiStage(dir, cfg, us, {}, &skipped);
  ASSERT_TRUE(s.ok()) << s.ToString();
  EXPECT_FALSE(skipped);
  const std::string bytes = testing::ReadBytes(UoiPath(dir));
  ASSERT_TRUE(RunUoiStage(dir, cfg, us, {}, &skipped).ok());
  EXPECT_TRUE(skipped);
  StageOptions force;
  force.force = true;
  ASSERT_TRUE(RunUoiStage(dir, cfg, us, force, &skipped).ok());
  EXPECT_EQ(testing::ReadBytes(UoiPath(dir)), bytes);
  // Two threads (each a share of every batch) train as one does, up to the
  // float order of the summed shares: the same losses, step for step.
  {
    ASSERT_EQ(us.threads, 2);
    UoiSettings one = us;
    one.threads = 1;
    std::vector<float> two_loss, one_loss;
    ASSERT_TRUE(pipeline::H5File::Open(UoiPath(dir)).take().Read("/loss", &two_loss).ok());
    ASSERT_TRUE(RunUoiStage(dir, cfg, one, {}, &skipped).ok());
    EXPECT_FALSE(skipped) << "threads is in uoi.h5's provenance";
    ASSERT_TRUE(pipeline::H5File::Open(UoiPath(dir)).take().Read("/loss", &one_loss).ok());
    ASSERT_EQ(one_loss.size(), two_loss.size());
    ASSERT_GT(one_loss.size(), 4u);
    for (size_t i = 0; i < one_loss.size(); ++i)
      EXPECT_NEAR(one_loss[i], two_loss[i], 1e-4 * (1 + std::abs(one_loss[i]))) << "step " << i;
    ASSERT_TRUE(RunUoiStage(dir, cfg, us, {}, &skipped).ok());
    EXPECT_EQ(testing::ReadBytes(UoiPath(dir)), bytes);
  }

  // The training pairs: every (state, class) of a training scene whose class
  // is unknown and present; no other class counts.
  const auto& cat = data::Catalog::Embedded();
  int64_t pairs = 0;
  for (const auto& spec : data::ListScenes(cfg)) {
    if (spec.split != 0) continue;
    auto g = pipeline::H5File::Open(dir + "/graph/" + spec.name + ".h5").take();
    auto nav = data::ReadNavData(g).take();
    std::set<int> present(nav.instance_class.begin() + 1, nav.instance_class.end());
    for (int c : present) {
      EXPECT_NE(cat.Kind("thor", c), data::TargetKind::kUnseen) << spec.name << " holds an unseen instance";
      if (cat.Kind("thor", c) == data::TargetKind::kUnknown) pairs += nav.num_states();
    }
  }
  auto f = pipeline::H5File::Open(UoiPath(dir)).take();
  EXPECT_EQ(f.GetAttrInt("/", "positives").take() + f.GetAttrInt("/", "negatives").take(), pairs);
  // The kept epoch is the best val AP on unknown classes (column 3).
  std::vector<double> isr;
  pipeline::Dims d;
  ASSERT_TRUE(f.Read("/isr", &isr, &d).ok());
  ASSERT_EQ(d[0], 3u);
  ASSERT_EQ(d[1], 7u);
  int best = 0;
  for (int e = 1; e < 3; ++e)
    if (isr[size_t(e) * 7 + 3] > isr[size_t(best) * 7 + 3]) best = e;
  EXPECT_EQ(f.GetAttrInt("/", "kept_epoch").take(), best + 1);
  EXPECT_TRUE(pipeline::FileExists(dir + "/uoi_isr.csv"));
  EXPECT_TRUE(pipeline::FileExists(dir + "/uoi_isr.png"));

  std::string report;
  auto r = EvaluateUoi(dir, "val", dir + "/uoi_val.json", &report);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_NE(report.find("uoi_unknown_ap: "), std::string::npos);
  EXPECT_EQ(report.substr(report.rfind('\n', report.size() - 2) + 1, 15), "uoi_unseen_ap: ");
  // The val figures of the kept epoch are the table's.
  EXPECT_NEAR(r.value()["unknown"]["ap"].get<double>(), isr[size_t(best) * 7 + 3], 1e-4);
  EXPECT_FALSE(EvaluateUoi(dir, "train", "", &report).ok());

  // uoi-buffers: a training scene holds the unknown classes, a val scene the
  // unknown and the unseen ones; CLS is the UOI's on the mean generated map,
  // or with ground_truth_cls exactly the visibility.
  auto gen = ReadGenerated(dir).take();
  auto uoi = LoadUoi(dir, cfg, gen).take();
  const size_t unknown = cat.Targets("thor", data::TargetKind::kUnknown).size();
  for (const char* name : {"FloorPlan1", "FloorPlan21"}) {
    const auto spec = FindScene(cfg, name).take();
    for (bool gt : {false, true}) {
      UoiSettings bs = us;
      bs.ground_truth_cls = gt;
      Status b = RunUoiBuffersStage(dir, cfg, spec, bs, {}, &skipped);
      ASSERT_TRUE(b.ok()) << b.ToString();
      auto bf = pipeline::H5File::Open(UoiBuffersPath(dir, name, gt)).take();
      auto buf = data::ReadUoiBuffers(bf).take();
      EXPECT_EQ(buf.cls_source, gt ? "ground_truth" : "uoi");
      EXPECT_EQ(buf.classes.size(), spec.split == 0 ? unknown : gen.classes.size()) << name;
      auto sm = LoadSceneMaps(dir, name, gen.D).take();
      ASSERT_EQ(buf.states, int(sm.maps.rows()));
      const int u = 1, state = 5, m = gen.Index(buf.classes[u]);
      models::Mat<float> ft, logit;
      uoi.net->Forward(sm.maps.row(state), Eigen::Map<const models::Mat<float>>(gen.mean(size_t(m)), 1, gen.D), 1, &ft,
                       &logit, nullptr);
      const float want = gt ? float(Visible(sm, state, buf.classes[u])) : 1.f / (1.f + std::exp(-logit(0, 0)));
      EXPECT_NEAR(buf.cls[size_t(state) * buf.classes.size() + u], want, 1e-5) << name;
      EXPECT_NEAR(buf.ft[(size_t(state) * buf.classes.size() + u) * size_t(buf.feature) + 3], ft(0, 3), 2e-3);
    }
  }
  // The navigation reader gives the same CLS and f_t in memory and streamed.
  {
    UoiSettings bs = us;
    bs.ground_truth_cls = false;
    for (const char* name : {"FloorPlan1", "FloorPlan21"})
      ASSERT_TRUE(RunUoiBuffersStage(dir, cfg, FindScene(cfg, name).take(), bs, {}, &skipped).ok());
    auto mem = LoadNavWorld(dir, {"FloorPlan1", "FloorPlan21"}, {true, true}, ObsStore::kMemory, UoiSource::kUoi).take();
    auto str = LoadNavWorld(dir, {"FloorPlan1", "FloorPlan21"}, {true, true}, ObsStore::kStream, UoiSource::kUoi).take();
    ASSERT_TRUE(str.streamed);
    NavReader rm(&mem), rs(&str);
    auto bf = pipeline::H5File::Open(UoiBuffersPath(dir, "FloorPlan21")).take();
    auto buf = data::ReadUoiBuffers(bf).take();
    const int F = mem.uoi_dim, cls_id = buf.classes.back(), u = buf.columns() - 1;  // an unseen class
    ASSERT_EQ(F, buf.feature);
    std::vector<float> a(static_cast<size_t>(F)), b(static_cast<size_t>(F));
    float ca = 0, cb = 0;
    for (int state : {0, 7, buf.states - 1}) {
      ASSERT_TRUE(rm.FillUoi(1, state, cls_id, &ca, a.data()).ok());
      ASSERT_TRUE(rs.FillUoi(1, state, cls_id, &cb, b.data()).ok());
      EXPECT_EQ(ca, cb);
      EXPECT_EQ(a, b);
      EXPECT_EQ(ca, buf.cls[size_t(state) * size_t(buf.columns()) + size_t(u)]);
      EXPECT_EQ(a[2], buf.ft[(size_t(state) * size_t(buf.columns()) + size_t(u)) * size_t(F) + 2]);
    }
    // The ground-truth world: the same f_t, CLS the visibility.
    auto truth = LoadNavWorld(dir, {"FloorPlan1", "FloorPlan21"}, {true, true}, ObsStore::kMemory,
                              UoiSource::kGroundTruth).take();
    NavReader rt(&truth);
    auto sm = LoadSceneMaps(dir, "FloorPlan21", truth.channels * truth.side * truth.side).take();
    for (int state : {0, 7, buf.states - 1}) {
      ASSERT_TRUE(rm.FillUoi(1, state, cls_id, &ca, a.data()).ok());
      ASSERT_TRUE(rt.FillUoi(1, state, cls_id, &cb, b.data()).ok());
      EXPECT_EQ(a, b);
      EXPECT_EQ(cb, Visible(sm, state, cls_id) ? 1.f : 0.f);
    }
    // A UOI buffer where the ground truth belongs is refused, by its cls_source.
    ASSERT_TRUE(pipeline::WriteFileAtomic(UoiBuffersPath(dir, "FloorPlan21", true),
                                          testing::ReadBytes(UoiBuffersPath(dir, "FloorPlan21")))
                    .ok());
    auto wrong = LoadNavWorld(dir, {"FloorPlan21"}, {true}, ObsStore::kMemory, UoiSource::kGroundTruth);
    ASSERT_FALSE(wrong.ok());
    EXPECT_NE(wrong.status().message().find("cls_source: expected 'ground_truth', found 'uoi'"), std::string::npos)
        << wrong.status().message();
    // A training scene has no unseen column; a world without UOI buffers has none at all.
    EXPECT_FALSE(rm.FillUoi(0, 0, cls_id, &ca, a.data()).ok());
    auto plain = LoadNavWorld(dir, {"FloorPlan1"}, {true}, ObsStore::kMemory).take();
    NavReader rp(&plain);
    EXPECT_FALSE(rp.FillUoi(0, 0, buf.classes.front(), &ca, a.data()).ok());
  }
  const auto perception = data::ListPerceptionScenes(cfg);
  ASSERT_FALSE(perception.empty());
  EXPECT_FALSE(RunUoiBuffersStage(dir, cfg, perception[0], us, {}, &skipped).ok());
}

TEST(Uoi, BadSettingsAreNamed) {
  UoiSettings us;
  us.d_model = 30;
  std::string err;
  EXPECT_FALSE(us.Validate(&err));
  EXPECT_NE(err.find("d_model: expected a multiple of 4"), std::string::npos) << err;
  us = UoiSettings{};
  us.threshold = 0;
  EXPECT_FALSE(us.Validate(&err));
  EXPECT_NE(err.find("threshold"), std::string::npos) << err;
  Status m = us.MergeJson(pipeline::Json{{"layer", 2}}, "uoi.json");
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.message().find("layer"), std::string::npos);
}

}  // namespace
}  // namespace zsnav::stages
