// The detector and object-buffer stages on the tiny world: strictly
// zero-shot training sets, a detector that overfits a few frames,
// deterministic stages, buffers' shapes and zero rows, refusal of files made
// from another backbone, and the exported layouts read back by h5py.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>

#include "data/catalog/catalog.h"
#include "data/store/frames.h"
#include "data/store/object_buffers.h"
#include "data/world/scene.h"
#include "models/nn/optim.h"
#include "pipeline/artifact.h"
#include "pipeline/h5.h"
#include "pipeline/json_config.h"
#include "stages/formats/ai2thor.h"
#include "stages/perception/perception_stages.h"
#include "stages/world/render_context.h"
#include "test_paths.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

class DetectorTest : public ::testing::Test {
 protected:
  void SetUp() override { ZSNAV_SKIP_WITHOUT_OSMESA(); }
  // A private copy of the shared tiny world with every perception stage run.
  static std::string PerceivedTinyWorld(const std::string& name) {
    std::string src = testing::TinyWorld("thor"), dst = testing::FreshDir(name);
    std::string cmd = "cp -r '" + src + "/.' '" + dst + "'";
    EXPECT_EQ(std::system(cmd.c_str()), 0);
    auto cfg = LoadWorld(dst).value();
    Status s = RunPerception(dst, cfg, false);
    EXPECT_TRUE(s.ok()) << s.ToString();
    return dst;
  }
};

// The detector's input dropout: whole channel planes zeroed, the others
// scaled by 1 / (1 − p), from the row's own draws.
TEST(DropChannels, ZeroesWholePlanesAndScalesTheRest) {
  const int C = 64, plane = 9;
  std::vector<float> row(size_t(C) * plane);
  for (size_t i = 0; i < row.size(); ++i) row[i] = 1.f + float(i);
  auto dropped = [&](uint64_t seed) {
    std::vector<float> r = row;
    pipeline::Rng rng(seed);
    models::DropChannels(r.data(), C, plane, 0.25, &rng);
    return r;
  };
  const auto a = dropped(3), b = dropped(3), c = dropped(4);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  int zeroed = 0;
  for (int ch = 0; ch < C; ++ch) {
    const bool off = a[size_t(ch) * plane] == 0.f;
    zeroed += off;
    for (int i = 0; i < plane; ++i) {
      const size_t k = size_t(ch) * plane + size_t(i);
      EXPECT_FLOAT_EQ(a[k], off ? 0.f : row[k] / 0.75f) << ch << " " << i;
    }
  }
  EXPECT_GT(zeroed, 4);  // 16 expected of 64
  EXPECT_LT(zeroed, 32);
}

// Repeat factor sampling: f_c is the fraction of images with a target of
// c (counted once per image), an image's factor the largest
// sqrt(t / f_c) over its classes and never below 1; no threshold, no change.
TEST(RepeatFactors, AreLvisFactorsOfEachImagesRarestClass) {
  auto sample = [](std::vector<int> classes) {
    DetectorSample s;
    for (int c : classes) s.targets.push_back({c, {0.5, 0.5, 0.1, 0.1}});
    return s;
  };
  // Class 0 in 3 of 4 images (twice in one), class 1 in 1 of 4, class 2 in none.
  const std::vector<DetectorSample> samples = {sample({0, 0}), sample({0}), sample({0, 1}), sample({})};
  const auto r = RepeatFactors(samples, 3, 0.5);
  ASSERT_EQ(r.size(), 4u);
  EXPECT_DOUBLE_EQ(r[0], 1.0);  // sqrt(0.5 / 0.75) < 1
  EXPECT_DOUBLE_EQ(r[1], 1.0);
  EXPECT_DOUBLE_EQ(r[2], std::sqrt(0.5 / 0.25));  // class 1's, the larger
  EXPECT_DOUBLE_EQ(r[3], 1.0);                    // no target
  for (double v : RepeatFactors(samples, 3, 0)) EXPECT_EQ(v, 1.0);
  const auto high = RepeatFactors(samples, 3, 3.0);
  EXPECT_DOUBLE_EQ(high[0], 2.0);  // sqrt(3 / 0.75)
}

// The buffers stage refuses a perception-only scene (no graph, no
// episodes), naming it, before it reads anything.
TEST_F(DetectorTest, BuffersRefuseAPerceptionOnlyScene) {
  std::string dir = testing::TinyWorld("thor");
  auto cfg = LoadWorld(dir).value();
  const auto perception = data::ListPerceptionScenes(cfg);
  ASSERT_FALSE(perception.empty());
  bool skipped = true;
  Status s = RunBuffersStage(dir, cfg, perception[0], {}, &skipped);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find(perception[0].name), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("buffers"), std::string::npos) << s.message();
  EXPECT_FALSE(pipeline::FileExists(BuffersPath(dir, perception[0].name)));
}

TEST_F(DetectorTest, TrainingSetIsStrictlyZeroShot) {
  std::string dir = testing::TinyWorld("thor");
  auto cfg = LoadWorld(dir).value();
  const auto& cat = data::Catalog::Embedded();
  const auto& known = cat.Targets("thor", data::TargetKind::kKnown);
  std::vector<std::string> names;
  auto samples = BuildDetectorSamples(dir, cfg, 0, true, &names);
  ASSERT_TRUE(samples.ok()) << samples.status().ToString();
  int boxes = 0, unknown_seen = 0, perception_only = 0;
  for (const auto& n : names) {
    EXPECT_EQ(FindScene(cfg, n).value().split, 0) << n << " is not a training scene";
    perception_only += FindScene(cfg, n).value().perception;
    auto scene = LoadSceneArtifact(dir, n, nullptr).take();
    for (const auto& inst : scene.instances) {
      EXPECT_NE(cat.Kind("thor", inst.class_id), data::TargetKind::kUnseen) << n;
      unknown_seen += cat.Kind("thor", inst.class_id) == data::TargetKind::kUnknown;
    }
  }
  EXPECT_GT(unknown_seen, 0) << "the tiny training scenes should hold unknown objects (as background)";
  EXPECT_EQ(perception_only, int(data::ListPerceptionScenes(cfg).size())) << "the perception-only scenes train too";
  EXPECT_GT(perception_only, 0);
  // Every label is a known class index; the boxes are inside the frame.
  for (const auto& s : samples.value())
    for (const auto& t : s.targets) {
      ASSERT_GE(t.cls, 0);
      ASSERT_LT(t.cls, int(known.size()));
      EXPECT_GT(t.cxcywh[2], 0);
      EXPECT_LE(t.cxcywh[0] + t.cxcywh[2] / 2, 1.0 + 1e-9);
      ++boxes;
    }
  EXPECT_GT(boxes, 100);
  // No unseen box in any training frame; unknown ones (background) there are.
  int unknown_boxes = 0;
  for (const auto& s : samples.value()) {
    EXPECT_TRUE(s.unseen_boxes.empty());
    unknown_boxes += int(s.unknown_boxes.size());
  }
  EXPECT_GT(unknown_boxes, 0);
  // The detector has an output per known class and one for no-object: none
  // for unlabeled objects.
  DetectorSettings ds = DetectorFor(cfg);
  ds.net.classes = int(known.size());
  pipeline::Rng r(1);
  models::Detector<float> det(ds.net, &r);
  EXPECT_EQ(det.outputs(), int(known.size()) + 1);
}

TEST_F(DetectorTest, OverfitsAFewTrainingFrames) {
  std::string dir = PerceivedTinyWorld("detector_overfit");
  auto cfg = LoadWorld(dir).value();
  std::vector<std::string> names;
  auto samples = BuildDetectorSamples(dir, cfg, 0, true, &names).take();
  // Eight frames with boxes, from the first training scene.
  auto ff = pipeline::H5File::Open(FeaturesPath(dir, names[0])).take();
  int C = int(ff.GetAttrInt("/", "channels").value()), side = int(ff.GetAttrInt("/", "map_side").value());
  std::vector<models::Mat<float>> maps;
  std::vector<const DetectorSample*> picked;
  for (const auto& s : samples) {
    if (s.scene != 0 || s.targets.empty() || picked.size() == 8) continue;
    if (!picked.empty() && s.state < picked.back()->state + 40) continue;  // spread over the scene
    models::Mat<float> m(1, C * side * side);
    ASSERT_TRUE(ff.ReadBlock("/features", hsize_t(s.state), pipeline::Dims{1, hsize_t(m.cols())}, m.data()).ok());
    maps.push_back(m);
    picked.push_back(&s);
  }
  ASSERT_EQ(picked.size(), 8u);
  DetectorSettings ds = DetectorFor(cfg);
  ds.net.channels = C, ds.net.map_side = side;
  ds.net.classes = int(data::Catalog::Embedded().Targets("thor", data::TargetKind::kKnown).size());
  pipeline::Rng r(2);
  models::Detector<float> det(ds.net, &r);
  auto params = models::CollectParams<float>(&det);
  models::AdamOptions ao;
  ao.lr = 5e-4, ao.eps = 1e-8, ao.amsgrad = false;
  models::Adam<float> adam(params, ao);
  models::SetLossWeights w;
  double ce_norm = 0, nb = 0;
  for (auto* s : picked) {
    const double t = double(s->targets.size());
    ce_norm += t + w.no_object * (ds.net.queries - t), nb += t;
  }
  // 800 steps: at 500 a class with two boxes was still missed on one CPU
  // (AMD EPYC with AVX512_BF16, 2026-12-17), everything else at AP 1.
  for (int step = 0; step < 800; ++step) {
    models::ZeroGrad<float>(&det);
    for (size_t n = 0; n < picked.size(); ++n) det.TrainImage(maps[n].data(), picked[n]->targets, w, ce_norm, nb);
    models::ClipGradNorm(params, 1.0);
    adam.Step();
  }
  std::vector<std::vector<models::Detection>> dets;
  std::vector<std::vector<models::GroundTruth>> gts;
  for (size_t n = 0; n < picked.size(); ++n) {
    models::Detector<float>::Output out;
    det.Forward(maps[n].data(), &out, nullptr);
    dets.push_back(models::Postprocess(out.logits.back(), out.boxes.back()));
    gts.push_back(picked[n]->truths);
  }
  auto ap = models::AveragePrecision(dets, gts, ds.net.classes, 0.5);
  std::string per_class;
  for (size_t k = 0; k < ap.ap.size(); ++k)
    if (ap.positives[k] > 0) per_class += " " + std::to_string(k) + ":" + std::to_string(ap.ap[k]);
  EXPECT_GT(ap.mean, 0.9) << "per class (index:AP)" << per_class;
}

// The focal head through the stages: trained, written with its attribute,
// loaded with K outputs and no no-object, evaluated (with the present-flag
// sweep) and turned into buffers; a bad attribute is refused by name.
TEST_F(DetectorTest, FocalDetectorTrainsLoadsEvaluatesAndBuffers) {
  std::string dir = PerceivedTinyWorld("detector_focal");
  auto cfg = LoadWorld(dir).value();
  const int K = int(data::Catalog::Embedded().Targets("thor", data::TargetKind::kKnown).size());
  DetectorSettings ds = DetectorFor(cfg);
  ds.net.focal = true;
  bool skipped = false;
  StageOptions force;
  force.force = true;
  ASSERT_TRUE(RunDetectorStage(dir, cfg, ds, force, &skipped).ok());
  {
    auto d = LoadDetector(dir);
    ASSERT_TRUE(d.ok()) << d.status().ToString();
    EXPECT_TRUE(d.value().config().focal);
    EXPECT_EQ(d.value().outputs(), K);  // one sigmoid per known class, no no-object
  }
  auto e = EvaluateDetector(dir, cfg, 1, 0, 0.5);
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  ASSERT_EQ(e.value().sweep_threshold.size(), 9u);
  for (size_t k = 1; k < 9; ++k) EXPECT_LE(e.value().sweep_recall[k], e.value().sweep_recall[k - 1]);
  const auto j = pipeline::Json::parse(DetectorEvaluationJson(e.value()));
  EXPECT_EQ(j["present_sweep"]["recall"].size(), 9u);
  // The zero-shot diagnostics: val frames hold unseen objects; not counting
  // the detections on them (then on unknown ones too) only removes false
  // positives, so the mean AP cannot fall.
  EXPECT_GT(e.value().images_with_unseen, 0);
  EXPECT_GE(e.value().ap_unseen_ignored.mean, e.value().ap.mean - 1e-12);
  EXPECT_GE(e.value().ap_others_ignored.mean, e.value().ap_unseen_ignored.mean - 1e-12);
  EXPECT_EQ(j["images_with_unseen"].get<int>(), e.value().images_with_unseen);
  EXPECT_TRUE(j.contains("map_unseen_unknown_ignored"));
  // The mean over the classes with at least kStableApBoxes boxes, by hand.
  double sum = 0;
  int n = 0;
  for (size_t c = 0; c < e.value().ap.ap.size(); ++c)
    if (e.value().ap.positives[c] >= kStableApBoxes) sum += e.value().ap.ap[c], ++n;
  EXPECT_GT(n, 0);  // tiny val has classes with 50 boxes or more
  EXPECT_EQ(e.value().stable_classes, n);
  EXPECT_NEAR(e.value().map_stable, n ? sum / n : 0.0, 1e-12);
  EXPECT_EQ(j["stable_classes"].get<int>(), n);
  for (const auto& spec : data::ListScenes(cfg)) ASSERT_TRUE(RunBuffersStage(dir, cfg, spec, force, &skipped).ok());
  auto f = pipeline::H5File::Open(DetectorPath(dir), true);
  ASSERT_TRUE(f.value().SetAttr("/", "focal", int64_t{2}).ok());
  ASSERT_TRUE(f.value().Close().ok());
  auto bad = LoadDetector(dir);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("detector.h5: attribute focal: expected 0 or 1, got 2"), std::string::npos)
      << bad.status().message();
}

// The finer map through the stages: a detector that reads it is refused
// on features without it (naming the attribute and the stage to rerun);
// the features stage adds layer3's maps beside unchanged /features; the
// detector trains, loads (fine attributes), evaluates and makes buffers;
// a bad fine attribute is refused by name.
TEST_F(DetectorTest, FinerMapDetectorTrainsLoadsEvaluatesAndBuffers) {
  std::string dir = PerceivedTinyWorld("detector_fine");
  auto cfg = LoadWorld(dir).value();
  ASSERT_FALSE(FeaturesCarryFineMaps(cfg));  // tiny's detector reads the map alone
  DetectorSettings ds = DetectorFor(cfg);
  ds.net.fine_layers = 1;
  ds.net.refine = true;  // and box refinement, recorded in detector.h5 as the finer map is
  bool skipped = false;
  StageOptions force;
  force.force = true;
  Status no_fine = RunDetectorStage(dir, cfg, ds, force, &skipped);
  ASSERT_FALSE(no_fine.ok());
  EXPECT_NE(no_fine.message().find(": attribute fine_channels: expected the finer maps (/fine)"), std::string::npos)
      << no_fine.message();
  EXPECT_NE(no_fine.message().find("zsnav stage features"), std::string::npos) << no_fine.message();

  const auto all = data::ListAllScenes(cfg);
  const std::string first = FeaturesPath(dir, all[0].name);
  std::vector<float> coarse_before, coarse_after, fine;
  {
    auto f = pipeline::H5File::Open(first).take();
    ASSERT_TRUE(f.Read("/features", &coarse_before).ok());
  }
  for (const auto& spec : all) ASSERT_TRUE(RunFeaturesStage(dir, cfg, spec, true, force, &skipped).ok()) << spec.name;
  auto backbone = LoadBackbone(dir).take();
  {
    auto f = pipeline::H5File::Open(first).take();
    ASSERT_TRUE(f.Read("/features", &coarse_after).ok());
    ASSERT_TRUE(f.Read("/fine", &fine).ok());
    EXPECT_EQ(f.GetAttrInt("/", "fine_channels").value(), backbone->fine_channels());
    EXPECT_EQ(f.GetAttrInt("/", "fine_side").value(), backbone->fine_side());
    EXPECT_EQ(backbone->fine_side(), 2 * backbone->map_side());
    EXPECT_EQ(backbone->fine_channels() * 2, backbone->channels());
  }
  EXPECT_TRUE(coarse_after == coarse_before);  // the navigation's maps are the same bytes
  ASSERT_EQ(
      fine.size() * size_t(backbone->channels()) * size_t(backbone->map_side() * backbone->map_side()),
      coarse_after.size() * size_t(backbone->fine_channels()) * size_t(backbone->fine_side() * backbone->fine_side()));

  ASSERT_TRUE(RunDetectorStage(dir, cfg, ds, force, &skipped).ok());
  {
    auto d = LoadDetector(dir);
    ASSERT_TRUE(d.ok()) << d.status().ToString();
    EXPECT_EQ(d.value().config().fine_layers, 1);
    EXPECT_EQ(d.value().config().fine_side, backbone->fine_side());
    EXPECT_TRUE(d.value().config().refine);
    EXPECT_TRUE(d.value().config().refine_detach);
    EXPECT_EQ(d.value().input_size(),
              int64_t(backbone->channels()) * backbone->map_side() * backbone->map_side() +
                  int64_t(backbone->fine_channels()) * backbone->fine_side() * backbone->fine_side());
  }
  auto e = EvaluateDetector(dir, cfg, 1, 0, 0.5);
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  EXPECT_GT(e.value().images, 0);
  for (const auto& spec : data::ListScenes(cfg)) ASSERT_TRUE(RunBuffersStage(dir, cfg, spec, force, &skipped).ok());
  // A val scene's features remade without the finer map: evaluation refuses them by name.
  for (const auto& spec : data::ListScenes(cfg))
    if (spec.split == 1) {
      ASSERT_TRUE(RunFeaturesStage(dir, cfg, spec, false, force, &skipped).ok());
      auto refused = EvaluateDetector(dir, cfg, 1, 0, 0.5);
      ASSERT_FALSE(refused.ok());
      EXPECT_NE(refused.status().message().find(spec.name + ".h5: attribute fine_channels"), std::string::npos)
          << refused.status().message();
      break;
    }
  {
    auto g = pipeline::H5File::Open(DetectorPath(dir), true);
    ASSERT_TRUE(g.value().SetAttr("/", "refine", int64_t{2}).ok());
    ASSERT_TRUE(g.value().Close().ok());
    auto bad_refine = LoadDetector(dir);
    ASSERT_FALSE(bad_refine.ok());
    EXPECT_NE(bad_refine.status().message().find("detector.h5: attribute refine: expected 0 or 1, got 2"),
              std::string::npos)
        << bad_refine.status().message();
  }
  auto f = pipeline::H5File::Open(DetectorPath(dir), true);
  ASSERT_TRUE(f.value().SetAttr("/", "refine", int64_t{1}).ok());
  ASSERT_TRUE(f.value().SetAttr("/", "fine_side", int64_t{backbone->map_side() + 1}).ok());
  ASSERT_TRUE(f.value().Close().ok());
  auto bad = LoadDetector(dir);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("detector.h5: attributes fine_layers / fine_channels / fine_side: expected"),
            std::string::npos)
      << bad.status().message();
}

TEST_F(DetectorTest, StagesAreDeterministicAndBuffersHaveTheirShapes) {
  std::string dir = PerceivedTinyWorld("detector_run");
  auto cfg = LoadWorld(dir).value();
  const int K = int(data::Catalog::Embedded().Targets("thor", data::TargetKind::kKnown).size());
  // Loss recorded per step; the forced rerun writes the same bytes.
  const std::string det_bytes = testing::ReadBytes(DetectorPath(dir));
  bool skipped = false;
  ASSERT_TRUE(RunDetectorStage(dir, cfg, {}, &skipped).ok());
  EXPECT_TRUE(skipped);
  StageOptions force;
  force.force = true;
  ASSERT_TRUE(RunDetectorStage(dir, cfg, force, &skipped).ok());
  EXPECT_TRUE(testing::ReadBytes(DetectorPath(dir)) == det_bytes);
  // The denoising groups are recorded and read back (their label embedding
  // is among the weights).
  auto loaded = LoadDetector(dir);
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  EXPECT_GT(DetectorFor(cfg).net.dn_groups, 0);
  EXPECT_EQ(loaded.value().config().dn_groups, DetectorFor(cfg).net.dn_groups);
  const auto spec = data::ListScenes(cfg)[0];
  const std::string buf_bytes = testing::ReadBytes(BuffersPath(dir, spec.name));
  ASSERT_TRUE(RunBuffersStage(dir, cfg, spec, force, &skipped).ok());
  EXPECT_TRUE(testing::ReadBytes(BuffersPath(dir, spec.name)) == buf_bytes);

  auto bf = pipeline::H5File::Open(BuffersPath(dir, spec.name)).take();
  auto b = data::ReadObjectBuffers(bf).take();
  auto fr = pipeline::H5File::Open(WorldPaths{dir}.frames(spec.name)).take();
  auto st = data::ReadFrameStats(fr).take();
  EXPECT_EQ(b.num_states(), st.num_states());
  EXPECT_EQ(b.classes, K);
  EXPECT_EQ(b.dim, DetectorFor(cfg).net.d);
  // Poses are the states' (cell centre, 45-degree headings, horizons 0/30).
  for (int s = 0; s < b.num_states(); s += 97) {
    EXPECT_NEAR(b.Pose(s).x, st.grid[2] + st.states[size_t(s) * 4] * st.grid[4], 1e-5);
    EXPECT_EQ(b.Pose(s).yaw_deg, 45.f * float(st.states[size_t(s) * 4 + 2]));
  }
  // The dense view: a row per known class, zeros (and present 0) where absent.
  int empty_states = 0, rows = 0;
  for (int s = 0; s < b.num_states(); ++s) {
    data::DenseObjects d;
    b.Dense(s, &d);
    ASSERT_EQ(d.feature.size(), size_t(K) * size_t(b.dim));
    ASSERT_EQ(d.box.size(), size_t(K) * 4);
    for (int c = 0; c < K; ++c) {
      if (d.present[size_t(c)]) {
        ++rows;
        EXPECT_GE(d.score[size_t(c)], b.present_threshold);
        continue;
      }
      EXPECT_EQ(d.score[size_t(c)], 0.f);
      for (int k = 0; k < b.dim; ++k) ASSERT_EQ(d.feature[size_t(c) * size_t(b.dim) + size_t(k)], 0.f);
    }
    empty_states += b.offsets[size_t(s)] == b.offsets[size_t(s) + 1];
  }
  EXPECT_EQ(rows, b.rows());
  EXPECT_GT(rows, 0) << "the tiny detector should find some known objects";
  EXPECT_GT(empty_states, 0);
  // The six numbers of MCFM's p for a current-frame object.
  const auto p = data::DatCoordinates(b.Pose(0), b.Pose(0));
  const std::array<float, 6> now{0, 0, 0, 1, 0, 1};
  EXPECT_EQ(p, now);
}

TEST_F(DetectorTest, FilesFromAnotherBackboneAreRefused) {
  std::string dir = PerceivedTinyWorld("detector_refuse");
  auto cfg = LoadWorld(dir).value();
  const auto spec = data::ListScenes(cfg)[0];
  // Another backbone: retrained from another seed, features left as they were.
  const std::string old_fp =
      pipeline::CheckArtifact(BackbonePath(dir), "backbone", kBackboneSchema).value().fingerprint;
  {
    auto other = cfg;
    other.seed = 99;
    bool sk = false;
    StageOptions f;
    f.force = true;
    ASSERT_TRUE(RunBackboneStage(dir, other, f, &sk).ok());
  }
  const std::string new_fp =
      pipeline::CheckArtifact(BackbonePath(dir), "backbone", kBackboneSchema).value().fingerprint;
  ASSERT_NE(old_fp, new_fp);
  bool skipped = false;
  StageOptions force;
  force.force = true;
  Status s = RunBuffersStage(dir, cfg, spec, force, &skipped);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("made from backbone"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find(old_fp), std::string::npos) << s.message();
  EXPECT_NE(s.message().find(new_fp), std::string::npos) << s.message();
  EXPECT_NE(s.message().find(FeaturesPath(dir, spec.name)), std::string::npos) << s.message();
  auto d = LoadDetector(dir);
  ASSERT_FALSE(d.ok());
  EXPECT_NE(d.status().message().find("detector.h5: made from backbone"), std::string::npos) << d.status().message();
}

TEST_F(DetectorTest, ExportedLayoutsReadBackWithH5py) {
  if (std::system("/usr/bin/python3 -c 'import h5py, numpy' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "Debian's python3-h5py not installed (make deps installs it)";
  std::string dir = PerceivedTinyWorld("detector_export");
  ASSERT_TRUE(ExportAi2thor(dir, dir + "/e", nullptr).ok());
  std::string cmd = std::string("/usr/bin/python3 ") + ZSNAV_SOURCE_DIR + "/tests/python/check_perception_export.py " +
                    dir + "/e " + dir + " > " + dir + "/py.txt 2>&1";
  int rc = std::system(cmd.c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 0) << testing::ReadBytes(dir + "/py.txt");
  EXPECT_NE(testing::ReadBytes(dir + "/py.txt").find("0 failures"), std::string::npos);
}

TEST_F(DetectorTest, CliEvaluatesTheDetector) {
  std::string dir = PerceivedTinyWorld("detector_cli");
  const std::string bin = std::string(ZSNAV_BINARY);
  const std::string cmd =
      bin + " evaluate-detector --world " + dir + " --out " + dir + "/det.json > " + dir + "/det.md 2>/dev/null";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  auto j = pipeline::Json::parse(testing::ReadBytes(dir + "/det.json"));
  EXPECT_EQ(j["split"], "val");
  EXPECT_GT(j["images"].get<int>(), 100);
  EXPECT_EQ(j["per_class"].size(), data::Catalog::Embedded().Targets("thor", data::TargetKind::kKnown).size());
  EXPECT_NE(testing::ReadBytes(dir + "/det.md").find("mAP@0.5:"), std::string::npos);
  // The backbone's head on the same images: an AP in (0, 1] (the tiny val
  // rooms hold known objects).
  ASSERT_TRUE(j.contains("backbone_presence_map"));
  EXPECT_GT(j["backbone_presence_map"].get<double>(), 0.0);
  EXPECT_LE(j["backbone_presence_map"].get<double>(), 1.0);
  EXPECT_NE(testing::ReadBytes(dir + "/det.md").find("backbone presence AP"), std::string::npos);
  EXPECT_EQ(j["iou"].get<double>(), 0.5);
  for (const char* k : {"map_within_cell", "map_larger"}) {
    EXPECT_GE(j[k].get<double>(), 0.0) << k;
    EXPECT_LE(j[k].get<double>(), 1.0) << k;
  }
  EXPECT_NE(testing::ReadBytes(dir + "/det.md").find("by size: within one map cell"), std::string::npos);

  // A looser IoU can only match more: every class's AP at 0.1 is at least
  // its AP at 0.5 (the same detections, ranked the same way).
  auto cfg = LoadWorld(dir);
  ASSERT_TRUE(cfg.ok());
  auto strict = EvaluateDetector(dir, cfg.value(), 1, 0, 0.5), loose = EvaluateDetector(dir, cfg.value(), 1, 0, 0.1);
  ASSERT_TRUE(strict.ok() && loose.ok());
  EXPECT_DOUBLE_EQ(strict.value().ap.mean, j["map"].get<double>());
  for (size_t c = 0; c < strict.value().ap.ap.size(); ++c)
    if (!std::isnan(strict.value().ap.ap[c])) {
      EXPECT_GE(loose.value().ap.ap[c], strict.value().ap.ap[c]) << c;
    }
  EXPECT_NE(DetectorEvaluationMarkdown(loose.value()).find("mAP@0.1:"), std::string::npos);
  const std::string bad = bin + " evaluate-detector --world " + dir + " --iou 1.5 > " + dir + "/bad.txt 2>&1";
  EXPECT_NE(std::system(bad.c_str()), 0);
  EXPECT_NE(testing::ReadBytes(dir + "/bad.txt").find("--iou: expected in (0, 1], got 1.5\n"), std::string::npos)
      << testing::ReadBytes(dir + "/bad.txt");
}

}  // namespace
}  // namespace zsnav::stages
