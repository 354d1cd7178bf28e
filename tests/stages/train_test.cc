// Navigation learning on the perceived tiny world: the A3C loss by hand,
// Hogwild bookkeeping, overfitting one episode, exact resume, evaluation
// determinism, strict zero-shot, non-finite stops and the CLI.
#include "stages/nav/train.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <thread>

#include "models/nn/bf16_gemm.h"
#include "models/nn/losses.h"
#include "pipeline/artifact.h"
#include "pipeline/json_config.h"
#include "stages/eval/evaluate.h"
#include "stages/nav/agent.h"
#include "stages/nav/nav_world.h"
#include "stages/world/world_stages.h"
#include "test_paths.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

using models::Mat;

// Two steps, three actions' worth of logits, by hand: γ = 0.5, τ = 1,
// β = 0.1, bootstrap 2.
TEST(A3c, LossTermsOfAHandComputedRollout) {
  Mat<double> logits(2, 2), values(2, 1);
  logits << 0.0, std::log(3.0),  // π = (1/4, 3/4)
      0.0, 0.0;                  // π = (1/2, 1/2)
  values << 1.0, 0.5;
  std::vector<int> actions{1, 0};
  std::vector<double> rewards{-1.0, 3.0};
  models::A3cOptions o;
  o.gamma = 0.5, o.tau = 1.0, o.entropy_beta = 0.1;
  Mat<double> dl, dv;
  auto t = models::A3cLoss(logits, values, actions, rewards, 2.0, o, &dl, &dv);
  // Returns: R1 = 3 + 0.5·2 = 4, R0 = −1 + 0.5·4 = 1; advantages 3.5, 0.
  EXPECT_NEAR(t.value, 0.5 * 3.5 * 3.5 + 0.5 * 0.0 * 0.0, 1e-12);
  // δ1 = 3 + 0.5·2 − 0.5 = 3.5, gae1 = 3.5; δ0 = −1 + 0.5·0.5 − 1 = −1.75,
  // gae0 = −1.75 + 0.5·3.5 = 0.
  const double H0 = -(0.25 * std::log(0.25) + 0.75 * std::log(0.75)), H1 = std::log(2.0);
  EXPECT_NEAR(t.entropy, H0 + H1, 1e-12);
  EXPECT_NEAR(t.policy, -(std::log(0.75) * 0.0 + 0.1 * H0) - (std::log(0.5) * 3.5 + 0.1 * H1), 1e-12);
  EXPECT_NEAR(t.total, t.policy + 0.5 * t.value, 1e-12);
  // d/dlogits of −log π(a)·gae at step 1: −gae (onehot − π) = (−1.75, 1.75),
  // plus the entropy term β p_k (log p_k + H) = 0 at a uniform π.
  EXPECT_NEAR(dl(1, 0), -1.75, 1e-12);
  EXPECT_NEAR(dl(1, 1), 1.75, 1e-12);
  EXPECT_NEAR(dv(0, 0), -0.5 * 0.0, 1e-12);
  EXPECT_NEAR(dv(1, 0), -0.5 * 3.5, 1e-12);
}

class TrainTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ZSNAV_SKIP_WITHOUT_OSMESA();
    world_ = testing::PerceivedTinyWorld();
  }
  void ResumeEqualsUninterrupted(const std::string& gemm);
  TrainOptions Options(const std::string& out, int64_t steps, int workers = 1) {
    TrainOptions o;
    o.world = world_, o.out = out, o.steps = steps, o.workers = workers, o.quiet = true;
    return o;
  }
  std::string world_;
};

TrainSettings TinySettings(int64_t steps) {
  TrainSettings s = TrainSettings::ForProfile("tiny", "baseline").value();
  s.steps = steps;
  return s;
}

std::vector<Mat<float>> Params(const std::string& ckpt) {
  auto m = LoadModel(ckpt);
  EXPECT_TRUE(m.ok()) << m.status().ToString();
  return m.ok() ? m.value().Params() : std::vector<Mat<float>>{};
}

TEST_F(TrainTest, HogwildWorkersLoseNoUpdate) {
  const std::string dir = testing::FreshDir("train_hogwild");
  TrainOptions o = Options(dir + "/b.h5", 12000, /*workers=*/2);
  o.checkpoint_every = 4000;  // checkpoints pause and resume the workers mid-run
  TrainReport r;
  Status s = Train(o, &r);
  ASSERT_TRUE(s.ok()) << s.ToString();
  ASSERT_EQ(r.worker_steps.size(), 2u);
  EXPECT_EQ(r.steps, r.worker_steps[0] + r.worker_steps[1]);
  EXPECT_GE(r.steps, 12000);
  EXPECT_GT(r.worker_steps[0], 0);
  EXPECT_GT(r.worker_steps[1], 0);
  // Every push reached every shared tensor: per-tensor Adam steps = updates.
  for (int64_t n : r.tensor_updates) EXPECT_EQ(n, r.worker_updates[0] + r.worker_updates[1]);
  EXPECT_EQ(r.updates, r.worker_updates[0] + r.worker_updates[1]);
  EXPECT_GE(ListSnapshots(o.out).size(), 3u);
  EXPECT_TRUE(pipeline::FileExists(o.out + ".curves.csv"));
  EXPECT_TRUE(pipeline::FileExists(o.out + ".curves.png"));
  auto rows = ReadCurves(o.out + ".curves.csv");
  ASSERT_TRUE(rows.ok());
  ASSERT_FALSE(rows.value().empty());
  for (size_t i = 1; i < rows.value().size(); ++i) EXPECT_GT(rows.value()[i].step, rows.value()[i - 1].step);
  EXPECT_GT(r.peak_rss_kb, 0);
}

TEST_F(TrainTest, StrictlyZeroShotTargets) {
  const std::string dir = testing::FreshDir("train_zeroshot");
  for (const char* targets : {"known", "known+unknown"}) {
    TrainOptions o = Options("", 6000);
    o.targets = targets;
    TrainReport r;
    ASSERT_TRUE(Train(o, &r).ok());
    ASSERT_FALSE(r.kinds_trained.empty());
    bool unknown = false;
    for (int k : r.kinds_trained) {
      EXPECT_NE(k, int(data::TargetKind::kUnseen));
      if (std::string(targets) == "known") {
        EXPECT_EQ(k, int(data::TargetKind::kKnown));
      }
      unknown = unknown || k == int(data::TargetKind::kUnknown);
    }
    if (std::string(targets) == "known+unknown") {
      EXPECT_TRUE(unknown);
    }
  }
  // Training loads only training scenes, which hold no unseen class.
  auto w = LoadNavSplit(world_, 0);
  ASSERT_TRUE(w.ok());
  for (const auto& d : w.value().scenes) {
    EXPECT_EQ(d.split, 0);
    for (int t = 0; t < d.num_targets(); ++t) EXPECT_NE(d.targets[size_t(2 * t + 1)], int(data::TargetKind::kUnseen));
  }
}

// In both precisions of the LSTM's W_ih products (bf16 where the CPU has
// AVX512_BF16).
TEST_F(TrainTest, ResumeEqualsUninterruptedForOneWorker) {
  for (const std::string gemm : {"fp32", "bf16"}) {
    if (gemm == "bf16" && !models::bf16::Supported()) continue;
    SCOPED_TRACE("gemm " + gemm);
    ResumeEqualsUninterrupted(gemm);
  }
}

void TrainTest::ResumeEqualsUninterrupted(const std::string& gemm) {
  const std::string dir = testing::FreshDir("train_resume_" + gemm);
  auto opts = [&](const std::string& out, int64_t steps) {
    TrainOptions o = Options(out, steps);
    o.gemm = gemm;
    return o;
  };
  TrainReport r;
  ASSERT_TRUE(Train(opts(dir + "/a.h5", 6400), &r).ok());
  EXPECT_EQ(r.gemm, gemm);
  TrainOptions half = opts(dir + "/b.h5", 3200);
  ASSERT_TRUE(Train(half, &r).ok());
  EXPECT_EQ(r.steps, 3200);
  TrainOptions rest = opts(dir + "/b.h5", 6400);
  ASSERT_TRUE(Train(rest, &r).ok());
  EXPECT_EQ(r.start_step, 3200);
  EXPECT_EQ(r.steps, 6400);
  auto a = Params(dir + "/a.h5"), b = Params(dir + "/b.h5");
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(a[i] == b[i]) << "parameter " << i << " differs";
  // Another run's options are refused, naming both.
  TrainOptions other = opts(dir + "/b.h5", 9600);
  other.targets = "known+unknown";
  Status s = Train(other, &r);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.ToString().find("known+unknown"), std::string::npos) << s.ToString();
  // Same seed, same bytes: a second uninterrupted run equals the first.
  ASSERT_TRUE(Train(opts(dir + "/c.h5", 6400), &r).ok());
  auto c = Params(dir + "/c.h5");
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(a[i] == c[i]);
  // The checkpoint records the precision.
  auto f = pipeline::H5File::Open(dir + "/a.h5");
  ASSERT_TRUE(f.ok());
  EXPECT_EQ(f.value().GetAttrString("/", "gemm").value(), gemm);
}

// The places an episode has visited are part of a checkpoint when the
// reward pays for new ones, and a resumed run learns what the uninterrupted
// one did. Tiny episodes seldom return to a cell in the few steps after a
// checkpoint, so the weights alone would not show the places carry: the
// buffer's content below and the environment's Restore test
// (RewardShaping.NewPlaceBonusPaysForNewCellsOnly) do.
TEST_F(TrainTest, ResumeKeepsTheEpisodesPlacesForTheNewPlaceBonus) {
  const std::string dir = testing::FreshDir("train_resume_places");
  const std::string cfg = dir + "/bonus.json";
  ASSERT_TRUE(pipeline::WriteFileAtomic(cfg, "{\"new_place_bonus\": 0.05}").ok());
  auto opts = [&](const std::string& out, int64_t steps) {
    TrainOptions o = Options(out, steps);
    o.config = cfg;
    return o;
  };
  TrainReport r;
  ASSERT_TRUE(Train(opts(dir + "/a.h5", 6400), &r).ok());
  ASSERT_TRUE(Train(opts(dir + "/b.h5", 3200), &r).ok());
  {  // each environment's places from its start, padded with -1: some episode is under way beyond its start
    auto f = pipeline::H5File::Open(dir + "/b.h5");
    ASSERT_TRUE(f.ok());
    const pipeline::Json counters = pipeline::Json::parse(f.value().GetAttrString("/", "counters").value());
    auto shape = f.value().Shape<float>("/buffers/worker0/places");
    ASSERT_TRUE(shape.ok()) << shape.status().ToString();
    ASSERT_EQ(shape.value().size(), 2u);
    EXPECT_EQ(shape.value()[0], 8u) << "the tiny profile's environments";
    std::vector<float> v;
    ASSERT_TRUE(f.value().Read("/buffers/worker0/places", &v).ok());
    const size_t width = shape.value()[1];
    int longer = 0;
    for (size_t e = 0; e < 8; ++e) {
      size_t n = 0;
      while (n < width && v[e * width + n] >= 0) ++n;
      for (size_t k = n; k < width; ++k) EXPECT_EQ(v[e * width + k], -1.0f);
      const std::string env = "worker0/env" + std::to_string(e) + "/";
      if (counters[env + "done"] == 0) {
        ASSERT_GE(n, 1u) << env;
        EXPECT_EQ(v[e * width], float(counters[env + "episode1"].get<int64_t>())) << env << ": the episode's start";
        EXPECT_LE(n, size_t(counters[env + "steps"].get<int64_t>()) + 1) << env;
      } else {
        EXPECT_EQ(n, 0u) << env << ": a finished episode keeps none";
      }
      longer += n > 1;
    }
    EXPECT_GE(longer, 1);
  }
  ASSERT_TRUE(Train(opts(dir + "/b.h5", 6400), &r).ok());
  EXPECT_EQ(r.start_step, 3200);
  auto a = Params(dir + "/a.h5"), b = Params(dir + "/b.h5");
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_TRUE(a[i] == b[i]) << "parameter " << i << " differs";
  // The bonus changes the run: the same seed without it learns other weights.
  ASSERT_TRUE(Train(Options(dir + "/plain.h5", 6400), &r).ok());
  auto p = Params(dir + "/plain.h5");
  EXPECT_FALSE(pipeline::H5File::Open(dir + "/plain.h5").value().Exists("/buffers/worker0/places"))
      << "without the bonus a checkpoint is what it was";
  bool differs = false;
  for (size_t i = 0; i < a.size(); ++i) differs |= !(a[i] == p[i]);
  EXPECT_TRUE(differs);
}

// fp32 is the default; bf16 changes the arithmetic (the runs differ); a
// precision other than fp32 or bf16 is refused, naming the option.
TEST_F(TrainTest, GemmPrecisionIsARunSetting) {
  const std::string dir = testing::FreshDir("train_gemm");
  TrainReport r;
  TrainOptions bad = Options(dir + "/x.h5", 640);
  bad.gemm = "fp16";
  Status s = Train(bad, &r);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.ToString().find("gemm: expected fp32 | bf16"), std::string::npos) << s.ToString();
  EXPECT_NE(s.ToString().find("fp16"), std::string::npos) << s.ToString();
  ASSERT_TRUE(Train(Options(dir + "/default.h5", 640), &r).ok());
  EXPECT_EQ(r.gemm, "fp32");
  if (!models::bf16::Supported()) {
    TrainOptions half = Options(dir + "/half.h5", 640);
    half.gemm = "bf16";
    s = Train(half, &r);
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.ToString().find("AVX512_BF16"), std::string::npos) << s.ToString();
    return;
  }
  TrainOptions full = Options(dir + "/fp32.h5", 3200), half = Options(dir + "/bf16.h5", 3200);
  full.gemm = "fp32", half.gemm = "bf16";
  TrainReport rf, rh;
  ASSERT_TRUE(Train(full, &rf).ok());
  ASSERT_TRUE(Train(half, &rh).ok());
  auto a = Params(full.out), b = Params(half.out);
  bool differ = false;
  for (size_t i = 0; i < a.size(); ++i) differ |= !(a[i] == b[i]);
  EXPECT_TRUE(differ) << "bf16 and fp32 trained the same bytes: the bf16 path did not run";
}

TEST_F(TrainTest, BaselineOverfitsOneEpisode) {
  const std::string dir = testing::FreshDir("train_overfit");
  auto w = LoadNavSplit(world_, 0);
  ASSERT_TRUE(w.ok());
  // A known target two moves away, from a horizon-0 start (random
  // exploration finds it often enough for a short run).
  data::Episode ep;
  bool found = false;
  for (int s = 0; s < int(w.value().scenes.size()) && !found; ++s) {
    const auto& d = w.value().scenes[size_t(s)];
    for (int t = 0; t < d.num_targets() && !found; ++t) {
      if (d.targets[size_t(2 * t + 1)] != 0) continue;
      for (int st = 0; st < d.num_states() && !found; ++st) {
        const int dist = d.dist[size_t(t) * size_t(d.num_states()) + size_t(st)];
        if (d.Horizon(st) == 0 && dist == 2) {
          ep.scene = s, ep.start = st, ep.target_class = d.targets[size_t(2 * t)], ep.kind = 0;
          ep.lstar = dist + 1, ep.room_type = d.room_type, ep.max_steps = 30;
          found = true;
        }
      }
    }
  }
  ASSERT_TRUE(found);
  TrainOptions o = Options(dir + "/b.h5", 60000);
  o.episodes = {ep};
  TrainReport r;
  Status s = Train(o, &r);
  ASSERT_TRUE(s.ok()) << s.ToString();
  auto m = LoadModel(o.out);
  ASSERT_TRUE(m.ok());
  NetAgent agent(&w.value(), m.value());
  auto res = RunEpisodes(w.value().scenes, {ep}, &agent, 0);
  ASSERT_EQ(res.size(), 1u);
  EXPECT_TRUE(res[0].success) << "greedy length " << res[0].length << ", L* " << ep.lstar;
  EXPECT_LE(res[0].length, ep.lstar + 4);
  std::string curve;
  for (const auto& row : r.curve)
    curve += std::to_string(row.step) + ": SR " + std::to_string(row.success) + " len " + std::to_string(row.length) + "\n";
  EXPECT_GT(r.curve.back().success, 90.0) << curve;
}

TEST_F(TrainTest, EvaluationIsReproducible) {
  const std::string dir = testing::FreshDir("train_eval");
  TrainReport r;
  ASSERT_TRUE(Train(Options(dir + "/b.h5", 3200), &r).ok());
  for (const char* agent : {"baseline", "random"}) {
    EvalOptions e;
    e.world = world_, e.agent = agent, e.split = "val", e.seeds = 2, e.checkpoint = dir + "/b.h5";
    auto a = Evaluate(e, nullptr), b = Evaluate(e, nullptr);
    ASSERT_TRUE(a.ok()) << a.status().ToString();
    ASSERT_TRUE(b.ok());
    EXPECT_EQ(a.value().dump(), b.value().dump());
  }
  auto sel = SelectCheckpoint(world_, dir + "/b.h5", nullptr);
  ASSERT_TRUE(sel.ok()) << sel.status().ToString();
  EXPECT_FALSE(sel.value()["best"].get<std::string>().empty());
  EXPECT_EQ(sel.value()["checkpoints"].size(), ListSnapshots(dir + "/b.h5").size());
  // Snapshots evaluated in parallel, streamed or in memory: the one-thread choice, figure for figure.
  ASSERT_GE(ListSnapshots(dir + "/b.h5").size(), 2u) << "threads need snapshots to share";
  for (const char* obs : {"memory", "stream"}) {
    auto one = SelectCheckpoint(world_, dir + "/b.h5", nullptr, obs, 1),
         three = SelectCheckpoint(world_, dir + "/b.h5", nullptr, obs, 3);
    ASSERT_TRUE(one.ok() && three.ok()) << obs;
    EXPECT_EQ(one.value().dump(), three.value().dump()) << obs;
    EXPECT_EQ(one.value().dump(), sel.value().dump()) << obs;
  }
}

// Streamed observations (read per step from the HDF5 files) are the
// in-memory ones bit for bit: the same rows, the same training, the same
// evaluation; a file that disappears mid-run stops training, naming it.
TEST_F(TrainTest, StreamedObservationsEqualInMemory) {
  auto mem = LoadNavSplit(world_, 0, true, ObsStore::kMemory);
  auto str = LoadNavSplit(world_, 0, true, ObsStore::kStream);
  ASSERT_TRUE(mem.ok()) << mem.status().ToString();
  ASSERT_TRUE(str.ok()) << str.status().ToString();
  EXPECT_FALSE(mem.value().streamed);
  EXPECT_TRUE(str.value().streamed);
  EXPECT_TRUE(str.value().maps[0].size() == 0 && str.value().objects[0].feature.empty());
  EXPECT_LT(str.value().memory_bytes, mem.value().memory_bytes);
  const auto m = mem.value().shape(), n = str.value().shape();
  ASSERT_EQ(m.map_dim(), n.map_dim());
  NavReader rm(&mem.value()), rs(&str.value());
  std::vector<float> a(size_t(m.map_dim())), b(a.size()), da(size_t(m.det_input())), db(da.size());
  int rows = 0;
  for (int sc = 0; sc < int(mem.value().scenes.size()); ++sc)
    for (int st = 0; st < mem.value().scenes[size_t(sc)].num_states(); ++st) {
      ASSERT_TRUE(rm.FillMap(sc, st, a.data()).ok());
      ASSERT_TRUE(rs.FillMap(sc, st, b.data()).ok());
      ASSERT_TRUE(rm.FillDetections(sc, st, da.data()).ok());
      ASSERT_TRUE(rs.FillDetections(sc, st, db.data()).ok());
      ASSERT_EQ(0, std::memcmp(a.data(), b.data(), sizeof(float) * a.size())) << "scene " << sc << " state " << st;
      ASSERT_EQ(0, std::memcmp(da.data(), db.data(), sizeof(float) * da.size())) << "scene " << sc << " state " << st;
      rows +=
          mem.value().objects[size_t(sc)].offsets[size_t(st) + 1] - mem.value().objects[size_t(sc)].offsets[size_t(st)];
    }
  EXPECT_GT(rows, 0);  // some detections were compared

  const std::string dir = testing::FreshDir("train_stream");
  TrainReport r;
  TrainOptions om = Options(dir + "/m.h5", 3200), os = Options(dir + "/s.h5", 3200);
  om.obs = "memory", os.obs = "stream";
  ASSERT_TRUE(Train(om, &r).ok());
  ASSERT_TRUE(Train(os, &r).ok());
  auto pm = Params(om.out), ps = Params(os.out);
  ASSERT_EQ(pm.size(), ps.size());
  for (size_t i = 0; i < pm.size(); ++i) EXPECT_TRUE(pm[i] == ps[i]) << "parameter " << i << " differs";
  EvalOptions e;
  e.world = world_, e.agent = "baseline", e.split = "val", e.seeds = 1, e.checkpoint = om.out;
  e.obs = "memory";
  auto em = Evaluate(e, nullptr);
  e.obs = "stream";
  auto es = Evaluate(e, nullptr);
  ASSERT_TRUE(em.ok()) << em.status().ToString();
  ASSERT_TRUE(es.ok()) << es.status().ToString();
  EXPECT_EQ(em.value().dump(), es.value().dump());
  e.obs = "disk";
  EXPECT_NE(Evaluate(e, nullptr).status().ToString().find("'disk'"), std::string::npos);

  NavWorld gone = str.take();
  for (auto& p : gone.feature_paths) p = dir + "/moved_away.h5";
  TrainOptions o;
  o.workers = 1, o.quiet = true;
  Status s = TrainOn(gone, TinySettings(1000), o, &r);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.ToString().find("moved_away.h5"), std::string::npos) << s.ToString();
}

// With one worker a run is a function of its seed: checkpoints fall at
// multiples of their interval and every file has the same bytes.
TEST_F(TrainTest, OneWorkerRunsGiveTheSameBytes) {
  const std::string dir = testing::FreshDir("train_bytes");
  for (const char* name : {"/a.h5", "/b.h5"}) {
    TrainOptions o = Options(dir + name, 3200);
    o.checkpoint_every = 800;
    TrainReport r;
    ASSERT_TRUE(Train(o, &r).ok());
  }
  EXPECT_EQ(testing::ReadBytes(dir + "/a.h5"), testing::ReadBytes(dir + "/b.h5"));
  const auto a = ListSnapshots(dir + "/a.h5"), b = ListSnapshots(dir + "/b.h5");
  ASSERT_EQ(a.size(), 4u);
  ASSERT_EQ(b.size(), 4u);
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(LoadModel(a[i]).value().step, int64_t(800 * (i + 1)));
    EXPECT_EQ(testing::ReadBytes(a[i]), testing::ReadBytes(b[i])) << a[i];
  }
}

// The world's max_steps_train is the training episodes' limit.
TEST_F(TrainTest, TrainingHonoursTheWorldsStepLimit) {
  auto w = LoadNavSplit(world_, 0);
  ASSERT_TRUE(w.ok());
  EXPECT_EQ(w.value().max_steps_train, LoadWorld(world_).value().max_steps_train);
  NavWorld world = w.take();
  TrainOptions o;
  o.workers = 1, o.quiet = true;
  for (int limit : {7, 30}) {
    SCOPED_TRACE("max_steps_train " + std::to_string(limit));
    world.max_steps_train = limit;
    TrainReport r;
    ASSERT_TRUE(TrainOn(world, TinySettings(4000), o, &r).ok());
    ASSERT_FALSE(r.lengths.empty());
    const int longest = *std::max_element(r.lengths.begin(), r.lengths.end());
    EXPECT_EQ(longest, limit);  // an untrained policy runs some episodes out
  }
}

TEST_F(TrainTest, NonFiniteInputsStopWithStepAndModule) {
  auto w = LoadNavSplit(world_, 0);
  ASSERT_TRUE(w.ok());
  NavWorld bad = w.take();
  bad.maps[0].setConstant(std::nanf(""));
  TrainOptions o;
  o.workers = 1, o.quiet = true;
  TrainReport r;
  Status s = TrainOn(bad, TinySettings(1000), o, &r);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.ToString().find("step 0"), std::string::npos) << s.ToString();
  EXPECT_TRUE(s.ToString().find("A3C loss") != std::string::npos ||
              s.ToString().find("gradient in '") != std::string::npos)
      << s.ToString();
}

TEST_F(TrainTest, CheckpointOfAnotherPerceptionIsRefused) {
  const std::string dir = testing::FreshDir("train_refuse");
  TrainReport r;
  ASSERT_TRUE(Train(Options(dir + "/b.h5", 1600), &r).ok());
  auto m = LoadModel(dir + "/b.h5");
  ASSERT_TRUE(m.ok());
  auto w = LoadNavSplit(world_, 1);
  ASSERT_TRUE(w.ok());
  EXPECT_TRUE(CheckModelFitsWorld(m.value(), "b.h5", w.value()).ok());
  NavWorld other = w.take();
  other.detector_fingerprint = "0123";
  Status s = CheckModelFitsWorld(m.value(), "b.h5", other);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.ToString().find("0123"), std::string::npos);
  // Not a checkpoint at all.
  auto bad = LoadModel(world_ + "/world.json");
  EXPECT_FALSE(bad.ok());
  // Training into a run of other perception: refused naming both, or with
  // restart_stale moved aside whole and trained anew.
  {
    auto f = pipeline::H5File::Open(dir + "/b.h5", /*writable=*/true);
    ASSERT_TRUE(f.ok());
    ASSERT_TRUE(f.value().SetAttr("/", "detector_fingerprint", std::string("0123")).ok());
  }
  TrainOptions again = Options(dir + "/b.h5", 3200);
  s = Train(again, &r);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.ToString().find("detector 0123"), std::string::npos) << s.ToString();
  EXPECT_NE(s.ToString().find("--restart-stale"), std::string::npos) << s.ToString();
  again.restart_stale = true;
  ASSERT_TRUE(Train(again, &r).ok());
  EXPECT_EQ(r.start_step, 0);
  EXPECT_EQ(r.steps, 3200);
  const std::string aside = dir + "/b.h5.stale-0123";
  for (const char* f : {"/b.h5", "/b.h5.curves.csv", "/b.h5.snapshots"})
    EXPECT_TRUE(pipeline::FileExists(aside + f)) << aside << f;
  auto old_run = LoadModel(aside + "/b.h5");
  ASSERT_TRUE(old_run.ok());
  EXPECT_EQ(old_run.value().step, 1600);
  EXPECT_EQ(LoadModel(dir + "/b.h5").value().step, 3200);
}

// The CLI: a run killed mid-way (SIGKILL) resumes from its last checkpoint.
TEST_F(TrainTest, CliKilledRunResumes) {
  const std::string dir = testing::FreshDir("train_cli");
  const std::string bin = ZSNAV_BINARY;
  const std::string out = dir + "/b.h5";
  pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    execl(bin.c_str(), bin.c_str(), "train", "--world", world_.c_str(), "--steps", "100000000", "--out", out.c_str(),
          "--workers", "2", "--checkpoint-every", "2000", "--quiet", (char*)nullptr);
    _exit(127);
  }
  for (int i = 0; i < 600 && !pipeline::FileExists(out); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(pipeline::FileExists(out)) << "no checkpoint was written";
  auto m = LoadModel(out);
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  const int64_t at = m.value().step;
  const std::string cmd = "'" + bin + "' train --world '" + world_ + "' --steps " + std::to_string(at + 4000) +
                          " --out '" + out + "' --workers 2 --checkpoint-every 2000 > '" + dir + "/log.txt' 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << testing::ReadBytes(dir + "/log.txt");
  const std::string log = testing::ReadBytes(dir + "/log.txt");
  EXPECT_NE(log.find("resuming"), std::string::npos) << log;
  EXPECT_NE(log.find("train_steps_per_s"), std::string::npos) << log;
  auto again = LoadModel(out);
  ASSERT_TRUE(again.ok());
  EXPECT_GE(again.value().step, at + 4000);
  // Bad flags name what was expected.
  const std::string bad = "'" + bin + "' train --world '" + world_ + "' --out '" + dir + "/x.h5' --targets all > '" +
                          dir + "/bad.txt' 2>&1";
  EXPECT_NE(std::system(bad.c_str()), 0);
  EXPECT_NE(testing::ReadBytes(dir + "/bad.txt").find("known | known+unknown"), std::string::npos);
}

}  // namespace
}  // namespace zsnav::stages
