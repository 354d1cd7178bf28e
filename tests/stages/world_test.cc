// End to end on the tiny worlds: the world stages, their contracts
// (idempotent, resumable, byte-identical, atomic on bad input), strict
// zero-shot, visibility = success, and the Oracle's SR/SPL = 100.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <fstream>
#include <set>

#include "data/env/episode_sampler.h"
#include "data/store/frames.h"
#include "data/store/nav_data.h"
#include "data/world/scene.h"
#include "pipeline/artifact.h"
#include "stages/eval/evaluate.h"
#include "stages/eval/world_stats.h"
#include "stages/world/render_context.h"
#include "stages/world/world_stages.h"
#include "test_paths.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

class WorldTest : public ::testing::Test {
 protected:
  void SetUp() override { ZSNAV_SKIP_WITHOUT_OSMESA(); }
};

std::vector<std::string> ArtifactPaths(const std::string& dir, const data::WorldConfig& cfg) {
  WorldPaths p{dir};
  std::vector<std::string> out{p.config(), p.episodes()};
  for (const auto& s : data::ListScenes(cfg)) {
    out.push_back(p.scene(s.name));
    out.push_back(p.frames(s.name));
    out.push_back(p.graph(s.name));
  }
  for (const auto& s : data::ListPerceptionScenes(cfg)) {
    out.push_back(p.scene(s.name));
    out.push_back(p.frames(s.name));
  }
  return out;
}

void Copy(const std::string& from, const std::string& to) {
  std::string cmd = "rm -rf '" + to + "' && cp -r '" + from + "' '" + to + "'";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
}

double MTime(const std::string& path) {
  struct stat st;
  if (stat(path.c_str(), &st) != 0) return -1;
  return double(st.st_mtim.tv_sec) + 1e-9 * double(st.st_mtim.tv_nsec);
}

TEST_F(WorldTest, OracleScoresFullSrAndSplRandomIsLow) {
  for (const char* fam : {"thor", "robothor"}) {
    std::string dir = testing::TinyWorld(fam);
    for (const char* split : {"val", "test"}) {
      EvalOptions o;
      o.world = dir, o.agent = "oracle", o.split = split, o.seeds = 1;
      auto r = Evaluate(o, nullptr);
      ASSERT_TRUE(r.ok()) << r.status().ToString();
      int kinds_seen = 0;
      for (const auto& row : r.value()["rows"]) {
        if (row["episodes"].get<int>() == 0) continue;
        EXPECT_DOUBLE_EQ(row["sr"].get<double>(), 100.0) << fam << " " << split << " " << row.dump();
        EXPECT_DOUBLE_EQ(row["spl"].get<double>(), 100.0) << fam << " " << split << " " << row.dump();
        kinds_seen += row["bucket"] == "L>=1" && row["kind"] != "all";
      }
      EXPECT_EQ(kinds_seen, 3) << fam << " " << split << ": every kind must have episodes";
      o.agent = "random", o.seeds = 3;
      auto rr = Evaluate(o, nullptr);
      ASSERT_TRUE(rr.ok());
      for (const auto& row : rr.value()["rows"])
        if (row["kind"] == "all" && row["bucket"] == "L>=1") {
          EXPECT_LT(row["sr"].get<double>(), 20.0) << fam;
        }
    }
  }
}

TEST_F(WorldTest, StrictZeroShotNoUnseenInstanceInTrainingScenes) {
  for (const char* fam : {"thor", "robothor"}) {
    std::string dir = testing::TinyWorld(fam);
    auto cfg = LoadWorld(dir).value();
    const auto& cat = data::Catalog::Embedded();
    auto specs = data::ListScenes(cfg);
    ASSERT_FALSE(data::ListPerceptionScenes(cfg).empty()) << fam;
    for (const auto& s : data::ListPerceptionScenes(cfg)) specs.push_back(s);
    for (const auto& spec : specs) {
      auto f = pipeline::H5File::Open(WorldPaths{dir}.scene(spec.name));
      ASSERT_TRUE(f.ok());
      auto s = data::ReadScene(f.value(), "/scene", cat);
      ASSERT_TRUE(s.ok());
      for (const auto& in : s.value().instances)
        if (spec.split == 0) {
          EXPECT_NE(cat.Kind(fam, in.class_id), data::TargetKind::kUnseen) << spec.name;
        }
      // ... and no unseen pixel in any training frame.
      if (spec.split != 0) continue;
      if (spec.perception) {
        auto ff = pipeline::H5File::Open(WorldPaths{dir}.frames(spec.name));
        auto st = data::ReadFrameStats(ff.value()).take();
        for (int32_t id : st.inst_ids)
          EXPECT_NE(cat.Kind(fam, s.value().instances[size_t(id - 1)].class_id), data::TargetKind::kUnseen)
              << spec.name;
        continue;
      }
      auto g = pipeline::H5File::Open(WorldPaths{dir}.graph(spec.name));
      auto d = data::ReadNavData(g.value());
      for (int t = 0; t < d.value().num_targets(); ++t) EXPECT_NE(d.value().targets[size_t(2 * t + 1)], 2);
    }
  }
}

// Perception-only scenes: frames at perception_views seeded states of the
// scene's graph (a sorted subset, the same every time), and nothing of
// navigation (no graph, no episodes, no buffers, not a navigation scene).
TEST_F(WorldTest, PerceptionScenesAreSeededViewsOutsideNavigation) {
  std::string dir = testing::TinyWorld("thor");
  auto cfg = LoadWorld(dir).value();
  const auto per = data::ListPerceptionScenes(cfg);
  ASSERT_EQ(per.size(), size_t(4 * cfg.perception_scenes));
  for (const auto& s : data::ListScenes(cfg)) EXPECT_FALSE(s.perception) << s.name;
  auto ef = pipeline::H5File::Open(WorldPaths{dir}.episodes());
  const auto episodes = data::ReadEpisodes(ef.value()).take();
  for (const auto& spec : per) {
    data::SceneSpec parsed;
    EXPECT_FALSE(data::SceneSpecFromName(spec.name, &parsed)) << spec.name << " must not pass for an AI2-THOR scene";
    EXPECT_EQ(FindScene(cfg, spec.name).value().name, spec.name);
    EXPECT_FALSE(pipeline::FileExists(WorldPaths{dir}.graph(spec.name))) << spec.name;
    EXPECT_EQ(std::count(episodes.scenes.begin(), episodes.scenes.end(), spec.name), 0) << spec.name;
    auto scene = LoadSceneArtifact(dir, spec.name, nullptr).take();
    graph::StateGraph g = graph::StateGraph::Build(OccupancyGrid(scene, cfg));
    ASSERT_GT(g.num_states(), cfg.perception_views);
    const std::vector<int> views = RenderedStates(cfg, spec, g.num_states());
    EXPECT_EQ(views, RenderedStates(cfg, spec, g.num_states()));
    ASSERT_EQ(int(views.size()), cfg.perception_views);
    EXPECT_TRUE(std::is_sorted(views.begin(), views.end()));
    EXPECT_EQ(std::adjacent_find(views.begin(), views.end()), views.end()) << "a state drawn twice";
    auto ff = pipeline::H5File::Open(WorldPaths{dir}.frames(spec.name));
    auto st = data::ReadFrameStats(ff.value()).take();
    ASSERT_EQ(st.num_states(), cfg.perception_views);
    for (int k = 0; k < st.num_states(); ++k) {
      const graph::State& sv = g.states()[size_t(views[size_t(k)])];
      const int32_t* q = &st.states[size_t(k) * 4];
      EXPECT_EQ((std::vector<int>{q[0], q[1], q[2], q[3]}), (std::vector<int>{sv.i, sv.j, sv.rotation, sv.horizon}));
    }
    bool skipped = false;
    Status gs = RunGraphStage(dir, cfg, spec, {}, &skipped);
    ASSERT_FALSE(gs.ok());
    EXPECT_NE(gs.message().find("perception-only training scene"), std::string::npos) << gs.message();
  }
  // A navigation scene draws no views: all of its states are rendered.
  const auto nav = data::ListScenes(cfg)[0];
  EXPECT_EQ(RenderedStates(cfg, nav, 77).size(), 77u);
}

TEST_F(WorldTest, SuccessStatesAreExactlyTheStatesWhereTheTargetIsVisible) {
  std::string dir = testing::TinyWorld("thor");
  auto cfg = LoadWorld(dir).value();
  for (const auto& spec : data::ListScenes(cfg)) {
    auto g = pipeline::H5File::Open(WorldPaths{dir}.graph(spec.name));
    auto fr = pipeline::H5File::Open(WorldPaths{dir}.frames(spec.name));
    auto d = data::ReadNavData(g.value()).take();
    auto st = data::ReadFrameStats(fr.value()).take();
    const int S = d.num_states();
    for (int t = 0; t < d.num_targets(); ++t) {
      const int cls = d.targets[size_t(2 * t)];
      for (int s = 0; s < S; ++s) {
        bool visible = false;  // recomputed from the frames' pixel statistics
        for (int k = st.inst_offsets[size_t(s)]; k < st.inst_offsets[size_t(s) + 1]; ++k)
          visible |= d.instance_class[size_t(st.inst_ids[size_t(k)])] == cls &&
                     st.inst_pixels[size_t(k)] >= cfg.min_visible_pixels &&
                     st.inst_min_dist[size_t(k)] <= cfg.visibility_distance;
        EXPECT_EQ(d.dist[size_t(t) * S + s] == 0, visible) << spec.name << " state " << s;
        EXPECT_EQ(d.optimal_action[size_t(t) * S + s] == 5, visible);
      }
    }
  }
  // Episodes: start not already a success state, L* counts the Done.
  auto ef = pipeline::H5File::Open(WorldPaths{dir}.episodes());
  auto eps = data::ReadEpisodes(ef.value()).take();
  EXPECT_EQ(eps.val.size(), size_t(4 * cfg.episodes_per_room_type));
  for (const auto& e : eps.test) {
    EXPECT_GE(e.lstar, 2);
    EXPECT_EQ(e.max_steps, e.room_type == 1 ? cfg.max_steps_eval_large : cfg.max_steps_eval);
  }
}

TEST_F(WorldTest, RunningAgainIsUpToDateAndChangesNothing) {
  std::string dir = testing::TinyWorld("thor");
  auto cfg = LoadWorld(dir).value();
  std::vector<double> before;
  for (const auto& p : ArtifactPaths(dir, cfg)) before.push_back(MTime(p));
  ASSERT_TRUE(RunWorld(dir, cfg, false, 2).ok());
  std::vector<double> after;
  for (const auto& p : ArtifactPaths(dir, cfg)) after.push_back(MTime(p));
  EXPECT_EQ(before, after);
  bool skipped = false;
  ASSERT_TRUE(RunRenderStage(dir, cfg, data::ListScenes(cfg)[0], {}, &skipped).ok());
  EXPECT_TRUE(skipped);
}

TEST_F(WorldTest, SameSeedSameBytesOtherSeedOtherScenes) {
  std::string a = testing::TinyWorld("thor", 1);
  std::string b = testing::FreshDir("world_same_seed");
  auto cfg = testing::TinyConfig("thor", 1);
  ASSERT_TRUE(RunWorld(b, cfg, false, 1).ok());  // one thread this time
  auto pa = ArtifactPaths(a, cfg), pb = ArtifactPaths(b, cfg);
  for (size_t i = 0; i < pa.size(); ++i)
    EXPECT_TRUE(testing::ReadBytes(pa[i]) == testing::ReadBytes(pb[i])) << pa[i] << " differs from " << pb[i];
  std::string c = testing::TinyWorld("thor", 2);
  auto pc = ArtifactPaths(c, testing::TinyConfig("thor", 2));
  int differ = 0;
  for (size_t i = 0; i < pa.size(); ++i) differ += testing::ReadBytes(pa[i]) != testing::ReadBytes(pc[i]);
  EXPECT_GT(differ, int(pa.size()) / 2);
}

TEST_F(WorldTest, ResumeAfterKillEqualsAFullRun) {
  std::string full = testing::TinyWorld("thor");
  auto cfg = LoadWorld(full).value();
  std::string dir = testing::FreshDir("world_resume");
  Copy(full, dir);
  WorldPaths p{dir};
  auto specs = data::ListScenes(cfg);
  // A run killed mid-way: later scenes missing, one render half-written.
  for (size_t i = specs.size() / 2; i < specs.size(); ++i) {
    std::remove(p.frames(specs[i].name).c_str());
    std::remove(p.graph(specs[i].name).c_str());
    if (i % 2) std::remove(p.scene(specs[i].name).c_str());
  }
  std::remove(p.episodes().c_str());
  std::string half = testing::ReadBytes(WorldPaths{full}.frames(specs.back().name));
  { std::ofstream(p.frames(specs.back().name) + ".partial", std::ios::binary) << half.substr(0, half.size() / 2); }
  ASSERT_TRUE(RunWorld(dir, cfg, false, 2).ok());
  auto pa = ArtifactPaths(full, cfg), pb = ArtifactPaths(dir, cfg);
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(testing::ReadBytes(pa[i]) == testing::ReadBytes(pb[i])) << pb[i];
  EXPECT_FALSE(pipeline::FileExists(p.frames(specs.back().name) + ".partial"));
}

TEST_F(WorldTest, CorruptOrMissingInputsGiveDataErrorsAndNoOutput) {
  std::string full = testing::TinyWorld("thor");
  auto cfg = LoadWorld(full).value();
  std::string dir = testing::FreshDir("world_corrupt");
  Copy(full, dir);
  WorldPaths p{dir};
  auto spec = data::ListScenes(cfg)[0];
  // A scene artifact of another schema version.
  {
    auto f = pipeline::H5File::Open(p.scene(spec.name), true);
    ASSERT_TRUE(f.ok());
    ASSERT_TRUE(f.value().SetAttr("/", "zsnav_schema_version", int64_t{99}).ok());
  }
  std::remove(p.frames(spec.name).c_str());
  bool skipped = false;
  Status s = RunRenderStage(dir, cfg, spec, {}, &skipped);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.code(), Status::Code::kDataError);
  EXPECT_NE(s.message().find(p.scene(spec.name) + ": zsnav_schema_version: expected 1, got 99"), std::string::npos)
      << s.message();
  EXPECT_FALSE(pipeline::FileExists(p.frames(spec.name)));
  EXPECT_FALSE(pipeline::FileExists(p.frames(spec.name) + ".partial"));
  // A truncated graph artifact: evaluation names it.
  auto eps_scene = data::ListScenes(cfg).back();
  std::string bytes = testing::ReadBytes(p.graph(eps_scene.name));
  { std::ofstream(p.graph(eps_scene.name), std::ios::binary) << bytes.substr(0, 200); }
  EvalOptions o;
  o.world = dir, o.agent = "oracle";
  auto r = Evaluate(o, nullptr);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find(p.graph(eps_scene.name)), std::string::npos) << r.status().message();
  // A missing artifact.
  std::remove(p.graph(eps_scene.name).c_str());
  r = Evaluate(o, nullptr);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), Status::Code::kNotFound);
  // Not a world at all.
  o.world = testing::FreshDir("world_not_a_world");
  r = Evaluate(o, nullptr);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("world.json: missing"), std::string::npos);
}

TEST_F(WorldTest, WorldJsonIsCheckedStrictly) {
  std::string dir = testing::FreshDir("world_json");
  auto cfg = testing::TinyConfig();
  ASSERT_TRUE(InitWorld(dir, cfg, false).ok());
  ASSERT_TRUE(InitWorld(dir, cfg, false).ok());  // same settings: fine
  auto other = cfg;
  other.seed = 77;
  Status s = InitWorld(dir, other, false);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("--force"), std::string::npos);
  EXPECT_NE(s.message().find("(seed: " + std::to_string(cfg.seed) + " in the world, 77 now)"), std::string::npos)
      << s.message();
  ASSERT_TRUE(InitWorld(dir, other, true).ok());
  { std::ofstream(dir + "/world.json") << R"({"family": "thor", "profile": "tiny", "seeds": 3})"; }
  auto c = LoadWorld(dir);
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.status().message().find("world.json: unknown key 'seeds'"), std::string::npos) << c.status().message();
  { std::ofstream(dir + "/world.json") << R"({"family": "thor", "profile": "tiny", "grid": "0.25"})"; }
  c = LoadWorld(dir);
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.status().message().find("field 'grid': expected a number, got string"), std::string::npos);
}

TEST_F(WorldTest, TrainingEpisodesComeFromAllowedKindsAndAreSeeded) {
  std::string dir = testing::TinyWorld("thor");
  auto cfg = LoadWorld(dir).value();
  std::vector<data::NavData> train;
  for (const auto& spec : data::ListScenes(cfg)) {
    if (spec.split != 0) continue;
    auto f = pipeline::H5File::Open(WorldPaths{dir}.graph(spec.name));
    train.push_back(data::ReadNavData(f.value()).take());
  }
  data::TrainingEpisodeSampler known(&train, {0}, cfg.max_steps_train, 5), both(&train, {0, 1}, 30, 5),
      again(&train, {0, 1}, 30, 5);
  ASSERT_TRUE(known.ok());
  std::set<int> kinds, types;
  for (int i = 0; i < 200; ++i) {
    data::Episode e = known.Next();
    EXPECT_EQ(e.kind, 0);
    EXPECT_EQ(e.max_steps, 30);
    EXPECT_EQ(train[size_t(e.scene)].Horizon(e.start), 0);
    EXPECT_GE(e.lstar, 1);
    types.insert(e.room_type);
    data::Episode b = both.Next(), c = again.Next();
    EXPECT_EQ(b.start, c.start);
    EXPECT_EQ(b.target_class, c.target_class);
    kinds.insert(b.kind);
  }
  EXPECT_EQ(types.size(), 4u);  // the room types take turns
  EXPECT_EQ(kinds, (std::set<int>{0, 1}));
}

TEST_F(WorldTest, StatsDescribeSplitsAndSrByLstarAndScene) {
  std::string dir = testing::TinyWorld("robothor");
  const std::string eval = testing::FreshDir("stats") + "/oracle.json";
  EvalOptions o;
  o.world = dir, o.agent = "oracle", o.split = "test", o.seeds = 1, o.out = eval;
  ASSERT_TRUE(Evaluate(o, nullptr).ok());
  StatsOptions so;
  so.world = dir, so.evals = {eval}, so.draws = 300;
  std::string md;
  auto st = WorldStats(so, &md);
  ASSERT_TRUE(st.ok()) << st.status().ToString();
  const auto cfg = LoadWorld(dir).value();
  const pipeline::Json& j = st.value();
  ASSERT_EQ(j["splits"].size(), 3u);
  EXPECT_EQ(j["splits"][0]["scenes"], cfg.train_scenes);
  EXPECT_EQ(j["splits"][2]["scenes"], cfg.test_scenes);
  EXPECT_DOUBLE_EQ(j["splits"][0]["targets"][2].get<double>(), 0.0);  // no unseen class in training
  EXPECT_GT(j["splits"][2]["rooms"].get<double>(), 1.0);               // apartments
  EXPECT_DOUBLE_EQ(j["training_starts"]["within_limit"]["over_limit_pct"].get<double>(), 0.0);
  int episodes = 0;
  for (const auto& b : j["evals"][0]["by_lstar"]) {
    EXPECT_DOUBLE_EQ(b["sr"].get<double>(), 100.0) << b.dump();
    episodes += b["episodes"].get<int>();
  }
  int by_scene = 0;
  for (const auto& s : j["evals"][0]["by_scene"]) {
    EXPECT_DOUBLE_EQ(s["sr"].get<double>(), 100.0) << s.dump();
    EXPECT_GT(s["reachable_m2"].get<double>(), 0.0);
    by_scene += s["episodes"].get<int>();
  }
  EXPECT_EQ(episodes, by_scene);
  EXPECT_GT(episodes, 0);
  EXPECT_NE(md.find("| test | " + std::to_string(cfg.test_scenes) + " |"), std::string::npos) << md;
  // An evaluation without scenes (an older file) is refused by field.
  { std::ofstream(eval) << R"({"episode_results": {"kind": [0], "success": [[1]]}})"; }
  auto bad = WorldStats(so, nullptr);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("episode_results.scene"), std::string::npos) << bad.status().message();
}

TEST_F(WorldTest, SamplerRuleBoundsStartsAndScenes) {
  std::string dir = testing::TinyWorld("robothor");
  auto cfg = LoadWorld(dir).value();
  std::vector<data::NavData> train;
  for (const auto& spec : data::ListScenes(cfg))
    if (spec.split == 0) {
      auto f = pipeline::H5File::Open(WorldPaths{dir}.graph(spec.name));
      train.push_back(data::ReadNavData(f.value()).take());
    }
  ASSERT_GE(train.size(), 2u);
  data::TrainingEpisodeSampler any(&train, {0}, 30, 7), near(&train, {0}, 6, 7, data::SamplerRule{1, 6, 0}),
      first(&train, {0}, 30, 7, data::SamplerRule{1, 0, 1});
  ASSERT_TRUE(near.ok());
  int far = 0;
  std::set<int> scenes_any, scenes_first;
  for (int i = 0; i < 400; ++i) {
    data::Episode a = any.Next(), n = near.Next(), f = first.Next();
    far += a.lstar > 6;
    EXPECT_LE(n.lstar, 6);  // every "within_limit" episode can succeed in its 6 steps
    EXPECT_EQ(n.max_steps, 6);
    scenes_any.insert(a.scene), scenes_first.insert(f.scene);
  }
  EXPECT_GT(far, 0);  // the default rule draws starts beyond 6 steps in these apartments
  EXPECT_EQ(scenes_first, std::set<int>{0});
  EXPECT_EQ(scenes_any.size(), train.size());
}

// Runs the zsnav binary; returns its exit code, stderr in *err.
int RunZsnav(const std::string& args, std::string* err) {
  std::string cmd = std::string(ZSNAV_BINARY) + " " + args + " 2>" + ZSNAV_TEST_TMP + "/stderr.txt >/dev/null";
  int rc = std::system(cmd.c_str());
  *err = testing::ReadBytes(std::string(ZSNAV_TEST_TMP) + "/stderr.txt");
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

TEST_F(WorldTest, CliBadInputIsOneLineAndExitCodeTwo) {
  std::string dir = testing::FreshDir("cli_bad");
  std::string err;
  EXPECT_EQ(RunZsnav("evaluate --world " + dir + " --agent oracle", &err), 2);
  EXPECT_NE(err.find("world.json: missing"), std::string::npos) << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  { std::ofstream(dir + "/over.json") << R"({"image_width": 64, "colour": 1})"; }
  EXPECT_EQ(RunZsnav("world --profile tiny --out " + dir + "/w --config " + dir + "/over.json", &err), 2);
  EXPECT_NE(err.find("over.json: unknown key 'colour'"), std::string::npos) << err;
  EXPECT_FALSE(pipeline::FileExists(dir + "/w/world.json"));
  EXPECT_EQ(RunZsnav("world --profile huge --out " + dir + "/w", &err), 2);
  EXPECT_NE(err.find("profile: expected tiny|default|paper, got 'huge'"), std::string::npos) << err;
  EXPECT_EQ(RunZsnav("frobnicate", &err), 1);
}

// The generated makefile: a second `make` changes nothing, and an artifact
// of an older schema is rebuilt although its file time is newer than its
// inputs' (the stages decide, not make's timestamps).
TEST_F(WorldTest, WorldMakefileRebuildsStaleSchemasAndOtherwiseNothing) {
  std::string full = testing::TinyWorld("thor");
  auto cfg = LoadWorld(full).value();
  std::string dir = testing::FreshDir("world_make");
  Copy(full, dir + "/w");
  std::string err;
  ASSERT_EQ(RunZsnav("plan --family thor --profile tiny --seed 1 --out " + dir + "/w", &err), 0) << err;
  const std::string make = "make --no-print-directory -s -j2 -f " + dir + "/w/world.mk all >/dev/null 2>&1";
  ASSERT_EQ(std::system(make.c_str()), 0);
  auto paths = ArtifactPaths(dir + "/w", cfg);
  std::vector<std::string> bytes;
  for (const auto& p : paths) bytes.push_back(testing::ReadBytes(p));
  std::vector<double> times;
  for (const auto& p : paths) times.push_back(MTime(p));
  ASSERT_EQ(std::system(make.c_str()), 0);
  for (size_t i = 0; i < paths.size(); ++i) EXPECT_EQ(MTime(paths[i]), times[i]) << paths[i];
  // Age one frames artifact's schema: make reruns render (and what follows).
  const std::string frames = WorldPaths{dir + "/w"}.frames(data::ListScenes(cfg)[0].name);
  {
    auto f = pipeline::H5File::Open(frames, true);
    ASSERT_TRUE(f.value().SetAttr("/", "zsnav_schema_version", int64_t{1}).ok());
  }
  ASSERT_EQ(std::system(make.c_str()), 0);
  EXPECT_TRUE(pipeline::CheckArtifact(frames, "render", kFramesSchema).ok());
  for (size_t i = 0; i < paths.size(); ++i) EXPECT_TRUE(testing::ReadBytes(paths[i]) == bytes[i]) << paths[i];
}

// A real kill: SIGKILL a `zsnav world` run part-way, run it again, and get
// the bytes of an uninterrupted run.
TEST_F(WorldTest, KilledWorldRunResumesToTheSameBytes) {
  std::string full = testing::TinyWorld("thor");
  auto cfg = LoadWorld(full).value();
  std::string dir = testing::FreshDir("world_killed");
  const std::string args = "world --family thor --profile tiny --seed 1 --threads 2 --out " + dir + "/w";
  for (int delay_ms : {150, 400}) {
    pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      std::string cmd = std::string(ZSNAV_BINARY) + " " + args + " 2>/dev/null";
      execl("/bin/sh", "sh", "-c", ("exec " + cmd).c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    usleep(static_cast<useconds_t>(delay_ms * 1000));
    kill(pid, SIGKILL);
    int status = 0;
    waitpid(pid, &status, 0);
  }
  std::string err;
  ASSERT_EQ(RunZsnav(args, &err), 0) << err;
  auto pa = ArtifactPaths(full, cfg), pb = ArtifactPaths(dir + "/w", cfg);
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(testing::ReadBytes(pa[i]) == testing::ReadBytes(pb[i])) << pb[i];
}

}  // namespace
}  // namespace zsnav::stages
