// The backbone stage: a ResNet pretrained on the known classes of the
// training scenes' frames (presence, and with the cell heads where they are).
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "models/perception/augment.h"
#include "models/perception/backbone.h"
#include "stages/perception/perception_common.h"

namespace zsnav::stages {

struct BackboneSample {
  int scene = 0;  // index into the scene names returned with the samples
  int state = 0;
  std::vector<float> labels;  // one per known class of the family, 0/1
  // The labelled instances in the frame (known class, at least
  // min_visible_pixels): instance id and index among the known classes.
  std::vector<models::FrameInstance> instances;
};

// A frame's cell targets for the backbone's cell head: the (H, W)
// instance mask cut into side × side cells; known class k covers a cell
// when the sample's labelled instances of k fill at least 1/16 of it, and
// every labelled instance covers the cell that holds most of its pixels
// (so a small object that the presence labels count is in the map too).
// Writes K·side·side floats in {0, 1}, class-major.
void CellTargets(const uint16_t* mask, int H, int W, int side, const BackboneSample& s, int K, float* out);

// Every rendered state of every scene of `split` (training, with_perception:
// the navigation training scenes, then the perception-only ones), labelled
// with the known classes that have at least min_visible_pixels pixels in
// its frame. Val / test samples are for evaluation: their unseen objects,
// like unknown ones, are background.
StatusOr<std::vector<BackboneSample>> BuildBackboneSamples(const std::string& dir, const data::WorldConfig& cfg,
                                                           int split, bool with_perception,
                                                           std::vector<std::string>* scenes);
// The world's trained backbone (weights and BatchNorm statistics).
StatusOr<std::unique_ptr<models::Backbone>> LoadBackbone(const std::string& dir);

Status RunBackboneStage(const std::string& dir, const data::WorldConfig& cfg, const StageOptions& opt, bool* skipped);
// The same with other settings than the profile's (--config, tests, experiments).
Status RunBackboneStage(const std::string& dir, const data::WorldConfig& cfg, const BackboneSettings& bs,
                        const StageOptions& opt, bool* skipped);

}  // namespace zsnav::stages
