#include "models/lwmcm/object_graph.h"

#include <cmath>

#include "models/nn/losses.h"

namespace zsnav::models {

namespace {
constexpr double kDeg = 3.14159265358979323846 / 180.0;
}

void EgocentricPosition(const float* now, const float* then, float* p) {
  const double yaw = now[2] * kDeg, dx = then[0] - now[0], dz = then[1] - now[1];
  // Yaw 0 faces +z and 90 faces +x: forward (sin, cos), right (cos, -sin).
  p[0] = float(dx * std::cos(yaw) - dz * std::sin(yaw));
  p[1] = float(dx * std::sin(yaw) + dz * std::cos(yaw));
  const double dyaw = (then[2] - now[2]) * kDeg, dhor = (then[3] - now[3]) * kDeg;
  p[2] = float(std::sin(dyaw)), p[3] = float(std::cos(dyaw));
  p[4] = float(std::sin(dhor)), p[5] = float(std::cos(dhor));
}

Mat<float> ObjectAdjacency(const Mat<float>& p, const std::vector<uint8_t>& seen, const std::vector<uint8_t>& in_view,
                           bool target_in_view, double proximity) {
  const int I = int(p.rows());
  Mat<float> a = Mat<float>::Zero(I + 1, I + 1);
  const double r2 = proximity * proximity;
  for (int i = 0; i < I; ++i) {
    if (!seen[size_t(i)]) continue;
    for (int j = i + 1; j < I; ++j) {
      if (!seen[size_t(j)]) continue;
      const double dx = p(i, 0) - p(j, 0), dz = p(i, 1) - p(j, 1);
      if (dx * dx + dz * dz < r2) a(i, j) = a(j, i) = 1;
    }
    if (target_in_view && in_view[size_t(i)]) a(i, I) = a(I, i) = 1;
  }
  return a;
}

CcaStep CcaSsgStep(const std::deque<Mat<float>>& graphs, const std::deque<Mat<float>>& feats,
                   const Mat<float>& w_g, double edge_drop, double feature_mask, double eta, pipeline::Rng* rng) {
  CcaStep out;
  Eigen::Index n = 0;
  for (const auto& f : feats) n += f.rows();
  Mat<float> v(n, w_g.cols());
  Eigen::Index off = 0;
  for (const auto& f : feats) v.middleRows(off, f.rows()) = f, off += f.rows();
  Mat<float> va, vb, za, zb;
  graph::SpMat aa, ab;
  auto view = [&](graph::SpMat* a, Mat<float>* vm, Mat<float>* z) {
    std::vector<graph::SpMat> blocks;
    for (const auto& g : graphs) blocks.push_back(graph::NormalizedFromDense(g, edge_drop, rng));
    *a = graph::BlockDiagonal(blocks);
    *vm = graph::MaskFeatures(v, feature_mask, rng);
    graph::Propagate(*a, Mat<float>(*vm * w_g.transpose()), z);
  };
  view(&aa, &va, &za);
  view(&ab, &vb, &zb);
  for (const Mat<float>* z : {&za, &zb}) {
    const Vec<float> mu = z->colwise().mean();
    const Vec<float> var = (z->rowwise() - mu).array().square().colwise().sum().matrix();
    if (n < 2 || var.minCoeff() < 1e-10f) return out;
  }
  Mat<float> dza, dzb;
  out.loss = CcaSsgLoss(za, zb, eta, &dza, &dzb);
  Mat<float> ya, yb;  // Âᵀ dZ (Â symmetric)
  graph::Propagate(aa, dza, &ya);
  graph::Propagate(ab, dzb, &yb);
  out.grad = ya.transpose() * va;
  out.grad.noalias() += yb.transpose() * vb;
  out.taken = true;
  return out;
}

}  // namespace zsnav::models
