// The detector's evaluation on a split: COCO-style AP of the known classes,
// the zero-shot diagnostics, the object buffers' present flags, and the
// backbone's own heads on the same images (`zsnav evaluate-detector`).
#pragma once

#include <string>
#include <vector>

#include "stages/perception/perception_common.h"

namespace zsnav::stages {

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

}  // namespace zsnav::stages
