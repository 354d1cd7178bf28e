// Trajectory figures (the paper's Fig. 7): a top-down map of an evaluated
// episode's scene, with its rooms, walls and door frames, every object's
// footprint, the target class's instances boxed and named, the agent's path
// with its heading at each state, the start, and the outcome. Several
// trajectory files (`zsnav evaluate --trajectories`, e.g. the Baseline's
// and LWMCM's on the same episodes) give panels side by side; a video shows
// one agent's episode step by step.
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
  // With a path: a video (MJPEG AVI) of the one trajectory file's episode,
  // each frame the agent's first-person view beside the map drawn so far.
  std::string video;
  double fps = 4;
};

// The PNG (opt.out) and, with opt.video, the video.
pipeline::Status DrawEpisode(const DrawOptions& opt);

}  // namespace zsnav::stages
