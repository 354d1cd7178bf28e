// Reading the detector's outputs and scoring them: DETR's and Deformable
// DETR's post-processing, COCO's average precision (101-point interpolated,
// per class, area ranges) and the ranking AP of a multi-label head.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "models/nn/detection.h"
#include "models/nn/tensor.h"

namespace zsnav::models {

// One image's detections. Postprocess is DETR's PostProcess: per query, the
// best known class (no-object excluded) and its probability. `sigmoid`:
// the logits are a focal head's (DetectorConfig::focal), one independent
// score per class and no no-object column.
// PostprocessTopK is Deformable DETR's and DINO's: the k most probable
// (query, known class) pairs of the image, so that a query unsure between
// two classes gives a detection for each (ties: lower query, then class).
struct Detection {
  int query = 0, cls = 0;
  double score = 0;
  Box xyxy{0, 0, 0, 0};  // [0, 1] of the image
};
namespace detail {
// One query's known-class scores: the softmax over classes + no-object
// without the latter, or each class's sigmoid; and its box.
template <typename S>
void QueryOutput(const Mat<S>& logits, const Mat<S>& boxes, int q, bool sigmoid, std::vector<double>* p, Box* xyxy) {
  const int K1 = int(logits.cols());
  p->resize(size_t(K1));
  if (sigmoid) {
    for (int k = 0; k < K1; ++k) (*p)[size_t(k)] = Sigmoid(double(logits(q, k)));
  } else {
    double m = -1e300, z = 0;
    for (int k = 0; k < K1; ++k) m = std::max(m, double(logits(q, k)));
    for (int k = 0; k < K1; ++k) z += ((*p)[size_t(k)] = std::exp(double(logits(q, k)) - m));
    for (double& v : *p) v /= z;
    p->pop_back();
  }
  *xyxy = CxcywhToXyxy({double(boxes(q, 0)), double(boxes(q, 1)), double(boxes(q, 2)), double(boxes(q, 3))});
}
}  // namespace detail

template <typename S>
std::vector<Detection> PostprocessTopK(const Mat<S>& logits, const Mat<S>& boxes, int k, bool sigmoid = false) {
  std::vector<Detection> all;
  std::vector<double> p;
  Box xyxy;
  for (int q = 0; q < logits.rows(); ++q) {
    detail::QueryOutput(logits, boxes, q, sigmoid, &p, &xyxy);
    for (int c = 0; c < int(p.size()); ++c) all.push_back({q, c, p[size_t(c)], xyxy});
  }
  const size_t n = std::min(all.size(), size_t(std::max(0, k)));
  std::partial_sort(all.begin(), all.begin() + std::ptrdiff_t(n), all.end(),
                    [](const Detection& a, const Detection& b) {
                      if (a.score != b.score) return a.score > b.score;
                      return a.query != b.query ? a.query < b.query : a.cls < b.cls;
                    });
  all.resize(n);
  return all;
}
template <typename S>
std::vector<Detection> Postprocess(const Mat<S>& logits, const Mat<S>& boxes, bool sigmoid = false) {
  std::vector<Detection> out;
  std::vector<double> p;
  for (int q = 0; q < logits.rows(); ++q) {
    Detection d;
    d.query = q;
    d.score = -1;
    detail::QueryOutput(logits, boxes, q, sigmoid, &p, &d.xyxy);
    for (int k = 0; k < int(p.size()); ++k)
      if (p[size_t(k)] > d.score) d.score = p[size_t(k)], d.cls = k;
    out.push_back(d);
  }
  return out;
}

// Average precision at one IoU threshold over a set of images, per class
// (COCO's 101-point interpolation). Ground truths marked `ignore` neither
// count as misses nor make a detection that overlaps them a false positive.
// With an area range [lo, hi) (box area, the boxes' units squared), COCO's
// AP_small / AP_medium / AP_large: ground truths outside it are ignored,
// and so is a detection outside it that matches nothing.
struct GroundTruth {
  int cls = 0;
  Box xyxy{0, 0, 0, 0};
  bool ignore = false;
};
struct ApResult {
  std::vector<double> ap;  // per class; NaN when the class has no ground truth
  std::vector<int> positives;
  double mean = 0;  // over classes with ground truth
};
struct AreaRange {
  double lo = 0, hi = std::numeric_limits<double>::infinity();
  bool Contains(const Box& b) const {
    const double a = (b[2] - b[0]) * (b[3] - b[1]);
    return a >= lo && a < hi;
  }
};
ApResult AveragePrecision(const std::vector<std::vector<Detection>>& dets,
                          const std::vector<std::vector<GroundTruth>>& gts, int classes, double iou = 0.5,
                          AreaRange area = {});
// The same AP for a ranking: items sorted by score (ties in item order),
// labels 0/1 (a multi-label classifier's AP for one class). NaN without a
// positive.
double RankingAp(const std::vector<float>& scores, const std::vector<uint8_t>& labels);

}  // namespace zsnav::models
