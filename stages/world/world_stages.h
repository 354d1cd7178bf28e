// The world stages, each a batch job over one scene (or the whole world)
// with declared inputs and one HDF5 output, atomic, fingerprinted, skipped
// when up to date:
//
//   scenes    catalog, world.json           -> scenes/<scene>.h5
//   render    scenes/<scene>.h5             -> frames/<scene>.h5
//   graph     scenes/<scene>.h5, frames/..  -> graph/<scene>.h5
//   episodes  graph/*.h5                    -> episodes.h5
//
// A world folder holds world.json (its WorldConfig) and those artifacts.
#pragma once

#include <string>
#include <vector>

#include "data/catalog/catalog.h"
#include "data/world/world_config.h"
#include "graph/state_graph.h"
#include "pipeline/progress.h"
#include "pipeline/status.h"

namespace zsnav::data {
struct Scene;
}

namespace zsnav::stages {

using pipeline::Status;
using pipeline::StatusOr;

// Views per rendering pass: part of the render fingerprint, since edge
// pixels depend on the tile a view is drawn in.
constexpr int kRenderBatch = 16;
constexpr int64_t kScenesSchema = 1, kFramesSchema = 2, kGraphSchema = 2, kEpisodesSchema = 1;

struct WorldPaths {
  std::string dir;
  std::string config() const { return dir + "/world.json"; }
  std::string scene(const std::string& n) const { return dir + "/scenes/" + n + ".h5"; }
  std::string frames(const std::string& n) const { return dir + "/frames/" + n + ".h5"; }
  std::string graph(const std::string& n) const { return dir + "/graph/" + n + ".h5"; }
  std::string episodes() const { return dir + "/episodes.h5"; }
};

// Writes world.json (atomically). An existing, different world.json is an
// error unless `force` (which does not delete artifacts: their
// fingerprints make the stages rerun what the change touches).
Status InitWorld(const std::string& dir, const data::WorldConfig& cfg, bool force);
// Reads and validates world.json; the error names the file and field.
StatusOr<data::WorldConfig> LoadWorld(const std::string& dir);
// The scene spec of `name` in this world.
StatusOr<data::SceneSpec> FindScene(const data::WorldConfig& cfg, const std::string& name);

struct StageOptions {
  bool force = false;
  pipeline::Progress* progress = nullptr;  // borrowed; nullptr: silent
};

// Each returns Ok with *skipped = true when the output was up to date.
Status RunScenesStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                      const StageOptions& opt, bool* skipped);
Status RunRenderStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                      const StageOptions& opt, bool* skipped);
Status RunGraphStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                     const StageOptions& opt, bool* skipped);
Status RunEpisodesStage(const std::string& dir, const data::WorldConfig& cfg, const StageOptions& opt, bool* skipped);

// Everything, scene by scene; renders `threads` scenes at once (one OSMesa
// context each). Prints one line per stage summary to stderr.
Status RunWorld(const std::string& dir, const data::WorldConfig& cfg, bool force, int threads);

// Writes <dir>/world.mk: one make target per scene and stage, so that
// `make -j2 -f <dir>/world.mk` builds scenes in parallel and resumes.
Status WriteWorldMakefile(const std::string& dir, const data::WorldConfig& cfg, const std::string& zsnav_binary);

// Free space of a scene on the 0.25 m grid for an agent of the world's
// radius: inside the walls, clear of walls, door frames and floor objects.
graph::GridMap OccupancyGrid(const data::Scene& scene, const data::WorldConfig& cfg);

// An error for the stages that need scene geometry, on an imported world.
Status RefuseImported(const data::WorldConfig& cfg, const std::string& stage);

// An error for the navigation stages (graph, buffers) on a perception-only scene.
Status RefusePerceptionOnly(const data::SceneSpec& spec, const std::string& stage);

// The states a scene's frames hold: every state of its graph for a
// navigation scene; for a perception-only scene, perception_views of them
// (all when fewer), drawn from the scene's seed, in the graph's order.
std::vector<int> RenderedStates(const data::WorldConfig& cfg, const data::SceneSpec& spec, int num_states);

// AI2-THOR's objectId of an instance: "Type|+xx.xx|+yy.yy|+zz.zz" of its centre.
std::string ObjectId(const std::string& type, double x, double y, double z);

// Config subsets that each stage's fingerprint hashes.
std::string ScenesConfigJson(const data::WorldConfig& cfg);
std::string RenderConfigJson(const data::WorldConfig& cfg);
std::string GraphConfigJson(const data::WorldConfig& cfg);
std::string EpisodesConfigJson(const data::WorldConfig& cfg);

}  // namespace zsnav::stages
