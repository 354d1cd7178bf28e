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
  int threads = 2;              // each takes a share of every batch (1: one thread, the bytes before threads)
  // uoi-buffers: write the ground-truth CLS (an instance of the class is
  // visible) instead of the UOI's (the paper's supplementary "UOI ground
  // truth"); f_t stays the UOI's. Recorded in the buffers' attributes.
  bool ground_truth_cls = false;

  static UoiSettings ForProfile(const std::string& profile);
  Status MergeJson(const pipeline::Json& j, const std::string& where);
  pipeline::Json ToJson() const;
  pipeline::Json TrainJson() const;  // what uoi.h5 depends on (all but ground_truth_cls)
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

// tfg_images.h5: the generated maps of each unlabeled class.
struct GeneratedMaps {
  std::vector<int32_t> classes, kinds;
  std::vector<float> maps, gt;  // (M, K, D), (M, D)
  int K = 0, D = 0, channels = 0, side = 0;
  std::string fingerprint;
  const float* map(size_t m, int k) const { return &maps[(m * size_t(K) + size_t(k)) * size_t(D)]; }
  const float* mean(size_t m) const { return &gt[m * size_t(D)]; }
  int Index(int cls) const {  // -1 when not generated
    for (size_t m = 0; m < classes.size(); ++m)
      if (classes[m] == cls) return int(m);
    return -1;
  }
};
StatusOr<GeneratedMaps> ReadGenerated(const std::string& dir);

// One navigation scene's backbone maps and, per state, the classes visible from it.
struct SceneMaps {
  std::string name;
  models::Mat<float> maps;                // (S, D)
  std::vector<std::vector<int>> visible;  // per state, class ids (sorted, unique)
  std::vector<int> present;               // classes with an instance in the scene
};
StatusOr<SceneMaps> LoadSceneMaps(const std::string& dir, const std::string& name, int D);
bool Visible(const SceneMaps& s, int state, int cls);

// The world's kept UOI, checked, with the settings it was trained with.
struct TrainedUoi {
  std::unique_ptr<models::Uoi<float>> net;
  UoiSettings settings;
  int64_t kept_epoch = 0;
  std::string fingerprint;
};
StatusOr<TrainedUoi> LoadUoi(const std::string& dir, const data::WorldConfig& cfg, const GeneratedMaps& g);

Status RunUoiStage(const std::string& dir, const data::WorldConfig& cfg, const UoiSettings& us,
                   const StageOptions& opt, bool* skipped);

// `zsnav evaluate-uoi`: the kept UOI on `split` (val or test), for unknown
// and unseen classes apart; *report ends with `uoi_unknown_ap: X` and
// `uoi_unseen_ap: Y`. JSON to `out` when set.
StatusOr<pipeline::Json> EvaluateUoi(const std::string& dir, const std::string& split, const std::string& out,
                                     std::string* report);

}  // namespace zsnav::stages
