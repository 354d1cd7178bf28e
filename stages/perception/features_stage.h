// The features stage: the frozen backbone's maps (and, when the profile's
// detector reads them, layer3's finer maps) of every state of a scene.
#pragma once

#include <string>

#include "stages/perception/perception_common.h"

namespace zsnav::stages {

// Whether the features files carry the finer maps ("/fine") beside the
// backbone's ("/features"): when the profile's detector reads them.
inline bool FeaturesCarryFineMaps(const data::WorldConfig& cfg) { return DetectorFor(cfg).net.fine_layers > 0; }

Status RunFeaturesStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                        const StageOptions& opt, bool* skipped);
// The same with or without the finer maps (attributes fine_channels and
// fine_side) whatever the profile's detector reads.
Status RunFeaturesStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec, bool fine,
                        const StageOptions& opt, bool* skipped);

}  // namespace zsnav::stages
