// Perception stages (issue 5, first part): the backbone pretrained on
// known classes of the training scenes, and its feature maps per state.
//
//   backbone  frames/ + scenes/ of the training scenes -> backbone.h5
//   features  frames/<scene>.h5 + backbone.h5          -> features/<scene>.h5
//   detector  features/ + frames/ of the training scenes -> detector.h5
//   buffers   features/<scene>.h5 + detector.h5 + depth -> buffers/<scene>.h5
//
// Strict zero-shot: the backbone's training set holds only training-scene
// frames (which hold no unseen class) and only known-class labels; unknown
// objects are background to it.
#pragma once

#include <cstddef>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "data/world/world_config.h"
#include "models/perception/backbone.h"
#include "models/perception/detector.h"
#include "pipeline/artifact.h"
#include "pipeline/h5.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

constexpr int64_t kBackboneSchema = 1, kFeaturesSchema = 1, kDetectorSchema = 2, kBuffersSchema = 1;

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
};
// Scales an RGB frame's values as BackboneSettings::jitter says, from `rng`.
void JitterFrame(uint8_t* rgb, int H, int W, double jitter, pipeline::Rng* rng);
// tiny: 64² input, width 8, presence head only; default: the 96² frames as
// they are, width 16, no max-pool (6×6 maps), cell heads on the map and on layer3; paper: ResNet-18
// at 224² (frames resized from 300²), cell head.
BackboneSettings BackboneFor(const data::WorldConfig& cfg);

// Mirrors an H × W image of `channels` interleaved values per pixel left to
// right, in place (the backbone's flip: the RGB frame and its instance mask).
template <typename T>
void MirrorImage(T* px, int H, int W, int channels) {
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W / 2; ++x)
      for (int c = 0; c < channels; ++c)
        std::swap(px[(size_t(y) * W + x) * channels + c], px[(size_t(y) * W + W - 1 - x) * channels + c]);
}

struct BackboneSample {
  int scene = 0;  // index into the scene names returned with the samples
  int state = 0;
  std::vector<float> labels;  // one per known class of the family, 0/1
  // The labelled instances in the frame (known class, at least
  // min_visible_pixels): instance id and index among the known classes.
  std::vector<std::pair<int, int>> instances;
};

// A random resized crop of a training frame (BackboneSettings::crop_min),
// in place: the square [x0, x0 + c) × [y0, y0 + c) of the (H, W) RGB frame
// and of its instance mask, resized back to (H, W), the frame bilinear and
// the mask nearest. `labels` (K) and `zoomed` are sample `s`'s presence
// labels and labelled instances in the zoomed frame: those of its instances
// that keep at least min_pixels there.
void CropTrainingFrame(uint8_t* rgb, uint16_t* mask, int H, int W, int x0, int y0, int c, const BackboneSample& s,
                       int min_pixels, int K, float* labels, BackboneSample* zoomed);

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
// its frame. Val / test samples are for evaluation: their
// unseen objects, like unknown ones, are background.
StatusOr<std::vector<BackboneSample>> BuildBackboneSamples(const std::string& dir, const data::WorldConfig& cfg,
                                                           int split, bool with_perception,
                                                           std::vector<std::string>* scenes);
// The world's trained backbone (weights and BatchNorm statistics).
StatusOr<std::unique_ptr<models::Backbone>> LoadBackbone(const std::string& dir);

Status RunBackboneStage(const std::string& dir, const data::WorldConfig& cfg, const StageOptions& opt, bool* skipped);
// The same with other settings than the profile's (tests, experiments).
Status RunBackboneStage(const std::string& dir, const data::WorldConfig& cfg, const BackboneSettings& bs,
                        const StageOptions& opt, bool* skipped);
Status RunFeaturesStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                        const StageOptions& opt, bool* skipped);
// The same with or without layer3's finer maps ("/fine", attributes
// fine_channels and fine_side) whatever the profile's detector reads.
Status RunFeaturesStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec, bool fine,
                        const StageOptions& opt, bool* skipped);
// --- The detector of known objects and its object buffers ---------------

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
};
// Zeroes each of the `channels` planes of `plane` values in `row` with
// probability p (draws from `rng`, in channel order) and scales the others by 1 / (1 − p).
void DropChannels(float* row, int channels, int plane, double p, pipeline::Rng* rng);
DetectorSettings DetectorFor(const data::WorldConfig& cfg);
// Whether the features files carry layer3's finer maps ("/fine") beside
// the backbone's ("/features"): when the profile's detector reads them.
inline bool FeaturesCarryFineMaps(const data::WorldConfig& cfg) { return DetectorFor(cfg).net.fine_layers > 0; }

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
// The states of every scene of `split` with their known-class boxes, and
// with `with_perception` (split 0) those of the perception-only scenes after
// them. Unknown and unseen instances carry no label (background).
StatusOr<std::vector<DetectorSample>> BuildDetectorSamples(const std::string& dir, const data::WorldConfig& cfg,
                                                           int split, bool with_perception,
                                                           std::vector<std::string>* scenes);

Status RunDetectorStage(const std::string& dir, const data::WorldConfig& cfg, const StageOptions& opt, bool* skipped);
// The same with other settings (tests, sweeps); channels, map_side and
// classes are filled in as for the profile's.
Status RunDetectorStage(const std::string& dir, const data::WorldConfig& cfg, DetectorSettings ds,
                        const StageOptions& opt, bool* skipped);
Status RunBuffersStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                       const StageOptions& opt, bool* skipped);

// The trained detector of a world (refused when detector.h5 was made from
// another backbone than the world's).
StatusOr<models::Detector<float>> LoadDetector(const std::string& dir);

constexpr int kDetectionsPerImage = 100;
constexpr int kStableApBoxes = 50;
struct DetectorEvaluation {
  std::string split;
  int images = 0;
  double iou = 0.5;                  // the IoU a detection must reach to be a true positive
  // Per known class, at that IoU, over each image's kDetectionsPerImage most
  // probable (query, class) pairs (Deformable DETR's and DINO's protocol);
  // ap_one_per_query over DETR's own (each query's best class only).
  models::ApResult ap, ap_one_per_query;
  // The same AP over boxes smaller than one cell of the detector's map
  // (area < 1 / side², COCO's area ranges) and over the others.
  models::ApResult ap_within_cell, ap_larger;
  // Diagnostics of the zero-shot split: the same AP with the detections
  // that fall on an unseen object (IoU ≥ the threshold with its box, any
  // known class) counted neither true nor false positives, and with those
  // on an unseen or unknown one. How much of the loss is known classes
  // fired on the other classes' objects rather than missed or misplaced.
  models::ApResult ap_unseen_ignored, ap_others_ignored;
  int images_with_unseen = 0;
  // The mean AP over the classes with at least kStableApBoxes boxes in the
  // split, and how many there are: a class with a handful of boxes swings
  // the mean by itself between runs (default val: AlarmClock 6 boxes,
  // 0.271 in one run and 0.008 in the next on the same maps).
  double map_stable = 0;
  int stable_classes = 0;
  std::vector<std::string> names;    // the known classes
  double precision = 0, recall = 0;  // of the object buffers' present flags (best query per class)
  // The same at thresholds 0.1, 0.2, ..., 0.9 (what present_threshold trades).
  std::vector<double> sweep_threshold, sweep_precision, sweep_recall;
  // The backbone's pretraining head on the same images, against its own
  // labels (min_visible_pixels of a class in the frame): ranking AP per
  // known class (NaN without a positive) and the mean. Whether the frozen
  // maps know which classes are there, apart from the detector.
  std::vector<double> presence_ap;
  double presence_map = 0;
  // The backbone's cell head (when it has one) on the same images: ranking
  // AP per known class over every cell of every image, against
  // CellTargets. Whether the maps know where the classes are.
  bool has_cell_head = false;
  std::vector<double> cell_ap;
  double cell_map = 0;
};
// An IoU threshold in (0, 1]; `what` names it in the error ("--iou").
Status CheckIou(double iou, const std::string& what);
StatusOr<DetectorEvaluation> EvaluateDetector(const std::string& dir, const data::WorldConfig& cfg, int split,
                                              int max_states_per_scene = 0, double iou = 0.5);
std::string DetectorEvaluationMarkdown(const DetectorEvaluation& e);
std::string DetectorEvaluationJson(const DetectorEvaluation& e);

// What the profile's perception gives navigation: the backbone map's
// channels and side, and the detector's feature width.
struct PerceptionShape {
  int channels = 0, side = 0, det_dim = 0;
};
PerceptionShape PerceptionShapeFor(const data::WorldConfig& cfg);

// Every perception stage, for every scene.
Status RunPerception(const std::string& dir, const data::WorldConfig& cfg, bool force);

std::string BackbonePath(const std::string& dir);
std::string FeaturesPath(const std::string& dir, const std::string& scene);
std::string DetectorPath(const std::string& dir);
std::string BuffersPath(const std::string& dir, const std::string& scene);

// A file derived from an upstream artifact of the world (features and the
// detector from the backbone, buffers from the detector), opened after
// checking it was made from the current one; the refusal names both (their
// fingerprints and settings). A file that records no such upstream, in a
// world without one, is an imported artifact: its own schema is checked.
struct Derived {
  pipeline::H5File file;
  pipeline::ArtifactInfo info;  // the file's own provenance
};
StatusOr<Derived> OpenDerived(const std::string& path, const std::string& stage, int64_t schema,
                              const std::string& upstream_path, const std::string& upstream_stage,
                              int64_t upstream_schema);
// features/<scene>.h5, made from the world's backbone.
StatusOr<Derived> OpenFeatures(const std::string& dir, const std::string& scene);

}  // namespace zsnav::stages
