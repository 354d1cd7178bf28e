// Optimizers over a list of parameters (borrowed; must outlive them):
// SGD, Adam with AMSGrad (SAVN's shared Adam: lr 1e-4, β (0.9, 0.999),
// eps 1e-3, amsgrad on), gradient-norm clipping, and fast weights for the
// paper's inner loop. Step() reads p->grad and updates p->value.
//
// Hogwild: Step() takes an optional list of gradients, so that asynchronous
// workers apply their own gradients to the shared parameters without locks
// (as SAVN's SharedAdam does with torch's shared memory).
#pragma once

#include <algorithm>
#include <cmath>
#include <memory>
#include <mutex>
#include <vector>

#include "models/nn/tensor.h"
#include "pipeline/status.h"

namespace zsnav::models {

// Scales all gradients so that their global L2 norm is at most max_norm;
// returns the norm before clipping (non-finite if any gradient is).
template <typename S>
double ClipGradNorm(const std::vector<Param<S>*>& params, double max_norm) {
  double sq = 0;
  for (auto* p : params) sq += double(p->grad.squaredNorm());
  const double norm = std::sqrt(sq);
  if (std::isfinite(norm) && norm > max_norm && norm > 0)
    for (auto* p : params) p->grad *= static_cast<S>(max_norm / norm);
  return norm;
}

// Numerical health (STYLE): Ok when every gradient is finite; otherwise a
// DataError naming the training step and the first parameter (in visiting
// order, so the first module) whose gradient is not.
template <typename S>
pipeline::Status CheckFiniteGradients(const std::vector<Param<S>*>& params, int64_t step) {
  for (auto* p : params)
    if (!p->grad.allFinite())
      return pipeline::Status::DataError("step " + std::to_string(step) + ": non-finite gradient in '" + p->name +
                                         "'. Hint: lower the learning rate or check the inputs of that module.");
  return pipeline::Status::Ok();
}

template <typename S>
class Sgd {
 public:
  Sgd(std::vector<Param<S>*> params, double lr) : params_(std::move(params)), lr_(lr) {}
  void Step() {
    for (auto* p : params_) p->value -= static_cast<S>(lr_) * p->grad;
  }

 private:
  std::vector<Param<S>*> params_;
  double lr_;
};

struct AdamOptions {
  double lr = 1e-4, beta1 = 0.9, beta2 = 0.999, eps = 1e-3;
  bool amsgrad = true;
  // Decoupled weight decay (AdamW, Loshchilov & Hutter; PyTorch's AdamW:
  // θ ← θ·(1 − lr·weight_decay) before the Adam step), on the parameters
  // that are matrices (weights of convolutions and linear layers) only:
  // vectors (biases, BatchNorm's scale and shift) are not decayed.
  double weight_decay = 0;
};

template <typename S>
class Adam {
 public:
  // Moments per parameter: m, v, and the running max of v (AMSGrad).
  struct State {
    Mat<S> m, v, vmax;
  };
  Adam(std::vector<Param<S>*> params, AdamOptions o = {}) : params_(std::move(params)), o_(o) {
    for (auto* p : params_) {
      State s;
      s.m = Mat<S>::Zero(p->value.rows(), p->value.cols());
      s.v = s.m;
      s.vmax = s.m;
      state_.push_back(std::move(s));
    }
  }
  void SetLearningRate(double lr) { o_.lr = lr; }
  // One update with the parameters' own gradients, or `grads` (Hogwild:
  // a worker's gradients applied to the shared parameters).
  void Step(const std::vector<const Mat<S>*>* grads = nullptr) {
    ++step_;
    const double bc1 = 1 - std::pow(o_.beta1, double(step_)), bc2 = 1 - std::pow(o_.beta2, double(step_));
    const S b1 = S(o_.beta1), b2 = S(o_.beta2), lr = S(o_.lr / bc1), eps = S(o_.eps), sb2 = S(std::sqrt(bc2));
    for (size_t i = 0; i < params_.size(); ++i) {
      const Mat<S>& g = grads ? *(*grads)[i] : params_[i]->grad;
      State& s = state_[i];
      Mat<S>& w = params_[i]->value;
      if (o_.weight_decay > 0 && w.rows() > 1 && w.cols() > 1) w *= S(1 - o_.lr * o_.weight_decay);
      s.m = b1 * s.m + (S(1) - b1) * g;
      s.v = b2 * s.v + (S(1) - b2) * g.cwiseProduct(g);
      const Mat<S>* v = &s.v;
      if (o_.amsgrad) {
        s.vmax = s.vmax.cwiseMax(s.v);
        v = &s.vmax;
      }
      // PyTorch's form: θ -= lr/bc1 · m / (sqrt(v)/sqrt(bc2) + eps).
      params_[i]->value.array() -= lr * s.m.array() / (v->array().sqrt() / sb2 + eps);
    }
  }
  int64_t step() const { return step_; }
  void set_step(int64_t s) { step_ = s; }
  std::vector<State>& state() { return state_; }
  const std::vector<Param<S>*>& params() const { return params_; }

 private:
  std::vector<Param<S>*> params_;
  AdamOptions o_;
  std::vector<State> state_;
  int64_t step_ = 0;
};

// Hogwild A3C (SAVN's SharedAdam on threads): one shared set of parameters
// and Adam moments; each worker Pull()s the shared values into its local
// model at the start of a rollout, computes its gradients locally, and
// Push()es them. A per-tensor mutex makes each tensor's update atomic (no
// torn reads, no data race) while workers interleave freely across tensors
// and steps, as in Hogwild; there is no global lock. Per-tensor step
// counters give each tensor its own bias correction, as PyTorch's Adam.
template <typename S>
class SharedAdam {
 public:
  SharedAdam(std::vector<Param<S>*> shared, AdamOptions o = {})
      : shared_(std::move(shared)), o_(o), locks_(shared_.size()) {
    for (auto* p : shared_) {
      typename Adam<S>::State st;
      st.m = Mat<S>::Zero(p->value.rows(), p->value.cols());
      st.v = st.m;
      st.vmax = st.m;
      state_.push_back(std::move(st));
      steps_.push_back(0);
    }
    for (auto& l : locks_) l = std::make_unique<std::mutex>();
  }
  // Copies the shared values into a worker's parameters (same order/shapes).
  void Pull(const std::vector<Param<S>*>& local) {
    for (size_t i = 0; i < shared_.size(); ++i) {
      std::lock_guard<std::mutex> g(*locks_[i]);
      local[i]->value = shared_[i]->value;
    }
  }
  // Applies a worker's gradients to the shared parameters.
  void Push(const std::vector<Param<S>*>& local) {
    for (size_t i = 0; i < shared_.size(); ++i) {
      std::lock_guard<std::mutex> g(*locks_[i]);
      const Mat<S>& grad = local[i]->grad;
      auto& st = state_[i];
      const int64_t t = ++steps_[i];
      const double bc1 = 1 - std::pow(o_.beta1, double(t)), bc2 = 1 - std::pow(o_.beta2, double(t));
      st.m = S(o_.beta1) * st.m + S(1 - o_.beta1) * grad;
      st.v = S(o_.beta2) * st.v + S(1 - o_.beta2) * grad.cwiseProduct(grad);
      const Mat<S>* v = &st.v;
      if (o_.amsgrad) {
        st.vmax = st.vmax.cwiseMax(st.v);
        v = &st.vmax;
      }
      shared_[i]->value.array() -= S(o_.lr / bc1) * st.m.array() / (v->array().sqrt() / S(std::sqrt(bc2)) + S(o_.eps));
    }
  }
  int64_t steps(size_t i) const { return steps_[i]; }
  // Moments and per-tensor step counts (checkpoints; not while workers push).
  std::vector<typename Adam<S>::State>& state() { return state_; }
  std::vector<int64_t>& step_counts() { return steps_; }

 private:
  std::vector<Param<S>*> shared_;
  AdamOptions o_;
  std::vector<typename Adam<S>::State> state_;
  std::vector<int64_t> steps_;
  std::vector<std::unique_ptr<std::mutex>> locks_;
};

// Fast weights: θ' = θ − λ ∇L for a subset of parameters, used by Forward
// through Param::fast without copying any module. Adapt() may be called
// repeatedly (θ'' = θ' − λ ∇L(θ'), with the gradients at θ'); Release()
// returns the module to θ. The outer update is first-order: gradients
// accumulated at θ' are applied to θ by the ordinary optimizer.
template <typename S>
class FastWeights {
 public:
  explicit FastWeights(std::vector<Param<S>*> params) : params_(std::move(params)), adapted_(params_.size()) {}
  ~FastWeights() { Release(); }
  FastWeights(const FastWeights&) = delete;
  FastWeights& operator=(const FastWeights&) = delete;

  // Uses each parameter's current grad, then zeroes it.
  void Adapt(double lr) {
    for (size_t i = 0; i < params_.size(); ++i) {
      Param<S>* p = params_[i];
      Mat<S> next = p->Eff() - static_cast<S>(lr) * p->grad;
      adapted_[i] = std::move(next);
      p->fast = &adapted_[i];
      p->grad.setZero();
    }
  }
  void Release() {
    for (auto* p : params_) p->fast = nullptr;
  }
  const Mat<S>& adapted(size_t i) const { return adapted_[i]; }

 private:
  std::vector<Param<S>*> params_;
  std::vector<Mat<S>> adapted_;
};

// An exponential moving average of parameter values (Polyak averaging, as
// diffusion models are sampled from): after each optimizer step, Update()
// moves the average toward the values with decay min(decay, (1 + n) / (10 + n))
// at the n-th update, so early averages do not remember the initialisation.
// CopyTo() writes the averages into the parameters.
template <typename S>
class WeightAverage {
 public:
  WeightAverage(std::vector<Param<S>*> params, double decay) : params_(std::move(params)), decay_(decay) {
    for (auto* p : params_) avg_.push_back(p->value);
  }
  void Update() {
    const double d = std::min(decay_, (1.0 + double(n_)) / (10.0 + double(n_)));
    ++n_;
    for (size_t i = 0; i < params_.size(); ++i)
      avg_[i] = static_cast<S>(d) * avg_[i] + static_cast<S>(1 - d) * params_[i]->value;
  }
  void CopyTo() const {
    for (size_t i = 0; i < params_.size(); ++i) params_[i]->value = avg_[i];
  }
  const Mat<S>& average(size_t i) const { return avg_[i]; }

 private:
  std::vector<Param<S>*> params_;
  std::vector<Mat<S>> avg_;
  double decay_;
  int64_t n_ = 0;
};

}  // namespace zsnav::models
