// The world's settings: family, profile, seed, scene counts, room sizes,
// camera, grid, visibility, episodes. One typed struct with defaults per
// profile, strict JSON (unknown keys rejected) and Validate().
#pragma once

#include <string>
#include <vector>

#include "pipeline/json_config.h"
#include "pipeline/status.h"

namespace zsnav::data {

struct WorldConfig {
  std::string family = "thor";      // thor | robothor
  std::string profile = "default";  // tiny | default | paper
  uint64_t seed = 1;
  // Scenes per split: per room type for thor, apartments for robothor.
  int train_scenes = 4, val_scenes = 2, test_scenes = 2;
  // Perception-only training scenes (per room type for thor, apartments for
  // robothor): generated as training scenes (no unseen class), rendered at
  // perception_views seeded states each, and used only by the backbone and
  // detector stages, for more object instances than the navigation scenes
  // hold. Navigation, episodes and export never see them.
  int perception_scenes = 0, perception_views = 300;
  double room_min = 3.0, room_max = 4.5;  // room side lengths, metres
  int rooms_min = 2, rooms_max = 3;       // robothor: rooms per apartment
  // Camera and agent (AI2-THOR offline data: 0.25 m, 45 deg, horizons 0/30).
  int image_width = 96, image_height = 96;
  double fov_deg = 100.0;  // vertical field of view
  double camera_height = 1.5;
  double grid = 0.25;
  double agent_radius = 0.15;
  // Visibility: an instance is visible from a state when at least
  // min_visible_pixels of it are in the frame and some visible part is
  // within visibility_distance metres of the camera.
  double visibility_distance = 1.5;
  int min_visible_pixels = 6;
  int gzip_level = 1;  // frames compression (0: none)
  // Perception: feature maps and object-buffer features stored as float16
  // (half the disk; read back as float32).
  bool perception_float16 = false;
  // Episodes.
  int episodes_per_room_type = 40;  // val and test lists; 250 in paper
  int max_steps_train = 30, max_steps_eval = 100, max_steps_eval_large = 200;
  // Imported worlds (zsnav import ai2thor): where they came from, and their
  // scenes by name. Empty for generated worlds.
  std::string source;
  std::vector<std::string> scene_names;

  static pipeline::StatusOr<WorldConfig> ForProfile(const std::string& family, const std::string& profile);
  // Applies JSON overrides on top of *this; unknown keys are errors.
  pipeline::Status MergeJson(const pipeline::Json& j, const std::string& where);
  pipeline::Json ToJson() const;
  // Canonical JSON (sorted keys, no spaces): what fingerprints hash.
  std::string Canonical() const { return ToJson().dump(); }
  bool Validate(std::string* error) const;
};

// Split names.
constexpr const char* kSplits[] = {"train", "val", "test"};
int SplitIndex(const std::string& split);  // -1 when not a split

// One scene of a world: its name (AI2-THOR's naming), split and room types.
struct SceneSpec {
  std::string name;         // FloorPlan1, FloorPlan201, FloorPlan_Train1_1, ...
  int split = 0;            // 0 train, 1 val, 2 test
  bool perception = false;  // a perception-only training scene (no graph, no episodes)
  int room_type = 0;        // thor: the room's type; robothor: -1 (mixed)
  uint64_t seed = 0;        // SplitSeed(world seed, "scene", index)
};

// The scenes of a world, in a fixed order (scene_names when imported).
std::vector<SceneSpec> ListScenes(const WorldConfig& cfg);
// The perception-only training scenes: Perception<N> (thor, N numbered as
// FloorPlan<N> per room type) or Perception_Train<i> (robothor); none in an
// imported world.
std::vector<SceneSpec> ListPerceptionScenes(const WorldConfig& cfg);
// Every scene the world renders: the navigation scenes, then the
// perception-only ones.
std::vector<SceneSpec> ListAllScenes(const WorldConfig& cfg);
// The scenes the perception stages train on: the navigation training scenes,
// then the perception-only ones.
std::vector<SceneSpec> ListPerceptionTrainingScenes(const WorldConfig& cfg);
// Split and room type from an AI2-THOR scene name: FloorPlan<N> (thor: N%100
// in 1-20 train, 21-25 val, 26-30 test; N/100 the room type), or
// FloorPlan_Train*/Val1_* (val)/Val2_*, Val3_* (test) for robothor. False
// for other names.
bool SceneSpecFromName(const std::string& name, SceneSpec* spec);

}  // namespace zsnav::data
