// The buffers stage: per state of a navigation scene, the detector's best
// query per known class that it calls present, with its box, its decoder
// feature, its appearance (the map's cells under the box) and its position
// from the depth (data/store/object_buffers.h; docs/formats.md).
#pragma once

#include <string>

#include "stages/perception/perception_common.h"

namespace zsnav::stages {

// Refuses a perception-only scene (it has no graph and no episodes).
Status RunBuffersStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                       const StageOptions& opt, bool* skipped);

}  // namespace zsnav::stages
