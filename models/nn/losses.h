// Losses, each returning the scalar and writing the gradient of it with
// respect to its inputs (so callers chain Backward()).
#pragma once

#include <cmath>
#include <vector>

#include "models/nn/tensor.h"

namespace zsnav::models {

// Mean over rows of -log softmax(logits)[target].
template <typename S>
S SoftmaxCrossEntropy(const Mat<S>& logits, const std::vector<int>& targets, Mat<S>* dlogits) {
  ZSNAV_CHECK_EQ(size_t(logits.rows()), targets.size()) << "SoftmaxCrossEntropy(): batch";
  const Eigen::Index n = logits.rows();
  S loss = 0;
  dlogits->resize(n, logits.cols());
  for (Eigen::Index i = 0; i < n; ++i) {
    const S m = logits.row(i).maxCoeff();
    Vec<S> e = (logits.row(i).array() - m).exp();
    const S z = e.sum();
    loss += -(logits(i, targets[size_t(i)]) - m - std::log(z));
    dlogits->row(i) = e / z;
    (*dlogits)(i, targets[size_t(i)]) -= S(1);
  }
  *dlogits /= S(n);
  return loss / S(n);
}

// Mean over all entries of BCE(sigmoid(logits), targets), computed stably.
template <typename S>
S BceWithLogits(const Mat<S>& logits, const Mat<S>& targets, Mat<S>* dlogits) {
  const Eigen::Index n = logits.size();
  S loss = 0;
  dlogits->resize(logits.rows(), logits.cols());
  for (Eigen::Index i = 0; i < n; ++i) {
    const S x = logits.data()[i], y = targets.data()[i];
    loss += std::max(x, S(0)) - x * y + std::log1p(std::exp(-std::abs(x)));
    dlogits->data()[i] = (S(1) / (S(1) + std::exp(-x)) - y) / S(n);
  }
  return loss / S(n);
}

template <typename S>
S MseLoss(const Mat<S>& pred, const Mat<S>& target, Mat<S>* dpred) {
  const Mat<S> d = pred - target;
  *dpred = d * (S(2) / S(d.size()));
  return d.squaredNorm() / S(d.size());
}

template <typename S>
S L1Loss(const Mat<S>& pred, const Mat<S>& target, Mat<S>* dpred) {
  const Mat<S> d = pred - target;
  *dpred = d.unaryExpr([](S v) { return v > 0 ? S(1) : v < 0 ? S(-1) : S(0); }) / S(d.size());
  return d.cwiseAbs().sum() / S(d.size());
}

// The A3C loss of a rollout, as the SAVN code line computes it:
//   R = bootstrap; for t = T-1..0: R = r_t + γR, A_t = R − V_t,
//   δ_t = r_t + γ V_{t+1} − V_t (V_T = bootstrap; values detached),
//   gae_t = γτ gae_{t+1} + δ_t,
//   policy = −Σ (log π(a_t) gae_t + β H(π_t)), value = Σ ½ A_t²,
//   loss = policy + ½ value.
struct A3cOptions {
  double gamma = 0.99, tau = 1.0, entropy_beta = 0.01;
};
struct A3cTerms {
  double policy = 0, value = 0, entropy = 0, total = 0;
};
template <typename S>
A3cTerms A3cLoss(const Mat<S>& logits, const Mat<S>& values, const std::vector<int>& actions,
                 const std::vector<S>& rewards, S bootstrap, const A3cOptions& o, Mat<S>* dlogits, Mat<S>* dvalues) {
  const Eigen::Index T = logits.rows(), K = logits.cols();
  ZSNAV_CHECK(values.rows() == T && values.cols() == 1) << "A3cLoss(): values must be (T, 1)";
  ZSNAV_CHECK(size_t(T) == actions.size() && size_t(T) == rewards.size()) << "A3cLoss(): rollout length";
  A3cTerms out;
  dlogits->setZero(T, K);
  dvalues->setZero(T, 1);
  const S g = static_cast<S>(o.gamma), gt = static_cast<S>(o.gamma * o.tau), beta = static_cast<S>(o.entropy_beta);
  S R = bootstrap, gae = 0;
  for (Eigen::Index t = T; t-- > 0;) {
    R = rewards[size_t(t)] + g * R;
    const S adv = R - values(t, 0);
    out.value += 0.5 * double(adv * adv);
    (*dvalues)(t, 0) = S(-0.5) * adv;  // d(½ · ½ A²)/dV
    const S v_next = t + 1 < T ? values(t + 1, 0) : bootstrap;
    gae = gae * gt + rewards[size_t(t)] + g * v_next - values(t, 0);
    const S m = logits.row(t).maxCoeff();
    Vec<S> e = (logits.row(t).array() - m).exp();
    const S z = e.sum();
    Vec<S> p = e / z, logp = (logits.row(t).array() - m - std::log(z)).matrix();
    const S H = -(p.array() * logp.array()).sum();
    out.policy -= double(logp(actions[size_t(t)]) * gae + beta * H);
    out.entropy += double(H);
    for (Eigen::Index k = 0; k < K; ++k) {
      const S onehot = k == actions[size_t(t)] ? S(1) : S(0);
      (*dlogits)(t, k) = -gae * (onehot - p(k)) + beta * p(k) * (logp(k) + H);
    }
  }
  out.total = out.policy + 0.5 * out.value;
  return out;
}

// CCA-SSG (Zhang et al. 2021), as its reference code (hengruizhang98/CCA-SSG):
// each embedding column is standardised over the N nodes (unbiased std),
//   C = Z_A^T Z_B / N,  L = −tr(C) + λ (‖I − Z_A^T Z_A / N‖² + ‖I − Z_B^T Z_B / N‖²).
// λ multiplies the sum of both decorrelation terms (the reference's lambd;
// the paper's η = 1e-3 is used for it). Gradients flow through mean and std.
// Over a block-diagonal stack of many graphs, N counts all their nodes.
template <typename S>
S CcaSsgLoss(const Mat<S>& ha, const Mat<S>& hb, double lambda, Mat<S>* dha, Mat<S>* dhb) {
  ZSNAV_CHECK(ha.rows() == hb.rows() && ha.cols() == hb.cols()) << "CcaSsgLoss(): view shapes";
  const Eigen::Index N = ha.rows(), D = ha.cols();
  ZSNAV_CHECK_GT(N, 1) << "CcaSsgLoss(): needs at least two nodes";
  auto standardise = [&](const Mat<S>& h, Mat<S>* z, Vec<S>* sd) {
    Vec<S> mu = h.colwise().mean();
    *z = h.rowwise() - mu;
    *sd = (z->array().square().colwise().sum() / S(N - 1)).sqrt().matrix();
    for (Eigen::Index j = 0; j < D; ++j) z->col(j) /= (*sd)(j);
  };
  Mat<S> za, zb;
  Vec<S> sa, sb;
  standardise(ha, &za, &sa);
  standardise(hb, &zb, &sb);
  const Mat<S> I = Mat<S>::Identity(D, D);
  const Mat<S> c = za.transpose() * zb / S(N);
  const Mat<S> ma = I - za.transpose() * za / S(N), mb = I - zb.transpose() * zb / S(N);
  const S lam = static_cast<S>(lambda);
  const S loss = -c.trace() + lam * (ma.squaredNorm() + mb.squaredNorm());
  // dL/dZ, then back through the standardisation, column by column.
  Mat<S> gza = -zb / S(N) - lam * S(4) / S(N) * (za * ma);
  Mat<S> gzb = -za / S(N) - lam * S(4) / S(N) * (zb * mb);
  auto back = [&](const Mat<S>& z, const Vec<S>& sd, const Mat<S>& gz, Mat<S>* dh) {
    dh->resize(N, D);
    for (Eigen::Index j = 0; j < D; ++j) {
      const S mg = gz.col(j).mean(), gzz = gz.col(j).dot(z.col(j)) / S(N - 1);
      dh->col(j) = ((gz.col(j).array() - mg - z.col(j).array() * gzz) / sd(j)).matrix();
    }
  };
  back(za, sa, gza, dha);
  back(zb, sb, gzb, dhb);
  return loss;
}

}  // namespace zsnav::models
