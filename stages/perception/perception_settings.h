// The perception stages' settings, each with one home: profile defaults
// built in ForProfile, strict JSON in and out, Validate naming the field,
// the value and the range. `zsnav stage backbone|detector --config F`
// overrides them as `zsnav plan --config` does the world's.
#pragma once

#include <string>

#include "data/world/world_config.h"
#include "models/perception/detector.h"
#include "pipeline/json_config.h"
#include "pipeline/status.h"

namespace zsnav::stages {

struct BackboneSettings {
  int input = 64, width = 8, steps = 60, batch = 8;
  bool stem_pool = true;  // false: the trunk has no max-pool (stride 16)
  bool cell_head = false;  // also learn which known classes cover each map cell (CellTargets)
  bool fine_cell_head = false;  // ... and each cell of the finer map
  // The finer map's layer (BackboneConfig::fine_layer): 3, layer3 (12×12 at
  // default), or 2, layer2 (24×24), what the features stage stores beside
  // the map for the detector.
  int fine_layer = 3;
  int threads = 2;        // the convolutions split each batch's frames between them
  double lr = 1e-3;       // Adam
  double lr_drop = 1.0;   // lr ÷10 from this fraction of the steps on (1: never)
  bool flip = false;      // mirror each training frame (and its cell targets) with probability 1/2
  // Random resized crops: each training frame is cut to a square of side
  // s·W (s uniform in [crop_min, 1], at a uniform place) and resized back,
  // its instance mask with it (nearest), so the presence labels and cell
  // targets are those of the zoomed frame (an instance is present if it
  // keeps min_visible_pixels there). 1: whole frames.
  double crop_min = 1.0;
  // Photometric jitter: each training frame's RGB values are scaled by
  // b·g_c (clamped to 0..255), b uniform in [1 − jitter, 1 + jitter] (brightness)
  // and g_c uniform in [1 − jitter/2, 1 + jitter/2] per channel (tint). 0: none.
  double jitter = 0;
  double weight_decay = 0;  // Adam's decoupled weight decay (AdamOptions::weight_decay)
  // Progressive resizing (as FFCV's ResNet recipes): the first low_fraction
  // of the steps train on frames resized to low_input² (fewer multiply-adds,
  // the same weights: the convolutions do not depend on the input's size),
  // the rest at `input`, whose BatchNorm statistics start from the low
  // phase's. 0: none. At default a 64² step ran at ≈ 12 steps/s against
  // 10.5 at 96² (not profiled), so it buys few steps there.
  int low_input = 0;
  double low_fraction = 0;

  // The profile's defaults: the one place a profile chooses them (reasons and
  // the experiments behind them: docs/perception.md, docs/notebook/).
  static BackboneSettings ForProfile(const std::string& profile);
  // Applies JSON overrides on top of *this (unknown keys are errors), then Validate.
  pipeline::Status MergeJson(const pipeline::Json& j, const std::string& where);
  pipeline::Json ToJson() const;
  // False with `error` naming the field, the value and the allowed range.
  bool Validate(std::string* error) const;
};
// The world's profile defaults.
inline BackboneSettings BackboneFor(const data::WorldConfig& cfg) { return BackboneSettings::ForProfile(cfg.profile); }

struct DetectorSettings {
  models::DetectorConfig net;  // channels, map_side and classes filled from the backbone
  int steps = 300, batch = 8, threads = 2;
  double lr = 1e-4;
  double clip = 0.1;     // global gradient-norm clip
  double lr_drop = 1.0;  // the learning rate falls 10x after this fraction of the steps (DETR's schedule)
  // Ground truth: known-class instances with at least min_pixels pixels;
  // smaller ones are "ignore" in evaluation (neither hit nor miss).
  int min_pixels = 8;
  double present_threshold = 0.5;  // object buffers: a class is present at this score
  // Channel dropout on the frozen input maps in training: each channel of
  // each image's map (and finer map) is zeroed with this probability, the
  // others scaled by 1 / (1 − p) (DropChannels). 0: none.
  double input_dropout = 0;
  double weight_decay = 0;  // Adam's decoupled weight decay (AdamOptions::weight_decay)
  // Repeat factor sampling (LVIS, Gupta et al. 2019): a training image is
  // drawn with weight max(1, max over the classes c of its targets of
  // sqrt(repeat_threshold / f_c)), f_c the fraction of training images
  // with a target of c (RepeatFactors), so images of rare classes come
  // round more often. 0: uniform draws.
  double repeat_threshold = 0;

  // The profile's defaults: the one place a profile chooses them (reasons and
  // the experiments behind them: docs/perception.md, docs/notebook/).
  static DetectorSettings ForProfile(const std::string& profile);
  // Applies JSON overrides on top of *this (unknown keys are errors), then Validate.
  pipeline::Status MergeJson(const pipeline::Json& j, const std::string& where);
  pipeline::Json ToJson() const;
  // False with `error` naming the field, the value and the allowed range.
  bool Validate(std::string* error) const;
};
// The world's profile defaults. channels, map_side, classes and the finer
// map's shape are the backbone's and the catalog's, filled in by the stage.
inline DetectorSettings DetectorFor(const data::WorldConfig& cfg) { return DetectorSettings::ForProfile(cfg.profile); }

// The profile's settings with a --config file's overrides (none when
// `config_path` is empty), validated.
pipeline::StatusOr<BackboneSettings> ResolveBackboneSettings(const data::WorldConfig& cfg,
                                                             const std::string& config_path);
pipeline::StatusOr<DetectorSettings> ResolveDetectorSettings(const data::WorldConfig& cfg,
                                                             const std::string& config_path);

}  // namespace zsnav::stages
