// Training episodes, drawn while training runs (the SAVN line's protocol):
// a worker cycles the room types, picks a training scene of that type, a
// target present in it of an allowed kind (known only for the paper's
// Baseline; known and unknown for the "UOT" rows), and a start state with
// horizon 0 and any heading from which the target is reachable (within the
// rule's L* bounds). Every draw comes from the sampler's own Rng, seeded per
// worker.
#pragma once

#include <vector>

#include "data/store/nav_data.h"
#include "pipeline/rng.h"

namespace zsnav::data {

// Which episodes a sampler may draw. L* counts path nodes, Done counted.
struct SamplerRule {
  // Starts whose L* is at least this; 1 in training (a target in view at
  // the start is allowed), 2 for evaluation on the training scenes (the
  // val / test episodes' rule).
  int min_lstar = 1;
  // Starts whose L* is at most this (0: any reachable start); training's
  // "within_limit" rule sets the episode's step limit, so every drawn
  // episode can succeed.
  int max_lstar = 0;
  // The first this many scenes of each room type (robothor: apartments)
  // in the scenes' order; 0: all.
  int scenes_per_type = 0;
};

class TrainingEpisodeSampler {
 public:
  // `scenes` (borrowed, must outlive the sampler): the training scenes.
  // `kinds`: allowed target kinds (TargetKind values). Robothor scenes
  // (room_type -1) form one group.
  TrainingEpisodeSampler(const std::vector<NavData>* scenes, std::vector<int> kinds, int max_steps, uint64_t seed,
                         const SamplerRule& rule = {});

  // False when no scene has a reachable target of an allowed kind.
  bool ok() const { return !groups_.empty(); }
  Episode Next();
  // The draw position (Rng words and room-type turn), for checkpoints.
  std::vector<uint64_t> State() const;
  void Restore(const std::vector<uint64_t>& state);  // a State() of the same scenes and kinds

 private:
  struct Option {
    int scene, row;
  };
  bool Allowed(int32_t dist) const { return dist >= min_dist_ && dist <= max_dist_; }  // dist < 0: unreachable

  const std::vector<NavData>* scenes_;
  std::vector<std::vector<Option>> groups_;  // per room type: (scene, target row)
  int max_steps_;
  int min_dist_;  // min_lstar − 1, at least 0 (reachable)
  int max_dist_;  // max_lstar − 1, or INT32_MAX
  size_t turn_ = 0;
  pipeline::Rng rng_;
};

}  // namespace zsnav::data
