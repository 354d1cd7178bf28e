// What a learned navigation agent sees of a world: the scenes' state graphs
// (for the environment) and, per state, the backbone map (features/) and
// the detector's known objects (buffers/), held in memory; the target
// indicator of every class. Shared read-only by every worker thread.
//
// Strict zero-shot: an unknown or unseen target reaches the agent only as
// the "unlabeled" slot of the one-hot plus its attribute vector.
#pragma once

#include <string>
#include <vector>

#include "data/store/nav_data.h"
#include "data/store/object_buffers.h"
#include "models/baselines/baseline_net.h"
#include "pipeline/status.h"

namespace zsnav::stages {

struct NavWorld {
  std::string dir;
  std::vector<std::string> names;
  std::vector<data::NavData> scenes;
  // Per scene (empty when not loaded): (S, C·cells) maps, the buffers.
  std::vector<models::Mat<float>> maps;
  std::vector<data::ObjectBuffers> objects;
  int channels = 0, side = 0, classes = 0, attributes = 0, det_dim = 0;
  std::vector<int> known;                 // catalog ids of the known classes, in index order
  std::vector<std::vector<float>> target;  // per catalog class id: TI ++ attributes ("" for non-targets)
  // Fingerprints of the world's backbone.h5 and detector.h5 ("" when the
  // world has none: imported maps), recorded in checkpoints.
  std::string backbone_fingerprint, detector_fingerprint;

  int target_dim() const { return classes + 1 + attributes; }
  int det_input() const { return classes * (det_dim + 5); }
  bool perceived(int scene) const { return maps[size_t(scene)].size() > 0; }
  // One state's observation rows (float spans of map_dim / det_input).
  void FillMap(int scene, int state, float* out) const;
  void FillDetections(int scene, int state, float* out) const;
  const std::vector<float>& Target(int class_id) const { return target[size_t(class_id)]; }
  // A Baseline of this world's sizes, the rest from `sizes`.
  models::BaselineConfig Fit(models::BaselineConfig sizes) const;
};

// Loads the graphs of `names` (scenes of the world) and, where perceive[i],
// their features and object buffers, refusing files made from another
// backbone or detector than the world's.
pipeline::StatusOr<NavWorld> LoadNavWorld(const std::string& dir, const std::vector<std::string>& names,
                                          const std::vector<bool>& perceive);
// The world's scenes of one split (0 train, 1 val, 2 test), perceived
// unless `perceive` is false (graphs only: the Random and Oracle agents).
pipeline::StatusOr<NavWorld> LoadNavSplit(const std::string& dir, int split, bool perceive = true);

}  // namespace zsnav::stages
