// SAVN (Wortsman et al. 2019, "Learning to learn how to learn:
// self-adaptive visual navigation using meta-learning", allenai/savn): the
// Baseline whose actor adapts during each episode (adaptive_actor.h: every
// K = 6 steps, at most 4 times; second order through the inner steps) on
// SAVN's learned loss
//
//   L_φ(X) = ‖TCN(X)‖₂ over the window X (K × (hidden + 6)) of the last K
//   steps' [h_t ‖ π_t]; the TCN takes the K steps as channels and convolves
//   along the features, as models/savn.py does (TemporalConvNet(K, [10, 1],
//   kernel 2): two residual blocks, dilations 1 and 2, causal, ReLU; no
//   weight norm). The last block's output has no ReLU: its one channel died
//   at its first draws on the tiny world (L = 0, no inner step, no gradient
//   for φ ever), which SAVN's all-weight adaptation survives through its
//   trunk and this one cannot.
//
// φ learns only through the second-order path (SAVN excludes it from the
// inner step and has no other loss for it).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "models/baselines/adaptive_actor.h"
#include "models/nav/nav_net.h"
#include "models/nn/conv1d.h"

namespace zsnav::models {

// SAVN's TCN learned loss over K × width windows.
template <typename S>
class LearnedLoss {
 public:
  LearnedLoss() = default;
  LearnedLoss(int steps, int width, pipeline::Rng* rng);
  // L_φ of one window x (steps, width); writes dL/dx and accumulates into
  // φ's gradients.
  S Loss(const Mat<S>& x, Mat<S>* dx);
  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix);
  std::vector<Param<S>*> params();
  // The same loss in another precision (the second-order differences run in double).
  template <typename T>
  void CopyTo(LearnedLoss<T>* out) const;

  int steps = 0, width = 0;
  // block 1 (K → 10, dilation 1), block 2 (10 → 1, dilation 2); each: conv a,
  // conv b, the 1×1 residual projection.
  TemporalConv1d<S> a1, b1, r1, a2, b2, r2;
};

struct SavnConfig : AdaptiveConfig {
  int width() const { return policy.hidden + kNumActions; }
};
pipeline::Json SavnConfigToJson(const SavnConfig& c);
pipeline::StatusOr<SavnConfig> SavnConfigFromJson(const pipeline::Json& j, const std::string& where);
pipeline::Json SavnSettingsFor(const std::string& profile);

class SavnNet final : public AdaptiveActorNet {
 public:
  SavnNet(const SavnConfig& c, pipeline::Rng* init);

  std::string name() const override { return "savn"; }
  pipeline::Json ConfigJson() const override;
  std::unique_ptr<NavNet> Clone() const override { return std::make_unique<SavnNet>(*this); }
  void VisitParameters(ParameterVisitor<float>* v) override;

 protected:
  double InnerLoss(const Mat<double>& target, const Mat<double>& h, const Mat<double>& w, const Mat<double>& b,
                   Mat<double>* dw, Mat<double>* db, Mat<double>* dh, std::vector<Mat<double>>* dphi) const override;
  std::vector<const Param<float>*> InnerParams() const override;

 private:
  LearnedLoss<float> loss_;
};

// The inner loss of a window of hidden states (K, hidden) at actor (W, b):
// L_φ([h ‖ softmax(h Wᵀ + b)]); its gradients in θ into *dw, *db, in h
// into *dh when given (φ's into `phi`).
template <typename S>
S InnerLoss(LearnedLoss<S>* phi, const Mat<S>& h, const Mat<S>& w, const Mat<S>& b, Mat<S>* dw, Mat<S>* db,
            Mat<S>* dh = nullptr);

pipeline::StatusOr<std::unique_ptr<NavNet>> MakeSavnNavNet(const pipeline::Json& settings, const NavShape& shape,
                                                          pipeline::Rng* init, const std::string& where);
pipeline::StatusOr<std::unique_ptr<NavNet>> LoadSavnNavNet(const pipeline::Json& model_config,
                                                          const std::string& where);

}  // namespace zsnav::models
