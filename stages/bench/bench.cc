#include "stages/bench/bench.h"

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <thread>

#include "data/env/offline_env.h"
#include "data/render/renderer.h"
#include "data/world/scene.h"
#include "pipeline/rng.h"
#include "stages/bench/timing.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

namespace {

// One paper-profile scene of the family: thor's first test kitchen
// (FloorPlan26), robothor's first test apartment.
data::Scene BenchScene(const data::WorldConfig& cfg) {
  data::SceneSpec spec;
  for (const auto& s : data::ListScenes(cfg))
    if (s.split == 2 && s.room_type <= 0) {
      spec = s;
      break;
    }
  return data::GenerateScene(cfg, data::Catalog::Embedded(), spec, nullptr);
}
}  // namespace

pipeline::Status BenchRender(const std::string& family, int size, int threads, int max_frames, int batch) {
  auto c = data::WorldConfig::ForProfile(family, "paper");
  if (!c.ok()) return c.status();
  data::WorldConfig cfg = c.value();
  cfg.image_width = cfg.image_height = size;
  data::Scene scene = BenchScene(cfg);
  graph::StateGraph g = graph::StateGraph::Build(OccupancyGrid(scene, cfg));
  const int S = std::min(g.num_states(), max_frames);
  std::vector<pipeline::Status> status(static_cast<size_t>(threads));
  std::vector<int> tris(static_cast<size_t>(threads), 0);
  std::vector<std::string> gl(static_cast<size_t>(threads));
  std::vector<double> t_start(static_cast<size_t>(threads)), t_end(static_cast<size_t>(threads));
  auto work = [&](int t) {
    data::RenderOptions ro;
    ro.width = ro.height = size;
    ro.fov_deg = cfg.fov_deg;
    ro.camera_height = cfg.camera_height;
    ro.max_batch = batch;
    auto r = data::Renderer::Create(ro);
    if (!r.ok()) {
      status[size_t(t)] = r.status();
      return;
    }
    status[size_t(t)] = r.value()->LoadScene(scene, data::Catalog::Embedded());
    tris[size_t(t)] = r.value()->triangles();
    gl[size_t(t)] = r.value()->gl_renderer();
    data::Frame fr;
    r.value()->Render({0, 0, 0, 0}, &fr);  // warm-up (shader JIT)
    t_start[size_t(t)] = NowSeconds();
    // This thread's share of the states, rendered in batches.
    std::vector<data::CameraPose> poses;
    for (int s = t; s < S; s += threads) {
      const graph::State& st = g.states()[size_t(s)];
      poses.push_back({float(g.X(st)), float(g.Z(st)), st.rotation * 45, graph::kHorizonDeg[st.horizon]});
    }
    const int b = r.value()->options().max_batch;
    std::vector<data::Frame> frames(static_cast<size_t>(b));
    for (size_t k = 0; k < poses.size(); k += size_t(b))
      r.value()->RenderBatch(&poses[k], static_cast<int>(std::min(poses.size() - k, size_t(b))), frames.data());
    t_end[size_t(t)] = NowSeconds();
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) pool.emplace_back(work, t);
  for (auto& th : pool) th.join();
  for (const auto& s : status) ZSNAV_RETURN_IF_ERROR(s);
  double t0 = t_start[0], t1 = t_end[0];
  for (int t = 1; t < threads; ++t) t0 = std::min(t0, t_start[size_t(t)]), t1 = std::max(t1, t_end[size_t(t)]);
  std::printf("scene: %s (%s, %zu instances, %d triangles)\n", scene.name.c_str(), family.c_str(),
              scene.instances.size(), tris[0]);
  std::printf("gl_renderer: %s\n", gl[0].c_str());
  std::printf("frames: %d at %dx%d, contexts: %d, batch: %d, LP_NUM_THREADS=%s, seconds: %.3f\n", S, size, size,
              threads, batch, std::getenv("LP_NUM_THREADS") ? std::getenv("LP_NUM_THREADS") : "unset", t1 - t0);
  std::printf("render_fps: %.1f\n", S / (t1 - t0));
  return pipeline::Status::Ok();
}

data::NavData BenchNavScene() {
  auto c = data::WorldConfig::ForProfile("thor", "paper");
  data::WorldConfig cfg = c.value();
  data::Scene scene = BenchScene(cfg);
  graph::StateGraph g = graph::StateGraph::Build(OccupancyGrid(scene, cfg));
  // A target whose success states are one cell's 16 states.
  data::NavData d;
  d.scene = scene.name;
  d.room_type = 0;
  for (const auto& st : g.states()) d.states.insert(d.states.end(), {st.i, st.j, st.rotation, st.horizon});
  for (const auto& n : g.next_table()) d.next.insert(d.next.end(), n.begin(), n.end());
  std::vector<int> goals;
  for (int s = 0; s < 16; ++s) goals.push_back(s);
  auto dist = g.DistancesTo(goals);
  d.targets = {data::Catalog::Embedded().Targets("thor", data::TargetKind::kKnown)[0], 0};
  d.dist = dist;
  d.optimal_action = g.OptimalActions(dist);
  return d;
}

pipeline::Status BenchEnv(int64_t steps) {
  data::NavData d = BenchNavScene();
  std::vector<data::NavData> scenes{d};
  data::OfflineEnv env(&scenes);
  pipeline::Rng rng(7);
  data::Episode ep;
  ep.target_class = d.targets[0];
  ep.max_steps = 100;
  // Actions drawn beforehand so the loop times the environment alone.
  std::vector<uint8_t> actions(1 << 16);
  for (auto& a : actions) a = static_cast<uint8_t>(rng.Below(6));
  int64_t done_eps = 0, successes = 0;
  double t0 = NowSeconds();
  env.Reset(ep);
  for (int64_t i = 0; i < steps; ++i) {
    data::StepResult r = env.Step(actions[size_t(i) & 0xffff]);
    if (r.done) {
      ++done_eps;
      successes += r.success;
      ep.start = static_cast<int32_t>(actions[size_t(i * 7) & 0xffff]) * 16 % d.num_states();
      env.Reset(ep);
    }
  }
  double t1 = NowSeconds();
  std::printf("scene: %s, states: %d, steps: %lld, episodes: %lld, successes: %lld, seconds: %.3f\n",
              d.scene.c_str(), d.num_states(), (long long)steps, (long long)done_eps, (long long)successes, t1 - t0);
  std::printf("env_steps_per_s: %.0f\n", steps / (t1 - t0));
  return pipeline::Status::Ok();
}

}  // namespace zsnav::stages
