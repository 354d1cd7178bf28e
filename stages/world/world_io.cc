#include <cmath>
#include <fstream>

#include "data/world/scene.h"
#include "pipeline/artifact.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

using data::WorldConfig;
using pipeline::Json;

Status InitWorld(const std::string& dir, const WorldConfig& cfg, bool force) {
  if (!pipeline::MakeDirs(dir)) return Status::IoError("InitWorld(): cannot create folder '" + dir + "'");
  WorldPaths p{dir};
  std::string text = cfg.ToJson().dump(2) + "\n";
  if (pipeline::FileExists(p.config()) && !force) {
    auto old = LoadWorld(dir);
    if (old.ok() && old.value().Canonical() == cfg.Canonical()) return Status::Ok();
    // Name each field that differs (a profile's defaults change between
    // versions: an old world keeps the settings it was made with).
    std::string diff;
    if (old.ok()) {
      const Json was = old.value().ToJson(), now = cfg.ToJson();
      for (const auto& [key, value] : now.items())
        if (!was.contains(key) || was[key] != value)
          diff += std::string(diff.empty() ? "" : "; ") + key + ": " + (was.contains(key) ? was[key].dump() : "unset") +
                  " in the world, " + value.dump() + " now";
    } else {
      diff = old.status().message();
    }
    return Status::InvalidArgument(p.config() + ": this world was made with other settings (" + diff +
                                   "). Hint: pass --force to rebuild it with the new settings (stages whose "
                                   "inputs did not change stay up to date), or choose another --out.");
  }
  return pipeline::WriteFileAtomic(p.config(), text);
}

StatusOr<WorldConfig> LoadWorld(const std::string& dir) {
  WorldPaths p{dir};
  if (!pipeline::FileExists(p.config()))
    return Status::NotFound(p.config() + ": missing; '" + dir +
                            "' is not a zsnav world. Hint: run 'zsnav world --out " + dir + "' first.");
  auto j = pipeline::ReadJsonFile(p.config());
  if (!j.ok()) return j.status();
  std::string family = j.value().value("family", "thor"), profile = j.value().value("profile", "default");
  auto cfg = WorldConfig::ForProfile(family, profile);
  if (!cfg.ok()) return cfg.status().WithContext(p.config());
  WorldConfig c = cfg.value();
  ZSNAV_RETURN_IF_ERROR(c.MergeJson(j.value(), p.config()));
  return c;
}

StatusOr<data::SceneSpec> FindScene(const WorldConfig& cfg, const std::string& name) {
  for (const auto& s : data::ListAllScenes(cfg))
    if (s.name == name) return s;
  return Status::InvalidArgument("FindScene(): scene '" + name + "' is not in this " + cfg.family + "/" + cfg.profile +
                                 " world");
}

Status RefuseImported(const WorldConfig& cfg, const std::string& stage) {
  if (cfg.source.empty()) return Status::Ok();
  return Status::InvalidArgument("stage '" + stage + "': this world was imported from AI2-THOR offline data (" +
                                 cfg.source +
                                 "), which holds no scene geometry and no instance masks; expected a "
                                 "generated world. Hint: evaluate and export run on imported worlds.");
}

Status RefusePerceptionOnly(const data::SceneSpec& spec, const std::string& stage) {
  if (!spec.perception) return Status::Ok();
  return Status::InvalidArgument("stage '" + stage + "': scene " + spec.name +
                                 " is a perception-only training scene (rendered at a sample of its states for the "
                                 "backbone and detector); expected a navigation scene");
}

std::string ScenesConfigJson(const WorldConfig& c) {
  return Json{{"family", c.family},     {"seed", c.seed},           {"room_min", c.room_min},
              {"room_max", c.room_max}, {"rooms_min", c.rooms_min}, {"rooms_max", c.rooms_max}}
      .dump();
}
std::string RenderConfigJson(const WorldConfig& c) {
  return Json{{"image_width", c.image_width},
              {"image_height", c.image_height},
              {"fov_deg", c.fov_deg},
              {"camera_height", c.camera_height},
              {"grid", c.grid},
              {"agent_radius", c.agent_radius},
              {"gzip_level", c.gzip_level},
              {"render_batch", kRenderBatch}}
      .dump();
}
std::string GraphConfigJson(const WorldConfig& c) {
  return Json{{"visibility_distance", c.visibility_distance}, {"min_visible_pixels", c.min_visible_pixels}}.dump();
}
std::string EpisodesConfigJson(const WorldConfig& c) {
  return Json{{"seed", c.seed},
              {"episodes_per_room_type", c.episodes_per_room_type},
              {"max_steps_eval", c.max_steps_eval},
              {"max_steps_eval_large", c.max_steps_eval_large}}
      .dump();
}

namespace {
// Distance from point to an axis-aligned rectangle (0 inside).
double PointBoxDistance(double x, double z, const data::Box2& b) {
  double dx = std::max({b.x0 - x, 0.0, x - b.x1});
  double dz = std::max({b.z0 - z, 0.0, z - b.z1});
  return std::sqrt(dx * dx + dz * dz);
}
}  // namespace

graph::GridMap OccupancyGrid(const data::Scene& s, const WorldConfig& cfg) {
  graph::GridMap g;
  g.step = cfg.grid;
  int i0 = static_cast<int>(std::ceil(s.bounds.x0 / g.step)), i1 = static_cast<int>(std::floor(s.bounds.x1 / g.step));
  int j0 = static_cast<int>(std::ceil(s.bounds.z0 / g.step)), j1 = static_cast<int>(std::floor(s.bounds.z1 / g.step));
  g.nx = i1 - i0 + 1, g.nz = j1 - j0 + 1;
  g.x0 = i0 * g.step, g.z0 = j0 * g.step;
  g.free.assign(size_t(g.nx * g.nz), 0);
  const double r = cfg.agent_radius;
  for (int j = 0; j < g.nz; ++j)
    for (int i = 0; i < g.nx; ++i) {
      double x = g.x0 + i * g.step, z = g.z0 + j * g.step;
      bool ok = x - r > s.bounds.x0 + 0.05 && x + r < s.bounds.x1 - 0.05 && z - r > s.bounds.z0 + 0.05 &&
                z + r < s.bounds.z1 - 0.05;
      for (size_t w = 0; ok && w < s.walls.size(); ++w)
        if (s.walls[w].y0 < 1.0f && PointBoxDistance(x, z, s.walls[w].rect) < r) ok = false;
      for (size_t k = 0; ok && k < s.instances.size(); ++k) {
        const auto& in = s.instances[k];
        if (in.parent != 0 || in.y > 0.5f) continue;  // on a surface, or on the wall
        if (PointBoxDistance(x, z, in.footprint()) < r) ok = false;
      }
      g.free[size_t(j * g.nx + i)] = ok;
    }
  return g;
}

}  // namespace zsnav::stages
