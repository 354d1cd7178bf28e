// MOGL's object graph per slot and step, and the CCA-SSG inner loss.
//
// Nodes: the I known classes (their episode-buffer mean f_k^c, zeros if not
// seen this episode) and one target node (f_t'). Edges: two seen classes
// whose DAT positions p lie closer than `proximity` metres (two classes in
// the current frame are both at the origin: co-visibility), and the target
// node with every class in view when the UOI says the target is in view
// (CLS = 1). Self loops are added by graph::NormalizedAdjacency.
//
// DAT's egocentric coordinates (Dang et al. 2022) of where a class was last
// seen, in the frame of the current pose: [right, forward, sin Δyaw,
// cos Δyaw, sin Δhorizon, cos Δhorizon]; a class in view is at
// [0, 0, 0, 1, 0, 1]. (DAT's code writes y where the ground plane's z is
// meant; z is used here.)
#pragma once

#include <deque>
#include <vector>

#include "graph/sparse_ops.h"
#include "models/nn/tensor.h"
#include "pipeline/rng.h"

namespace zsnav::models {

constexpr int kPosDim = 6;

// p of a class last seen at pose `then` ([x, z, yaw°, horizon°]) from `now`.
void EgocentricPosition(const float* now, const float* then, float* p6);

// The (I+1)×(I+1) 0/1 adjacency (no self loops) of one slot's graph.
// p: (I, 6) positions; seen[c], in_view[c]: per known class; target_in_view:
// CLS = 1 for an unlabeled target.
Mat<float> ObjectAdjacency(const Mat<float>& p, const std::vector<uint8_t>& seen, const std::vector<uint8_t>& in_view,
                           bool target_in_view, double proximity);

struct CcaStep {
  bool taken = false;  // false when a view has a constant column (nothing to standardise)
  double loss = 0;
  Mat<float> grad;  // dL/dW_G (out, in), when taken
};

// L_cca over the block-diagonal stack of `graphs` (adjacencies) with node
// features `feats` (each (I+1, d)): two views, each edge dropped with
// `edge_drop` and each feature column masked with `feature_mask`, embedded
// as Z = Â V W_Gᵀ (before MOGL's ReLU: standardising a ReLU column that is
// all zero is undefined) and scored by CcaSsgLoss with weight eta.
CcaStep CcaSsgStep(const std::deque<Mat<float>>& graphs, const std::deque<Mat<float>>& feats,
                   const Mat<float>& w_g, double edge_drop, double feature_mask, double eta, pipeline::Rng* rng);

}  // namespace zsnav::models
