// Trajectory figures (the paper's Fig. 7): a top-down map of an evaluated
// episode's scene, with its rooms, walls and door frames, every object's
// footprint, the target class's instances boxed and named, the agent's path
// with its heading at each state, the start, and the outcome. Several
// trajectory files (`zsnav evaluate --trajectories`, e.g. the Baseline's
// and LWMCM's on the same episodes) give panels side by side.
#pragma once

#include <string>
#include <vector>

#include "pipeline/status.h"

namespace zsnav::stages {

struct DrawOptions {
  std::string world;
  std::vector<std::string> trajectories;  // one panel each
  int episode = 0;  // index into the evaluation's episode list
  int seed = 0;     // which evaluation seed's run
  std::string out;  // PNG
};

pipeline::Status DrawEpisode(const DrawOptions& opt);

}  // namespace zsnav::stages
