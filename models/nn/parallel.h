// Intra-op parallelism for layers that loop over a batch's images (Conv2d):
// they split the images into contiguous chunks, one per thread. The count
// is per calling thread and per scope (IntraOpThreads), 1 by default, so
// that code which runs its own workers (A3C, the detector stage) is
// unchanged. Results depend on the count only through the order in which
// the chunks' weight gradients are summed (fixed for a fixed count).
#pragma once

#include <algorithm>
#include <thread>
#include <vector>

#include "models/nn/tensor.h"

namespace zsnav::models {

inline int& IntraOpThreadCount() {
  thread_local int n = 1;
  return n;
}

// Sets this thread's intra-op count for the object's lifetime.
class IntraOpThreads {
 public:
  explicit IntraOpThreads(int n) : saved_(IntraOpThreadCount()) { IntraOpThreadCount() = std::max(1, n); }
  ~IntraOpThreads() { IntraOpThreadCount() = saved_; }
  IntraOpThreads(const IntraOpThreads&) = delete;
  IntraOpThreads& operator=(const IntraOpThreads&) = delete;

 private:
  int saved_;
};

// The chunks [begin, end) of n items for `threads` threads: chunk t starts
// at t·n/threads. Runs f(t, begin, end) for each non-empty chunk, chunk 0
// on the calling thread; the others on threads of their own (with an
// intra-op count of 1), joined before returning.
template <typename F>
void ParallelChunks(long n, int threads, F&& f) {
  threads = int(std::max(1L, std::min<long>(threads, n)));
  if (threads == 1) {
    if (n > 0) f(0, 0L, n);
    return;
  }
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t)
    pool.emplace_back([&f, t, n, threads] { f(t, long(t) * n / threads, long(t + 1) * n / threads); });
  f(0, 0L, n / threads);
  for (auto& th : pool) th.join();
}

// Data-parallel copies of a network for a batch split between threads: each
// reads the main parameters' values (fast pointers) and keeps gradients of
// its own; SumGradients sets the main gradients to their sum, in worker
// order (so the bytes depend on the count only).
template <typename Net, typename S = float>
class GradientWorkers {
 public:
  GradientWorkers(const Net& main, const std::vector<Param<S>*>& params, int count)
      : params_(params), nets_(size_t(std::max(1, count)), main) {
    for (auto& net : nets_) {
      worker_params_.push_back(CollectParams<S>(&net));
      for (size_t i = 0; i < params_.size(); ++i) worker_params_.back()[i]->fast = &params_[i]->value;
    }
  }
  GradientWorkers(const GradientWorkers&) = delete;  // the workers' pointers are into nets_
  GradientWorkers& operator=(const GradientWorkers&) = delete;

  int size() const { return int(nets_.size()); }
  Net& operator[](int t) { return nets_[size_t(t)]; }
  // One step over a batch of n rows in contiguous shares: worker t zeroes its
  // gradients and returns f(net, first row, rows, share = rows / n), which
  // weights its loss and gradients by the share; the main gradients become
  // the sum (SumGradients) and the result is the sum of f's, in worker order.
  template <typename F>
  S Step(long n, F&& f) {
    ZSNAV_CHECK(size() <= n) << "GradientWorkers::Step(): " << size() << " workers for " << n << " rows";
    std::vector<S> part(nets_.size(), S(0));
    ParallelChunks(n, size(), [&](int t, long b0, long b1) {
      ZeroGrad<S>(&nets_[size_t(t)]);
      part[size_t(t)] = f(nets_[size_t(t)], b0, b1 - b0, S(b1 - b0) / S(n));
    });
    SumGradients();
    S sum = 0;
    for (S p : part) sum += p;
    return sum;
  }
  void SumGradients() const {
    for (size_t i = 0; i < params_.size(); ++i) {
      params_[i]->grad = worker_params_[0][i]->grad;
      for (size_t t = 1; t < worker_params_.size(); ++t) params_[i]->grad += worker_params_[t][i]->grad;
    }
  }

 private:
  std::vector<Param<S>*> params_;
  std::vector<Net> nets_;
  std::vector<std::vector<Param<S>*>> worker_params_;
};

}  // namespace zsnav::models
