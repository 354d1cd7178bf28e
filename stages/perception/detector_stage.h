// The detector stage: DETR-style set prediction on the frozen backbone maps
// of the training scenes, known classes only (models/perception/detector.h).
#pragma once

#include <string>
#include <vector>

#include "stages/perception/perception_common.h"

namespace zsnav::stages {

struct DetectorSample {
  int scene = 0, state = 0;
  std::vector<models::DetTarget> targets;   // training targets (known, >= min_pixels)
  std::vector<models::GroundTruth> truths;  // evaluation: targets plus ignored small ones
  // Evaluation's diagnostics: the boxes of the unseen and of the unknown
  // instances in the frame (any size; neither is ever a target).
  std::vector<models::Box> unseen_boxes, unknown_boxes;
};
// Each sample's repeat factor (DetectorSettings::repeat_threshold) over
// `classes` known classes; all 1 for a threshold of 0.
std::vector<double> RepeatFactors(const std::vector<DetectorSample>& samples, int classes, double threshold);
// The states of every scene of `split` with their known-class boxes (those
// under ds.min_pixels ignored, at most ds.net.queries targets, the largest),
// and with `with_perception` (split 0) those of the perception-only scenes
// after them. Unknown and unseen instances carry no label (background).
StatusOr<std::vector<DetectorSample>> BuildDetectorSamples(const std::string& dir, const data::WorldConfig& cfg,
                                                           const DetectorSettings& ds, int split,
                                                           bool with_perception, std::vector<std::string>* scenes);
// The same with the profile's settings.
StatusOr<std::vector<DetectorSample>> BuildDetectorSamples(const std::string& dir, const data::WorldConfig& cfg,
                                                           int split, bool with_perception,
                                                           std::vector<std::string>* scenes);

Status RunDetectorStage(const std::string& dir, const data::WorldConfig& cfg, const StageOptions& opt, bool* skipped);
// The same with other settings (--config, tests, sweeps); channels,
// map_side and classes are filled in as for the profile's.
Status RunDetectorStage(const std::string& dir, const data::WorldConfig& cfg, DetectorSettings ds,
                        const StageOptions& opt, bool* skipped);

// The trained detector of a world (refused when detector.h5 was made from
// another backbone than the world's).
StatusOr<models::Detector<float>> LoadDetector(const std::string& dir);
// The settings detector.h5 was trained with, as far as its readers need
// them (min_pixels, present_threshold, queries): the profile's, overridden
// by what the file records.
StatusOr<DetectorSettings> TrainedDetectorSettings(const std::string& dir, const data::WorldConfig& cfg);
// The same from detector.h5's provenance, already checked by the caller.
StatusOr<DetectorSettings> TrainedDetectorSettings(const std::string& dir, const data::WorldConfig& cfg,
                                                  const pipeline::ArtifactInfo& detector);

}  // namespace zsnav::stages
