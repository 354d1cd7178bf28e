// The perception stages, one file pair each (docs/perception.md):
//
//   backbone  frames/ + scenes/ of the training scenes  -> backbone.h5
//   features  frames/<scene>.h5 + backbone.h5           -> features/<scene>.h5
//   detector  features/ + frames/ of the training scenes -> detector.h5
//   buffers   features/<scene>.h5 + detector.h5 + depth -> buffers/<scene>.h5
//
// and the detector's evaluation. This header gathers them.
#pragma once

#include <string>

#include "stages/perception/backbone_stage.h"
#include "stages/perception/buffers_stage.h"
#include "stages/perception/detector_eval.h"
#include "stages/perception/detector_stage.h"
#include "stages/perception/features_stage.h"
#include "stages/perception/perception_common.h"
#include "stages/perception/perception_settings.h"

namespace zsnav::stages {

// Every perception stage, for every scene, in one process.
Status RunPerception(const std::string& dir, const data::WorldConfig& cfg, bool force);

}  // namespace zsnav::stages
