#include "models/nn/detection.h"

#include <algorithm>
#include <cmath>

namespace zsnav::models {

double Iou(const Box& a, const Box& b) {
  const double iw = std::max(0.0, std::min(a[2], b[2]) - std::max(a[0], b[0]));
  const double ih = std::max(0.0, std::min(a[3], b[3]) - std::max(a[1], b[1]));
  const double inter = iw * ih;
  const double uni = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
  return uni > 0 ? inter / uni : 0.0;
}

double Giou(const Box& a, const Box& b, Box* da) {
  const double aw = a[2] - a[0], ah = a[3] - a[1], bw = b[2] - b[0], bh = b[3] - b[1];
  const double area_a = aw * ah, area_b = bw * bh;
  // Intersection.
  const double ix1 = std::max(a[0], b[0]), iy1 = std::max(a[1], b[1]);
  const double ix2 = std::min(a[2], b[2]), iy2 = std::min(a[3], b[3]);
  const double iw = std::max(0.0, ix2 - ix1), ih = std::max(0.0, iy2 - iy1);
  const double inter = iw * ih, uni = area_a + area_b - inter;
  // Enclosing box.
  const double cx1 = std::min(a[0], b[0]), cy1 = std::min(a[1], b[1]);
  const double cx2 = std::max(a[2], b[2]), cy2 = std::max(a[3], b[3]);
  const double cw = cx2 - cx1, ch = cy2 - cy1, area_c = cw * ch;
  const double iou = inter / uni, giou = iou - (area_c - uni) / area_c;
  if (da) {
    // GIoU = I/U − 1 + U/C with U = Aa + Ab − I.
    Box dI{0, 0, 0, 0}, dAa{-ah, -aw, ah, aw}, dC{0, 0, 0, 0};
    if (iw > 0 && ih > 0) {
      if (a[0] > b[0]) dI[0] = -ih;
      if (a[2] < b[2]) dI[2] = ih;
      if (a[1] > b[1]) dI[1] = -iw;
      if (a[3] < b[3]) dI[3] = iw;
    }
    if (a[0] < b[0]) dC[0] = -ch;
    if (a[2] > b[2]) dC[2] = ch;
    if (a[1] < b[1]) dC[1] = -cw;
    if (a[3] > b[3]) dC[3] = cw;
    for (int k = 0; k < 4; ++k) {
      const double dU = dAa[k] - dI[k];
      (*da)[k] = (dI[k] * uni - inter * dU) / (uni * uni) + (dU * area_c - uni * dC[k]) / (area_c * area_c);
    }
  }
  return giou;
}

std::vector<int> HungarianMatch(const Mat<double>& cost) {
  const int n = static_cast<int>(cost.rows()), m = static_cast<int>(cost.cols());
  ZSNAV_CHECK_LE(n, m) << "HungarianMatch(): expected rows <= cols";
  const double inf = std::numeric_limits<double>::infinity();
  // Potentials u (rows), v (cols); p[j] = row matched to column j (1-based, 0 = none).
  std::vector<double> u(size_t(n) + 1, 0), v(size_t(m) + 1, 0);
  std::vector<int> p(size_t(m) + 1, 0), way(size_t(m) + 1, 0);
  for (int i = 1; i <= n; ++i) {
    p[0] = i;
    int j0 = 0;
    std::vector<double> minv(size_t(m) + 1, inf);
    std::vector<char> used(size_t(m) + 1, 0);
    do {
      used[size_t(j0)] = 1;
      const int i0 = p[size_t(j0)];
      double delta = inf;
      int j1 = 0;
      for (int j = 1; j <= m; ++j) {
        if (used[size_t(j)]) continue;
        const double cur = cost(i0 - 1, j - 1) - u[size_t(i0)] - v[size_t(j)];
        if (cur < minv[size_t(j)]) minv[size_t(j)] = cur, way[size_t(j)] = j0;
        if (minv[size_t(j)] < delta) delta = minv[size_t(j)], j1 = j;
      }
      for (int j = 0; j <= m; ++j) {
        if (used[size_t(j)])
          u[size_t(p[size_t(j)])] += delta, v[size_t(j)] -= delta;
        else
          minv[size_t(j)] -= delta;
      }
      j0 = j1;
    } while (p[size_t(j0)] != 0);
    do {
      const int j1 = way[size_t(j0)];
      p[size_t(j0)] = p[size_t(j1)];
      j0 = j1;
    } while (j0);
  }
  std::vector<int> out(size_t(n), -1);
  for (int j = 1; j <= m; ++j)
    if (p[size_t(j)]) out[size_t(p[size_t(j)] - 1)] = j - 1;
  return out;
}

}  // namespace zsnav::models
