// SAVN (Wortsman et al. 2019, "Learning to learn how to learn:
// self-adaptive visual navigation using meta-learning", allenai/savn), on
// the Baseline:
//
//   learned loss  L_φ(X) = ‖TCN(X)‖₂ over the window X (K × (hidden + 6)) of
//                 the last K steps' [h_t ‖ π_t]; the TCN takes the K steps as
//                 channels and convolves along the features, as models/savn.py
//                 does (TemporalConvNet(K, [10, 1], kernel 2): two residual
//                 blocks, dilations 1 and 2, causal, ReLU; no weight norm).
//                 The last block's output has no ReLU: its one channel died
//                 at its first draws on the tiny world (L = 0, no inner step,
//                 no gradient for φ ever), which SAVN's all-weight
//                 adaptation survives through its trunk and this one cannot.
//   inner steps   after every K = `inner_every` steps of an episode, at most
//                 `inner_max` times (SAVN: 6 and 4), the slot's adapted
//                 weights take θ_i ← θ_i − lr ∇_θ L_φ (lr `inner_lr`); at
//                 training and at evaluation (inside Step)
//   outer step    the A3C loss's gradient flows back through every inner step
//                 to the shared θ and to φ (second order): for an inner step
//                 θ' = θ − lr ∇_θ L, G ← G − lr H G and ∂φ −= lr ∂φ(Gᵀ∇_θ L),
//                 both Hessian-vector products from central differences of
//                 the gradient at θ ± εG (as DARTS; in double, ε = 1e-5 / ‖G‖).
//                 φ learns only through this path (SAVN excludes it from the
//                 inner step and has no other loss for it).
//
// What adapts: the actor head (W, b). SAVN adapts every weight; per-slot
// copies of the trunk would turn each of the B slots' batched products into
// B matrix-vector products (the LSTM's alone is 4·hidden × (mix·cells +
// hidden) per slot). The trunk still gets the second-order term through
// the window's h_t (−lr ∂h(Gᵀ∇_θ L), by the same differences) where those
// steps are in the rollout being differentiated; a window that began in an
// earlier rollout passes none to its older steps (truncated, as BPTT is).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "models/baselines/baseline_net.h"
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

struct SavnConfig {
  BaselineConfig policy;
  int inner_every = 6, inner_max = 4;
  double inner_lr = 1e-4;
  int channels = 10;  // the TCN's first block (SAVN: 10)
  int width() const { return policy.hidden + kNumActions; }
};
pipeline::Json SavnConfigToJson(const SavnConfig& c);
pipeline::StatusOr<SavnConfig> SavnConfigFromJson(const pipeline::Json& j, const std::string& where);
pipeline::Json SavnSettingsFor(const std::string& profile);

class SavnNet final : public NavNet {
 public:
  SavnNet(const SavnConfig& c, pipeline::Rng* init);

  std::string name() const override { return "savn"; }
  pipeline::Json ConfigJson() const override { return SavnConfigToJson(c_); }
  NavShape shape() const override { return ShapeOf(c_.policy); }
  std::unique_ptr<NavNet> Clone() const override { return std::make_unique<SavnNet>(*this); }
  void VisitParameters(ParameterVisitor<float>* v) override;

  std::unique_ptr<NavState> NewState(int B) const override;
  void BeginEpisode(int slot, NavState* state) const override;
  // learned_loss (mean over the inner steps taken), inner_rate (inner steps per slot step).
  std::vector<NavStat> TakeStats(NavState* state) const override;
  std::unique_ptr<NavRollout> NewRollout() const override;
  void Begin(int B, int T, NavRollout* r, const NavRollout* same_weights = nullptr) const override;
  void Step(const NavObs& in, NavState* state, Mat<float>* logits, Mat<float>* values, NavRollout* r) const override;
  void Backward(const NavRollout& r, const Mat<float>& dlogits, const Mat<float>& dvalues,
                const std::vector<std::vector<uint8_t>>& resets) override;

  const SavnConfig& config() const { return c_; }
  // A slot's adapted actor (W, b) and its inner steps this episode.
  static void Adapted(const NavState& state, int slot, Mat<float>* w, Mat<float>* b, int* inner);

 private:
  SavnConfig c_;
  BaselineNet<float> policy_;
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
