// Perception stages (issue 5, first part): the backbone pretrained on
// known classes of the training scenes, and its feature maps per state.
//
//   backbone  frames/ + scenes/ of the training scenes -> backbone.h5
//   features  frames/<scene>.h5 + backbone.h5          -> features/<scene>.h5
//
// Strict zero-shot: the backbone's training set holds only training-scene
// frames (which hold no unseen class) and only known-class labels; unknown
// objects are background to it.
#pragma once

#include <string>
#include <vector>

#include "data/world/world_config.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

constexpr int64_t kBackboneSchema = 1, kFeaturesSchema = 1;

struct BackboneSettings {
  int input = 64, width = 8, steps = 60, batch = 8;
  double lr = 1e-3;
};
// tiny: 64² input, width 8; default: 96², width 16; paper: ResNet-18 at 224²
// (frames resized from 300²).
BackboneSettings BackboneFor(const data::WorldConfig& cfg);

struct BackboneSample {
  int scene = 0;  // index into the scene names returned with the samples
  int state = 0;
  std::vector<float> labels;  // one per known class of the family, 0/1
};

// Every state of every training scene, labelled with the known classes that
// have at least min_visible_pixels pixels in its frame.
StatusOr<std::vector<BackboneSample>> BuildBackboneSamples(const std::string& dir, const data::WorldConfig& cfg,
                                                           std::vector<std::string>* scenes);

Status RunBackboneStage(const std::string& dir, const data::WorldConfig& cfg, const StageOptions& opt, bool* skipped);
Status RunFeaturesStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                        const StageOptions& opt, bool* skipped);
// Both, for every scene.
Status RunPerception(const std::string& dir, const data::WorldConfig& cfg, bool force);

std::string BackbonePath(const std::string& dir);
std::string FeaturesPath(const std::string& dir, const std::string& scene);

}  // namespace zsnav::stages
