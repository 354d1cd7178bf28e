// The neural-network core's conventions (llm.c style, on Eigen):
//
//  - Activations are row-major matrices Mat<S>: one row per batch item. Image
//    maps are rows of C*H*W values (channel-major, then rows, then columns).
//  - A module has explicit Forward(x, &y, cache) and Backward(dy, cache, &dx):
//    Forward never changes the module; `cache` (may be null) keeps what
//    Backward needs; Backward *accumulates* (+=) into parameter gradients and
//    writes dx (may be null). ZeroGrad() is separate.
//  - Parameters are reached through VisitParameters(ParameterVisitor*), by
//    name ("lstm.w_ih"), for optimizers, checkpoints and gradient checks.
//  - Fast weights: a Param may point at adapted values (θ' = θ − λ∇L, the
//    paper's inner loop) without copying the module; Forward reads Eff().
//  - S is double for gradient checks and float for everything else.
#pragma once

#include <Eigen/Dense>
#include <algorithm>
#include <functional>
#include <string>
#include <vector>

#include "pipeline/check.h"
#include "pipeline/rng.h"

namespace zsnav::models {

template <typename S>
using Mat = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <typename S>
using Vec = Eigen::Matrix<S, 1, Eigen::Dynamic, Eigen::RowMajor>;

template <typename S>
struct Param {
  std::string name;
  Mat<S> value, grad;
  const Mat<S>* fast = nullptr;  // borrowed adapted value; nullptr: use value
  const Mat<S>& Eff() const { return fast ? *fast : value; }
  void Init(std::string n, int rows, int cols) {
    name = std::move(n);
    value = Mat<S>::Zero(rows, cols);
    grad = Mat<S>::Zero(rows, cols);
  }
  void ZeroGrad() { grad.setZero(); }
};

template <typename S>
class ParameterVisitor {
 public:
  virtual ~ParameterVisitor() = default;
  virtual void Visit(Param<S>* p) = 0;
};

// A visitor from a lambda.
template <typename S>
class LambdaVisitor : public ParameterVisitor<S> {
 public:
  explicit LambdaVisitor(std::function<void(Param<S>*)> f) : f_(std::move(f)) {}
  void Visit(Param<S>* p) override { f_(p); }

 private:
  std::function<void(Param<S>*)> f_;
};

// All parameters of a module, in visiting order (borrowed pointers).
template <typename S, typename M>
std::vector<Param<S>*> CollectParams(M* m) {
  std::vector<Param<S>*> out;
  LambdaVisitor<S> v([&](Param<S>* p) { out.push_back(p); });
  m->VisitParameters(&v, "");
  return out;
}

template <typename S, typename M>
void ZeroGrad(M* m) {
  for (auto* p : CollectParams<S>(m)) p->ZeroGrad();
}

// Uniform(-b, b) with b = gain * sqrt(6 / (fan_in + fan_out)) (Glorot), as
// the SAVN line's weights_init does for linear and conv layers.
template <typename S>
void GlorotUniform(Mat<S>* w, int fan_in, int fan_out, pipeline::Rng* rng, double gain = 1.0) {
  const double b = gain * std::sqrt(6.0 / double(fan_in + fan_out));
  for (Eigen::Index i = 0; i < w->size(); ++i) w->data()[i] = static_cast<S>(rng->Uniform(-b, b));
}

// dst = src^T in 32×32 tiles (a plain Eigen transpose between row-major
// matrices reads one operand with a large stride; measured 5x slower at
// the LSTM's 2048×3136).
template <typename S>
void TransposeTiled(const Mat<S>& src, Mat<S>* dst) {
  const Eigen::Index R = src.rows(), C = src.cols(), b = 32;
  dst->resize(C, R);
  for (Eigen::Index i = 0; i < R; i += b)
    for (Eigen::Index j = 0; j < C; j += b) {
      const Eigen::Index bi = std::min(b, R - i), bj = std::min(b, C - j);
      dst->block(j, i, bj, bi) = src.block(i, j, bi, bj).transpose();
    }
}

inline std::string Join(const std::string& prefix, const char* name) {
  return prefix.empty() ? name : prefix + "." + name;
}

// Names and visits a layer's weight and (when non-null) bias.
template <typename S>
void VisitWeightBias(ParameterVisitor<S>* v, const std::string& prefix, Param<S>* weight, Param<S>* bias) {
  weight->name = Join(prefix, "weight");
  v->Visit(weight);
  if (bias) {
    bias->name = Join(prefix, "bias");
    v->Visit(bias);
  }
}

}  // namespace zsnav::models
