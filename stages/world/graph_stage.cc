#include <cmath>
#include <cstdio>
#include <set>

#include "data/store/frames.h"
#include "data/store/nav_data.h"
#include "data/world/scene.h"
#include "pipeline/artifact.h"
#include "stages/world/render_context.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

std::string ObjectId(const std::string& type, double x, double y, double z) {
  // AI2-THOR's objectId: Type|+xx.xx|+yy.yy|+zz.zz (signed, zero-padded).
  auto c = [](double v) {
    double r = std::round(v * 100.0) / 100.0;
    if (r == 0) r = 0.0;  // no "-00.00"
    char b[16];
    std::snprintf(b, sizeof(b), "%+06.2f", r);
    return std::string(b);
  };
  return type + "|" + c(x) + "|" + c(y) + "|" + c(z);
}

Status RunGraphStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                     const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefuseImported(cfg, "graph"));
  ZSNAV_RETURN_IF_ERROR(RefusePerceptionOnly(spec, "graph"));
  WorldPaths paths{dir};
  const data::Catalog& cat = data::Catalog::Embedded();
  std::string scene_fp;
  auto scene = LoadSceneArtifact(dir, spec.name, &scene_fp);
  if (!scene.ok()) return scene.status();
  auto finfo = pipeline::CheckArtifact(paths.frames(spec.name), "render", kFramesSchema);
  if (!finfo.ok()) return finfo.status();
  pipeline::Provenance p;
  p.stage = "graph";
  p.schema_version = kGraphSchema;
  p.config_json = GraphConfigJson(cfg);
  p.inputs["scene"] = scene_fp;
  p.inputs["frames"] = finfo.value().fingerprint;
  const std::string out = paths.graph(spec.name);
  *skipped = !opt.force && pipeline::IsUpToDate(out, p);
  if (*skipped) return Status::Ok();

  auto ff = pipeline::H5File::Open(paths.frames(spec.name));
  if (!ff.ok()) return ff.status();
  auto stats = data::ReadFrameStats(ff.value());
  if (!stats.ok()) return stats.status();
  graph::StateGraph g = graph::StateGraph::Build(OccupancyGrid(scene.value(), cfg));
  const int S = g.num_states();
  if (stats.value().num_states() != S)
    return Status::DataError(paths.frames(spec.name) + ":/states: expected " + std::to_string(S) +
                             " states for this scene, got " + std::to_string(stats.value().num_states()) +
                             ". Hint: re-run 'zsnav stage render --force'.");
  for (int s = 0; s < S; ++s) {
    const graph::State& st = g.states()[size_t(s)];
    const int32_t* q = &stats.value().states[size_t(4 * s)];
    if (q[0] != st.i || q[1] != st.j || q[2] != st.rotation || q[3] != st.horizon)
      return Status::DataError(paths.frames(spec.name) + ":/states[" + std::to_string(s) + "]: expected " + g.Key(s) +
                               ", found another state. Hint: re-run 'zsnav stage render --force'.");
  }
  const data::Scene& sc = scene.value();
  data::NavData d;
  d.scene = spec.name;
  d.split = spec.split;
  d.room_type = spec.room_type;
  d.large = sc.large;
  d.visibility_distance = cfg.visibility_distance;
  d.min_visible_pixels = cfg.min_visible_pixels;
  const auto& grid = g.grid();
  d.grid[0] = grid.nx, d.grid[1] = grid.nz, d.grid[2] = grid.x0, d.grid[3] = grid.z0, d.grid[4] = grid.step;
  for (const auto& st : g.states()) d.states.insert(d.states.end(), {st.i, st.j, st.rotation, st.horizon});
  for (const auto& n : g.next_table()) d.next.insert(d.next.end(), n.begin(), n.end());
  d.agent_y = 0.0;  // the agent stands on the floor; keys ignore y
  d.image_width = cfg.image_width, d.image_height = cfg.image_height;
  d.instance_class.assign(sc.instances.size() + 1, -1);
  d.instance_position.assign(3 * (sc.instances.size() + 1), 0.f);
  d.object_ids.assign(sc.instances.size() + 1, "");
  for (const auto& in : sc.instances) {
    d.instance_class[size_t(in.id)] = in.class_id;
    float* p = &d.instance_position[3 * size_t(in.id)];
    p[0] = in.cx, p[1] = in.y + in.ey / 2, p[2] = in.cz;
    d.object_ids[size_t(in.id)] = ObjectId(cat.cls(in.class_id).name, p[0], p[1], p[2]);
  }
  // Visibility: enough pixels, and some visible part near enough.
  const data::FrameStats& fs = stats.value();
  // The ECCV-VN line's visible_object_map_1.5.json is kept too.
  d.visible_offsets.push_back(0);
  d.visible15_offsets.push_back(0);
  for (int s = 0; s < S; ++s) {
    for (int k = fs.inst_offsets[size_t(s)]; k < fs.inst_offsets[size_t(s) + 1]; ++k) {
      if (fs.inst_pixels[size_t(k)] < cfg.min_visible_pixels) continue;
      if (fs.inst_min_dist[size_t(k)] <= cfg.visibility_distance) {
        d.visible_instances.push_back(fs.inst_ids[size_t(k)]);
        // Rounded to 0.1 mm: what the exported JSON holds, exactly.
        d.visible_distance.push_back(std::round(fs.inst_min_dist[size_t(k)] * 1e4f) / 1e4f);
        d.visible_bbox.insert(d.visible_bbox.end(), &fs.inst_bbox[size_t(4 * k)], &fs.inst_bbox[size_t(4 * k) + 4]);
      }
      if (fs.inst_min_dist[size_t(k)] <= 1.5f) d.visible15_instances.push_back(fs.inst_ids[size_t(k)]);
    }
    d.visible_offsets.push_back(static_cast<int32_t>(d.visible_instances.size()));
    d.visible15_offsets.push_back(static_cast<int32_t>(d.visible15_instances.size()));
  }
  // Targets present in the scene, in class order; success states and BFS.
  std::set<int> present;
  for (const auto& in : sc.instances)
    if (cat.Kind(cfg.family, in.class_id) != data::TargetKind::kNone) present.insert(in.class_id);
  for (int c : present) {
    std::vector<int> goals;
    for (int s = 0; s < S; ++s)
      for (int k = d.visible_offsets[size_t(s)]; k < d.visible_offsets[size_t(s) + 1]; ++k)
        if (d.instance_class[size_t(d.visible_instances[size_t(k)])] == c) {
          goals.push_back(s);
          break;
        }
    std::vector<int32_t> dist = g.DistancesTo(goals);
    std::vector<int8_t> act = g.OptimalActions(dist);
    d.targets.insert(d.targets.end(), {c, static_cast<int32_t>(cat.Kind(cfg.family, c))});
    d.dist.insert(d.dist.end(), dist.begin(), dist.end());
    d.optimal_action.insert(d.optimal_action.end(), act.begin(), act.end());
  }
  pipeline::ArtifactWriter w;
  ZSNAV_RETURN_IF_ERROR(w.Open(out, p));
  ZSNAV_RETURN_IF_ERROR(data::WriteNavData(&w.file(), d));
  if (opt.progress) opt.progress->Update(1, 1);
  return w.Commit();
}

}  // namespace zsnav::stages
