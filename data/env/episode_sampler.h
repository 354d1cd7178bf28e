// Training episodes, drawn while training runs (the SAVN line's protocol):
// a worker cycles the room types, picks a training scene of that type, a
// target present in it of an allowed kind (known only for the paper's
// Baseline; known and unknown for the "UOT" rows), and a start state with
// horizon 0 and any heading from which the target is reachable. Every draw
// comes from the sampler's own Rng, seeded per worker.
#pragma once

#include <vector>

#include "data/store/nav_data.h"
#include "pipeline/rng.h"

namespace zsnav::data {

class TrainingEpisodeSampler {
 public:
  // `scenes` (borrowed, must outlive the sampler): the training scenes.
  // `kinds`: allowed target kinds (TargetKind values). Robothor scenes
  // (room_type -1) form one group.
  // `min_lstar`: starts whose L* (path nodes, Done counted) is at least
  // this; 1 in training (a target in view at the start is allowed), 2 for
  // evaluation on the training scenes (the val / test episodes' rule).
  TrainingEpisodeSampler(const std::vector<NavData>* scenes, std::vector<int> kinds, int max_steps, uint64_t seed,
                         int min_lstar = 1);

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
  const std::vector<NavData>* scenes_;
  std::vector<std::vector<Option>> groups_;  // per room type: (scene, target row)
  int max_steps_;
  int min_dist_;  // min_lstar − 1, at least 0 (reachable)
  size_t turn_ = 0;
  pipeline::Rng rng_;
};

}  // namespace zsnav::data
