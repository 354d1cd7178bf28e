// What the navigation environment needs of one scene (the `graph` stage's
// artifact, schema 1), and the episode lists (the `episodes` stage's).
//
// graph/<scene>.h5, group /:
//   grid          float64 (5)     nx, nz, x0, z0, step
//   states        int32 (S,4)     cell i, cell j, rotation 0..7, horizon 0..1
//   next          int32 (S,5)     successor per move action, -1 = fails
//   visible_offsets int32 (S+1), visible_instances int32 (V)  CSR per state
//   visible_distance float32 (V)  nearest visible point of that instance, metres
//   visible_bbox  int32 (V,4)     its pixels' box x1, y1, x2, y2 (inclusive); -1 unknown
//   visible15_offsets int32 (S+1), visible15_instances int32 (V15)  the same at 1.5 m
//   instance_class int32 (N+1)    class of instance id (index 0: structure, -1)
//   instance_position float32 (N+1,3)  centre x, y, z (metres)
//   targets       int32 (T,2)     target class present in the scene, kind 0..2
//   dist          int32 (T,S)     moves to the nearest success state, -1 none
//   optimal_action int8 (T,S)     0..4, 5 (Done) at success states, -1 none
// attributes: scene, split, large, room_type, visibility_distance,
//   min_visible_pixels, agent_y, image_width, image_height, object_ids
//   (JSON list: AI2-THOR objectId per instance id, "" for 0), source_provenance.
#pragma once

#include <string>
#include <vector>

#include "pipeline/h5.h"

namespace zsnav::data {

struct NavData {
  std::string scene;
  int split = 0, room_type = -1;
  bool large = false;
  double visibility_distance = 1.5;
  int64_t min_visible_pixels = 1;
  double grid[5] = {0, 0, 0, 0, 0.25};
  double agent_y = 0.0;
  int64_t image_width = 0, image_height = 0;
  std::vector<int32_t> states, next, visible_offsets, visible_instances, instance_class, targets, dist;
  std::vector<float> visible_distance;
  std::vector<int32_t> visible_bbox;
  std::vector<int32_t> visible15_offsets, visible15_instances;
  std::vector<float> instance_position;
  std::vector<std::string> object_ids;
  // Imported worlds: the source's zsnav_provenance.json, kept verbatim ("" if none).
  std::string source_provenance;
  std::vector<int8_t> optimal_action;

  int num_states() const { return static_cast<int>(states.size() / 4); }
  int num_targets() const { return static_cast<int>(targets.size() / 2); }
  // Row of `class_id` in targets/dist, -1 if not a target of this scene.
  int TargetRow(int class_id) const;
  double X(int s) const { return grid[2] + states[size_t(4 * s)] * grid[4]; }
  double Z(int s) const { return grid[3] + states[size_t(4 * s + 1)] * grid[4]; }
  int Rotation(int s) const { return states[size_t(4 * s + 2)] * 45; }
  int Horizon(int s) const { return states[size_t(4 * s + 3)] * 30; }
};

pipeline::Status WriteNavData(pipeline::H5File* f, const NavData& d);
pipeline::StatusOr<NavData> ReadNavData(const pipeline::H5File& f);

// One evaluation (or training) episode.
struct Episode {
  int32_t scene = 0;  // index into the episode file's scene list
  int32_t start = 0;  // state index
  int32_t target_class = 0;
  int32_t kind = 0;   // TargetKind
  int32_t lstar = 0;  // shortest path in nodes (moves + the final Done)
  int32_t room_type = -1;
  int32_t max_steps = 100;
};
constexpr int kEpisodeInts = 7;

struct EpisodeSet {
  std::vector<std::string> scenes;  // scene names, as in graph/<name>.h5
  std::vector<Episode> val, test;
};

pipeline::Status WriteEpisodes(pipeline::H5File* f, const EpisodeSet& e);
pipeline::StatusOr<EpisodeSet> ReadEpisodes(const pipeline::H5File& f);

}  // namespace zsnav::data
