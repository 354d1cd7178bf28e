// The unlabeled object identifier's stage (issue 28 items 5 and 6):
//
//   uoi   features/ + graph/ of the navigation training scenes + tfg_images.h5 -> uoi.h5, uoi_isr.csv, uoi_isr.png
//
// Samples are (state, N unknown classes): the state's backbone map f_o,
// each class's generated map g_t (one of its K maps drawn per sample while
// training; the mean map when measured), label 1 when an instance of one
// of the classes is visible from the state by the success rule (the
// graph's visibility lists). Positives and negatives are balanced per
// epoch. After each epoch, ISR on VAL scenes (a seeded subset of states):
// precision and recall at `threshold` and average precision, for unknown
// and for unseen classes apart; the kept epoch is the best val AP on
// UNKNOWN classes only (the paper chose on test; unseen targets choose
// nothing here). uoi.h5: the kept epoch's parameters, /isr float64
// (epochs, 7: epoch, unknown P, R, AP, unseen P, R, AP), /loss per step;
// attributes kept_epoch, classes_per_sample, threshold, channels,
// map_side, feature. Strict zero-shot: training reads training scenes
// (no unseen instance) and unknown classes only (tested).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "models/uoi/uoi.h"
#include "pipeline/json_config.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

constexpr int64_t kUoiSchema = 1;

struct UoiSettings {
  int d_model = 32, heads = 4, ffn = 64, layers = 1;
  int epochs = 3;
  int samples_per_epoch = 512;  // half positive, half negative
  int batch = 32;
  double lr = 1e-3;             // Adam
  int classes_per_sample = 1;   // N: the paper's mean over classes; navigation asks one (N = 1)
  double threshold = 0.5;       // the operating point of precision and recall
  int val_states = 64;          // states per val scene measured after each epoch (a seeded subset)
  bool random_map = true;       // train on one of the K generated maps per sample (else the mean)
  int threads = 2;

  static UoiSettings ForProfile(const std::string& profile);
  Status MergeJson(const pipeline::Json& j, const std::string& where);
  pipeline::Json ToJson() const;
  bool Validate(std::string* error) const;
};
inline UoiSettings UoiFor(const data::WorldConfig& cfg) { return UoiSettings::ForProfile(cfg.profile); }

std::string UoiPath(const std::string& dir);

// Precision and recall at a threshold and average precision of scores
// against 0/1 labels (AP: the mean of the precision at each positive, in
// descending score order; 0 without positives).
struct IsrFigures {
  double precision = 0, recall = 0, ap = 0;
  int64_t positives = 0, pairs = 0;
};
IsrFigures ComputeIsr(const std::vector<float>& scores, const std::vector<uint8_t>& labels, double threshold);

Status RunUoiStage(const std::string& dir, const data::WorldConfig& cfg, const UoiSettings& us,
                   const StageOptions& opt, bool* skipped);

// `zsnav evaluate-uoi`: the kept UOI on `split` (val or test), for unknown
// and unseen classes apart; *report ends with `uoi_unknown_ap: X` and
// `uoi_unseen_ap: Y`. JSON to `out` when set.
StatusOr<pipeline::Json> EvaluateUoi(const std::string& dir, const std::string& split, const std::string& out,
                                     std::string* report);

}  // namespace zsnav::stages
