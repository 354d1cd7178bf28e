// zsnav stats: what a world's splits hold, side by side (rooms, doors,
// floor and reachable area, object density, targets, episode lengths), to
// see whether val and test scenes differ from the training ones in a way
// training never shows; the training episodes each start rule draws; and,
// given evaluations, SR by L* bucket and by scene beside the scene's size.
#pragma once

#include <string>
#include <vector>

#include "pipeline/json_config.h"
#include "pipeline/status.h"

namespace zsnav::stages {

struct StatsOptions {
  std::string world;
  std::vector<std::string> evals;  // zsnav evaluate --out files of this world
  int draws = 4000;                // training episodes drawn per start rule
  int max_steps = 0;               // the training step limit; 0: the world's
};

// The JSON (splits, training_starts, evals) and, in *markdown, its tables.
pipeline::StatusOr<pipeline::Json> WorldStats(const StatsOptions& opt, std::string* markdown);

}  // namespace zsnav::stages
