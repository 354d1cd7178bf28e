// SP's prior of object relations (Yang et al. 2018 take Visual Genome's;
// there is none here): how often two target classes are in view together
// in the TRAINING scenes' states. Built from the `graph` stage's visibility
// lists (NavData), of known and unknown classes only: a scene of another
// split, or a training scene that lists an unseen target, is refused, so no
// unseen class can enter the prior (strict zero-shot, DESIGN.md).
// The counts only: the model that reads them owns its edge rule.
#pragma once

#include <string>
#include <vector>

#include "data/store/nav_data.h"
#include "pipeline/status.h"

namespace zsnav::data {

struct ClassPrior {
  std::vector<int> classes;              // catalog ids (known and unknown targets), ascending
  std::vector<int64_t> seen;             // per class: training states with it in view
  std::vector<std::vector<int64_t>> co;  // per pair: states with both in view (0 on the diagonal)
};

pipeline::StatusOr<ClassPrior> BuildClassPrior(const std::vector<NavData>& scenes);

}  // namespace zsnav::data
