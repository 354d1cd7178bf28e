// Set prediction for the DETR-style detector: IoU, generalised IoU with its
// gradient, the Hungarian matching (minimum-cost assignment), and box
// conversions. Boxes are (x1, y1, x2, y2) unless said (cx, cy, w, h).
#pragma once

#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include "models/nn/tensor.h"

namespace zsnav::models {

using Box = std::array<double, 4>;

// A logit's probability (a focal head's class score).
inline double Sigmoid(double x) { return 1.0 / (1.0 + std::exp(-x)); }

// Intersection over union of two boxes (0 when their union is empty).
double Iou(const Box& a, const Box& b);

inline Box CxcywhToXyxy(const Box& b) { return {b[0] - b[2] / 2, b[1] - b[3] / 2, b[0] + b[2] / 2, b[1] + b[3] / 2}; }

// GIoU(a, b) = IoU − |C \ (A ∪ B)| / |C|, C the enclosing box; `da` (may be
// null) receives d GIoU / d a. Boxes must have x2 > x1, y2 > y1.
double Giou(const Box& a, const Box& b, Box* da);

// Minimum-cost assignment of rows to distinct columns of an (n, m) cost
// matrix with n <= m (the matcher's queries x targets, transposed as
// needed); returns the column of each row. O(n^2 m) shortest augmenting
// paths (Jonker-Volgenant style), exact.
std::vector<int> HungarianMatch(const Mat<double>& cost);

}  // namespace zsnav::models
