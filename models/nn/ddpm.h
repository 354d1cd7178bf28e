// DDPM (Ho et al. 2020) for the TFG: the linear β schedule, forward noising
// x_t = sqrt(ᾱ_t) x_0 + sqrt(1 − ᾱ_t) ε, the noise-prediction loss
// ‖ε_θ(x_t, t) − ε‖² (mean), whose gradient w.r.t. the prediction drives
// the denoiser's Backward, and respaced deterministic sampling (DDIM,
// Song et al. 2021, η = 0).
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include "models/nn/losses.h"

namespace zsnav::models {

class DdpmSchedule {
 public:
  explicit DdpmSchedule(int steps = 1000, double beta_start = 1e-4, double beta_end = 0.02) {
    double prod = 1;
    for (int t = 0; t < steps; ++t) {
      const double beta = beta_start + (beta_end - beta_start) * t / std::max(1, steps - 1);
      betas_.push_back(beta);
      prod *= 1 - beta;
      alpha_bar_.push_back(prod);
    }
  }
  // Nichol & Dhariwal's cosine schedule: ᾱ_t = f(t) / f(0), f(t) =
  // cos²((t/T + s) / (1 + s) · π/2), s = 0.008, β_t clipped to 0.999.
  static DdpmSchedule Cosine(int steps) {
    DdpmSchedule d(1);
    d.betas_.clear(), d.alpha_bar_.clear();
    auto f = [&](double t) {
      const double c = std::cos((t / steps + 0.008) / 1.008 * M_PI / 2);
      return c * c;
    };
    double prev = 1;
    for (int t = 0; t < steps; ++t) {
      const double ab = f(t + 1) / f(0);
      const double beta = std::min(0.999, 1 - ab / prev);
      d.betas_.push_back(beta);
      prev = prev * (1 - beta);
      d.alpha_bar_.push_back(prev);
    }
    return d;
  }
  int steps() const { return static_cast<int>(betas_.size()); }
  double beta(int t) const { return betas_[size_t(t)]; }
  double alpha_bar(int t) const { return alpha_bar_[size_t(t)]; }
  // x_t from x_0 and the noise (t in [0, steps)).
  template <typename S>
  Mat<S> Noise(const Mat<S>& x0, const Mat<S>& eps, int t) const {
    const S a = static_cast<S>(std::sqrt(alpha_bar(t))), b = static_cast<S>(std::sqrt(1 - alpha_bar(t)));
    return a * x0 + b * eps;
  }

 private:
  std::vector<double> betas_, alpha_bar_;
};

// `steps` timesteps of [0, T) evenly spaced, descending from T − 1 to 0.
inline std::vector<int> RespacedSteps(int T, int steps) {
  steps = std::max(1, std::min(steps, T));
  std::vector<int> ts;
  for (int i = 0; i < steps; ++i) {
    const int t = steps == 1 ? T - 1 : int(std::lround(double(T - 1) * (steps - 1 - i) / (steps - 1)));
    if (ts.empty() || t != ts.back()) ts.push_back(t);
  }
  return ts;
}

// One DDIM step (η = 0) from x_t (ᾱ_t = ab) to the previous kept step
// (ᾱ = ab_prev; 1 after the last): x̂_0 from the predicted noise, clipped to
// [−1, 1], the noise recomputed from the clipped x̂_0, then
// x = sqrt(ab_prev) x̂_0 + sqrt(1 − ab_prev) ε.
template <typename S>
void DdimStep(Mat<S>* x, const Mat<S>& eps, double ab, double ab_prev) {
  const S sa = S(std::sqrt(ab)), sb = S(std::sqrt(1 - ab));
  Mat<S> x0 = ((*x - sb * eps) / sa).cwiseMax(S(-1)).cwiseMin(S(1));
  Mat<S> e = (*x - sa * x0) / std::max(sb, S(1e-12));
  *x = S(std::sqrt(ab_prev)) * x0 + S(std::sqrt(1 - ab_prev)) * e;
}

// The DDPM training loss on a predicted noise.
template <typename S>
S DdpmLoss(const Mat<S>& predicted_noise, const Mat<S>& noise, Mat<S>* dpred) {
  return MseLoss(predicted_noise, noise, dpred);
}

}  // namespace zsnav::models
