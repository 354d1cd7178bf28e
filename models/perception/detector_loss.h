// The detector's set loss (DETR's SetCriterion), per decoder layer: the
// Hungarian matching with cost −p(class) + 5·L1 + 2·(−GIoU); cross-entropy
// with no-object weight 0.1, or the sigmoid focal loss (α 0.25, γ 2) with
// `focal`; L1 and 1 − GIoU over matched boxes divided by the batch's boxes;
// and DN-DETR's denoising loss (each noised copy against its own truth).
// Box maths (GIoU, matching, conversions): models/nn/detection.h.
#pragma once

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

#include "models/nn/detection.h"
#include "models/nn/tensor.h"

namespace zsnav::models {

// A ground-truth box: known-class index and (cx, cy, w, h) in [0, 1].
struct DetTarget {
  int cls = 0;
  Box cxcywh{0, 0, 0, 0};
};

struct SetLossWeights {
  double ce = 1, l1 = 5, giou = 2, no_object = 0.1;
  double cost_class = 1, cost_l1 = 5, cost_giou = 2;
  bool focal = false;  // the logits are sigmoid scores per class (DetectorConfig::focal)
  double alpha = 0.25, gamma = 2;
  // Deformable DETR's weights for the focal loss: class 2, L1 5, GIoU 2, class cost 2.
  static SetLossWeights Focal() {
    SetLossWeights w;
    w.focal = true, w.ce = 2, w.cost_class = 2;
    return w;
  }
};

// One image's set loss against one decoder layer's predictions.
struct SetLossTerms {
  double ce = 0, l1 = 0, giou = 0;  // already divided by the batch normalisers
  std::vector<int> match;           // per target, the query it is matched to
  double dn = 0;                    // TrainImage: the denoising loss of every layer
};


// The sigmoid focal loss of one logit against target t ∈ {0, 1} and its
// derivative in the logit.
inline double FocalTerm(double x, bool t, double alpha, double gamma, double* dx) {
  const double p = Sigmoid(x);
  // log p and log(1 − p) from the logit, exact far into the tails.
  const double logp = x >= 0 ? -std::log1p(std::exp(-x)) : x - std::log1p(std::exp(x));
  const double log1mp = logp - x;
  if (t) {
    const double m = std::pow(1 - p, gamma);
    *dx = alpha * m * (gamma * p * logp - (1 - p));
    return -alpha * m * logp;
  }
  const double m = std::pow(p, gamma);
  *dx = (1 - alpha) * m * (p - gamma * (1 - p) * log1mp);
  return -(1 - alpha) * m * log1mp;
}

template <typename S>
Mat<double> SoftmaxRows(const Mat<S>& logits) {
  Mat<double> prob(logits.rows(), logits.cols());
  for (Eigen::Index q = 0; q < logits.rows(); ++q) {
    double m = -1e300, z = 0;
    for (Eigen::Index k = 0; k < logits.cols(); ++k) m = std::max(m, double(logits(q, k)));
    for (Eigen::Index k = 0; k < logits.cols(); ++k) z += (prob(q, k) = std::exp(double(logits(q, k)) - m));
    prob.row(q) /= z;
  }
  return prob;
}

// The loss of a fixed assignment: row q has class cls[q] (K1 − 1:
// no-object, weighted w.no_object), and each (row, target) pair an L1 and
// a GIoU term against that target's box. `prob` is the softmax of the logits.
// With w.focal, `logits` are the raw scores (prob unused, cls[q] = K: no
// class) and the class loss is the focal loss over every pair, divided by
// num_boxes (ce_norm unused).
template <typename S>
void AssignedLoss(const Mat<double>& prob, const Mat<S>& logits, const Mat<S>& boxes,
                  const std::vector<DetTarget>& targets, const std::vector<int>& cls,
                  const std::vector<std::pair<int, int>>& pairs, const SetLossWeights& w, double ce_norm,
                  double num_boxes, Mat<S>* dlogits, Mat<S>* dboxes, SetLossTerms* out) {
  const int Q = int(logits.rows()), K1 = int(logits.cols());
  dlogits->setZero(Q, K1);
  dboxes->setZero(Q, 4);
  for (int q = 0; q < Q; ++q) {
    if (w.focal) {
      const double s = w.ce / num_boxes;
      for (int k = 0; k < K1; ++k) {
        double dx = 0;
        out->ce += s * FocalTerm(double(logits(q, k)), k == cls[size_t(q)], w.alpha, w.gamma, &dx);
        (*dlogits)(q, k) = S(s * dx);
      }
      continue;
    }
    const double wq = cls[size_t(q)] == K1 - 1 ? w.no_object : 1.0, s = w.ce * wq / ce_norm;
    out->ce += -s * std::log(std::max(prob(q, cls[size_t(q)]), 1e-300));
    for (int k = 0; k < K1; ++k) (*dlogits)(q, k) = S(s * (prob(q, k) - (k == cls[size_t(q)] ? 1.0 : 0.0)));
  }
  for (const auto& [q, t] : pairs) {
    const Box& tc = targets[size_t(t)].cxcywh;
    const Box qc{double(boxes(q, 0)), double(boxes(q, 1)), double(boxes(q, 2)), double(boxes(q, 3))};
    for (int k = 0; k < 4; ++k) {
      const double d = qc[size_t(k)] - tc[size_t(k)];
      out->l1 += w.l1 * std::fabs(d) / num_boxes;
      (*dboxes)(q, k) += S(w.l1 * (d > 0 ? 1 : d < 0 ? -1 : 0) / num_boxes);
    }
    Box da;
    const double g = Giou(CxcywhToXyxy(qc), CxcywhToXyxy(tc), &da);
    out->giou += w.giou * (1 - g) / num_boxes;
    const double s = -w.giou / num_boxes;  // d(1 − GIoU) = −dGIoU
    (*dboxes)(q, 0) += S(s * (da[0] + da[2]));
    (*dboxes)(q, 1) += S(s * (da[1] + da[3]));
    (*dboxes)(q, 2) += S(s * 0.5 * (da[2] - da[0]));
    (*dboxes)(q, 3) += S(s * 0.5 * (da[3] - da[1]));
  }
}

// The matching and loss of one layer: logits (Q, K+1), boxes (Q, 4) cxcywh
// after the sigmoid; writes dlogits and dboxes (same shapes). `ce_norm` is
// the batch's sum of class weights, `num_boxes` its number of targets.
template <typename S>
SetLossTerms SetLoss(const Mat<S>& logits, const Mat<S>& boxes, const std::vector<DetTarget>& targets,
                     const SetLossWeights& w, double ce_norm, double num_boxes, Mat<S>* dlogits, Mat<S>* dboxes) {
  const int Q = int(logits.rows()), K1 = int(logits.cols()), T = int(targets.size());
  ZSNAV_CHECK_LE(T, Q) << "SetLoss(): more targets than queries";
  const Mat<double> prob = w.focal ? Mat<double>() : SoftmaxRows(logits);
  SetLossTerms out;
  if (T > 0) {
    Mat<double> cost(T, Q);
    for (int t = 0; t < T; ++t) {
      const Box tb = CxcywhToXyxy(targets[size_t(t)].cxcywh);
      for (int q = 0; q < Q; ++q) {
        double l1 = 0;
        for (int k = 0; k < 4; ++k) l1 += std::fabs(double(boxes(q, k)) - targets[size_t(t)].cxcywh[size_t(k)]);
        const Box qb =
            CxcywhToXyxy({double(boxes(q, 0)), double(boxes(q, 1)), double(boxes(q, 2)), double(boxes(q, 3))});
        double cls_cost = 0;
        if (w.focal) {  // Deformable DETR's: the focal loss's positive term minus its negative one
          double unused = 0;
          const double x = double(logits(q, targets[size_t(t)].cls));
          cls_cost = FocalTerm(x, true, w.alpha, w.gamma, &unused) - FocalTerm(x, false, w.alpha, w.gamma, &unused);
        } else {
          cls_cost = -prob(q, targets[size_t(t)].cls);
        }
        cost(t, q) = w.cost_class * cls_cost + w.cost_l1 * l1 - w.cost_giou * Giou(qb, tb, nullptr);
      }
    }
    out.match = HungarianMatch(cost);
  }
  std::vector<int> cls(size_t(Q), w.focal ? K1 : K1 - 1);  // no-object, or no class
  std::vector<std::pair<int, int>> pairs;
  for (int t = 0; t < T; ++t) {
    cls[size_t(out.match[size_t(t)])] = targets[size_t(t)].cls;
    pairs.push_back({out.match[size_t(t)], t});
  }
  AssignedLoss(prob, logits, boxes, targets, cls, pairs, w, ce_norm, num_boxes, dlogits, dboxes, &out);
  return out;
}

// The denoising loss of one layer: rows g·T + t (g < groups) reconstruct
// targets[t] (its true class, its box); normalised by groups × the batch's
// boxes for both the cross-entropy and the box terms.
template <typename S>
SetLossTerms DenoiseLoss(const Mat<S>& logits, const Mat<S>& boxes, const std::vector<DetTarget>& targets, int groups,
                         const SetLossWeights& w, double num_boxes, Mat<S>* dlogits, Mat<S>* dboxes) {
  const int T = int(targets.size());
  ZSNAV_CHECK_EQ(logits.rows(), Eigen::Index(groups) * T) << "DenoiseLoss(): rows";
  std::vector<int> cls(size_t(groups * T));
  std::vector<std::pair<int, int>> pairs;
  for (int g = 0; g < groups; ++g)
    for (int t = 0; t < T; ++t) cls[size_t(g * T + t)] = targets[size_t(t)].cls, pairs.push_back({g * T + t, t});
  SetLossTerms out;
  const double norm = double(groups) * num_boxes;
  AssignedLoss(w.focal ? Mat<double>() : SoftmaxRows(logits), logits, boxes, targets, cls, pairs, w, norm, norm,
               dlogits, dboxes, &out);
  return out;
}


}  // namespace zsnav::models
