#include <algorithm>
#include <cmath>
#include <map>

#include "data/render/renderer.h"
#include "data/store/frames.h"
#include "data/world/scene.h"
#include "pipeline/artifact.h"
#include "pipeline/rng.h"
#include "stages/world/render_context.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

using pipeline::Dims;

StatusOr<data::Scene> LoadSceneArtifact(const std::string& dir, const std::string& name, std::string* fingerprint) {
  WorldPaths paths{dir};
  auto info = pipeline::CheckArtifact(paths.scene(name), "scenes", kScenesSchema);
  if (!info.ok()) return info.status();
  if (fingerprint) *fingerprint = info.value().fingerprint;
  auto f = pipeline::H5File::Open(paths.scene(name));
  if (!f.ok()) return f.status();
  return data::ReadScene(f.value(), "/scene", data::Catalog::Embedded());
}

// Renderers are per thread; the world runner keeps one per worker thread.
data::Renderer* ThreadRenderer(const data::WorldConfig& cfg, Status* status) {
  thread_local std::unique_ptr<data::Renderer> renderer;
  thread_local std::string key;
  data::RenderOptions ro;
  ro.width = cfg.image_width, ro.height = cfg.image_height, ro.fov_deg = cfg.fov_deg;
  ro.camera_height = cfg.camera_height;
  ro.max_batch = kRenderBatch;
  std::string k = RenderConfigJson(cfg);
  if (!renderer || key != k) {
    renderer.reset();
    auto r = data::Renderer::Create(ro);
    if (!r.ok()) {
      *status = r.status();
      return nullptr;
    }
    renderer = std::move(r.value());
    key = k;
  }
  return renderer.get();
}

void AccumulateInstanceStats(const data::Frame& fr, const std::vector<float>& ray_factor, data::FrameStats* st) {
  struct Acc {
    int pixels = 0;
    float min_dist = 1e30f;
    int x1 = 1 << 30, y1 = 1 << 30, x2 = -1, y2 = -1;
  };
  std::map<int, Acc> seen;  // by instance id, ascending
  for (int y = 0; y < fr.height; ++y)
    for (int x = 0; x < fr.width; ++x) {
      const size_t p = size_t(y * fr.width + x);
      int id = fr.instance[p];
      if (id == 0) continue;
      Acc& a = seen[id];
      ++a.pixels;
      a.min_dist = std::min(a.min_dist, fr.depth[p] * ray_factor[p]);
      a.x1 = std::min(a.x1, x), a.y1 = std::min(a.y1, y), a.x2 = std::max(a.x2, x), a.y2 = std::max(a.y2, y);
    }
  for (const auto& [id, a] : seen) {
    st->inst_ids.push_back(id);
    st->inst_pixels.push_back(a.pixels);
    st->inst_min_dist.push_back(a.min_dist);
    st->inst_bbox.insert(st->inst_bbox.end(), {a.x1, a.y1, a.x2, a.y2});
  }
  st->inst_offsets.push_back(static_cast<int32_t>(st->inst_ids.size()));
}

std::vector<float> RayFactors(const data::WorldConfig& cfg) {
  const int W = cfg.image_width, H = cfg.image_height;
  const double t = std::tan(cfg.fov_deg * M_PI / 360.0), aspect = double(W) / H;
  std::vector<float> f(size_t(W * H));
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      double u = ((x + 0.5) / W * 2 - 1) * t * aspect, v = ((y + 0.5) / H * 2 - 1) * t;
      f[size_t(y * W + x)] = static_cast<float>(std::sqrt(1 + u * u + v * v));
    }
  return f;
}

std::vector<int> RenderedStates(const data::WorldConfig& cfg, const data::SceneSpec& spec, int num_states) {
  std::vector<int> all(static_cast<size_t>(num_states));
  for (int s = 0; s < num_states; ++s) all[size_t(s)] = s;
  if (!spec.perception || cfg.perception_views >= num_states) return all;
  // A partial Fisher-Yates shuffle, then the graph's order.
  pipeline::Rng rng(pipeline::SplitSeed(spec.seed, "perception-views", 0));
  for (int i = 0; i < cfg.perception_views; ++i)
    std::swap(all[size_t(i)], all[size_t(i) + rng.Below(uint64_t(num_states - i))]);
  all.resize(size_t(cfg.perception_views));
  std::sort(all.begin(), all.end());
  return all;
}

Status RunRenderStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                      const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefuseImported(cfg, "render"));
  WorldPaths paths{dir};
  std::string scene_fp;
  auto scene = LoadSceneArtifact(dir, spec.name, &scene_fp);
  if (!scene.ok()) return scene.status();
  pipeline::Provenance p;
  p.stage = "render";
  p.schema_version = kFramesSchema;
  p.config_json = RenderConfigJson(cfg);
  p.inputs["scene"] = scene_fp;
  if (spec.perception) p.inputs["views"] = std::to_string(cfg.perception_views);
  const std::string out = paths.frames(spec.name);
  *skipped = !opt.force && pipeline::IsUpToDate(out, p);
  if (*skipped) return Status::Ok();

  Status st;
  data::Renderer* r = ThreadRenderer(cfg, &st);
  if (!r) return st;
  ZSNAV_RETURN_IF_ERROR(r->LoadScene(scene.value(), data::Catalog::Embedded()));
  graph::StateGraph g = graph::StateGraph::Build(OccupancyGrid(scene.value(), cfg));
  const std::vector<int> rendered = RenderedStates(cfg, spec, g.num_states());
  const int S = int(rendered.size()), W = cfg.image_width, H = cfg.image_height;
  if (S == 0) return Status::DataError(paths.scene(spec.name) + ": no reachable position for the agent");

  pipeline::ArtifactWriter w;
  ZSNAV_RETURN_IF_ERROR(w.Open(out, p));
  pipeline::H5File& f = w.file();
  pipeline::DatasetOptions o;
  o.gzip_level = cfg.gzip_level;
  o.shuffle = cfg.gzip_level > 0;
  const hsize_t hs = static_cast<hsize_t>(S), hh = static_cast<hsize_t>(H), hw = static_cast<hsize_t>(W);
  o.chunk = {1, hh, hw, 3};
  ZSNAV_RETURN_IF_ERROR(f.Create<uint8_t>("/rgb", Dims{hs, hh, hw, 3}, o));
  o.chunk = {1, hh, hw};
  ZSNAV_RETURN_IF_ERROR(f.Create<uint16_t>("/depth", Dims{hs, hh, hw}, o));
  ZSNAV_RETURN_IF_ERROR(f.Create<uint16_t>("/instance", Dims{hs, hh, hw}, o));
  ZSNAV_RETURN_IF_ERROR(f.SetAttr("/depth", "units", std::string("millimetres, planar (camera z); 0 = none")));
  ZSNAV_RETURN_IF_ERROR(f.SetAttr("/", "gl_renderer", r->gl_renderer()));

  data::FrameStats stats;
  const auto& grid = g.grid();
  stats.grid[0] = grid.nx, stats.grid[1] = grid.nz, stats.grid[2] = grid.x0, stats.grid[3] = grid.z0;
  stats.grid[4] = grid.step;
  const std::vector<float> ray = RayFactors(cfg);
  // Frames go out in blocks to bound memory (the paper profile's scenes
  // hold several thousand 300x300 frames).
  const int batch = r->options().max_batch, kBlock = 2 * batch;
  std::vector<uint8_t> rgb;
  std::vector<uint16_t> depth, inst;
  std::vector<data::Frame> frames(static_cast<size_t>(kBlock));
  std::vector<data::CameraPose> poses;
  for (int s0 = 0; s0 < S; s0 += kBlock) {
    const int n = std::min(kBlock, S - s0);
    rgb.resize(size_t(n) * H * W * 3);
    depth.resize(size_t(n) * H * W);
    inst.resize(size_t(n) * H * W);
    poses.clear();
    for (int k = 0; k < n; ++k) {
      const graph::State& sv = g.states()[size_t(rendered[size_t(s0 + k)])];
      poses.push_back(
          {static_cast<float>(g.X(sv)), static_cast<float>(g.Z(sv)), sv.rotation * 45, graph::kHorizonDeg[sv.horizon]});
      stats.states.insert(stats.states.end(), {sv.i, sv.j, sv.rotation, sv.horizon});
    }
    for (int k0 = 0; k0 < n; k0 += batch)
      r->RenderBatch(&poses[size_t(k0)], std::min(batch, n - k0), &frames[size_t(k0)]);
    for (int k = 0; k < n; ++k) {
      const data::Frame& fr = frames[size_t(k)];
      std::copy(fr.rgb.begin(), fr.rgb.end(), rgb.begin() + long(k) * H * W * 3);
      std::copy(fr.instance.begin(), fr.instance.end(), inst.begin() + long(k) * H * W);
      for (size_t q = 0; q < fr.depth.size(); ++q)
        depth[size_t(k) * H * W + q] = static_cast<uint16_t>(std::min(65535.f, std::round(fr.depth[q] * 1000.f)));
      AccumulateInstanceStats(fr, ray, &stats);
    }
    const hsize_t hn = static_cast<hsize_t>(n), h0 = static_cast<hsize_t>(s0);
    ZSNAV_RETURN_IF_ERROR(f.WriteBlock("/rgb", h0, Dims{hn, hh, hw, 3}, rgb.data()));
    ZSNAV_RETURN_IF_ERROR(f.WriteBlock("/depth", h0, Dims{hn, hh, hw}, depth.data()));
    ZSNAV_RETURN_IF_ERROR(f.WriteBlock("/instance", h0, Dims{hn, hh, hw}, inst.data()));
    if (opt.progress) opt.progress->Update(s0 + n, S);
  }
  ZSNAV_RETURN_IF_ERROR(data::WriteFrameStats(&f, stats));
  return w.Commit();
}

}  // namespace zsnav::stages
