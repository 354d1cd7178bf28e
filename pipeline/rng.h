// Deterministic randomness (Madrona's split_i, EnvPool's seed + env_id):
// every unit of work draws from Rng(SplitSeed(root, tag, item)). There is
// no global generator. The generator and its helpers are written here (not
// <random>'s distributions) so that the same seed gives the same draws with
// every standard library.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <string_view>
#include <vector>

#include "pipeline/check.h"
#include "pipeline/hash.h"

namespace zsnav::pipeline {

inline uint64_t SplitMix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// Seed of one item of one stage: independent streams for (tag, item).
inline uint64_t SplitSeed(uint64_t root, std::string_view tag, uint64_t item) {
  return SplitMix64(SplitMix64(root ^ Fnv1a(tag)) + item);
}

// xoshiro256** seeded through SplitMix64.
class Rng {
 public:
  explicit Rng(uint64_t seed) {
    for (auto& s : s_) s = seed = SplitMix64(seed);
  }
  uint64_t Next() {
    const uint64_t r = Rotl(s_[1] * 5, 7) * 9;
    const uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = Rotl(s_[3], 45);
    return r;
  }
  // Uniform in [0, 1).
  double Uniform() { return static_cast<double>(Next() >> 11) * (1.0 / 9007199254740992.0); }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // Uniform integer in [0, n); n > 0.
  uint64_t Below(uint64_t n) { return static_cast<uint64_t>(Uniform() * static_cast<double>(n)) % n; }
  bool Bernoulli(double p) { return Uniform() < p; }
  double Normal() {  // Box-Muller, one value per call.
    double u = Uniform();
    if (u < 1e-300) u = 1e-300;
    return std::sqrt(-2.0 * std::log(u)) * std::cos(6.283185307179586 * Uniform());
  }
  const uint64_t* state() const { return s_; }
  // Restores a state saved from state() (checkpoints).
  static Rng FromState(const uint64_t w[4]) {
    Rng r(0);
    for (int i = 0; i < 4; ++i) r.s_[i] = w[i];
    return r;
  }

 private:
  static uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  uint64_t s_[4];
};

// Draws index i with probability w[i] / Σ w (weights ≥ 0, Σ w > 0): one
// Uniform per draw, a binary search on the cumulative weights. A weight of
// 0 is never drawn.
class WeightedIndex {
 public:
  explicit WeightedIndex(const std::vector<double>& w) : cum_(w.size()) {
    ZSNAV_CHECK(!w.empty()) << "WeightedIndex: no weights";
    for (double v : w) ZSNAV_CHECK(v >= 0 && std::isfinite(v)) << "WeightedIndex: weight " << v;
    std::partial_sum(w.begin(), w.end(), cum_.begin());
    ZSNAV_CHECK(cum_.back() > 0) << "WeightedIndex: the weights sum to 0";
    while (w[last_] == 0) --last_;
  }
  // u · Σ w can round up to Σ w itself; that draw goes to the last index
  // of positive weight.
  size_t operator()(Rng* rng) const {
    const auto it = std::upper_bound(cum_.begin(), cum_.end(), rng->Uniform() * cum_.back());
    return std::min(size_t(it - cum_.begin()), last_);
  }
  double total() const { return cum_.back(); }

 private:
  std::vector<double> cum_;
  size_t last_ = cum_.size() - 1;
};

}  // namespace zsnav::pipeline
