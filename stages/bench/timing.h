// Timing helpers of the benchmarks (never used by tests).
#pragma once

#include <algorithm>
#include <chrono>
#include <vector>

namespace zsnav::stages {

// Monotonic seconds.
inline double NowSeconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// Median of `reps` timings of f, in seconds, after one warm-up call.
template <typename Fn>
double MedianSeconds(Fn&& f, int reps) {
  f();
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) {
    const double t0 = NowSeconds();
    f();
    t.push_back(NowSeconds() - t0);
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

}  // namespace zsnav::stages
