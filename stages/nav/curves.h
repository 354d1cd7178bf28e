// Learning curves of a training run: one row per log interval (window
// means of the episodes finished in it), written as CSV and as a PNG plot,
// each atomically; read back on resume.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "pipeline/status.h"

namespace zsnav::stages {

struct CurveRow {
  int64_t step = 0, episodes = 0;
  double reward = 0, success = 0, length = 0, seconds = 0;  // window means; success in percent
};

// Writes the curves as CSV and a PNG plot (reward, success rate, episode
// length against steps), each atomically.
pipeline::Status WriteCurves(const std::string& csv, const std::string& png, const std::vector<CurveRow>& rows);
pipeline::StatusOr<std::vector<CurveRow>> ReadCurves(const std::string& csv);

}  // namespace zsnav::stages
