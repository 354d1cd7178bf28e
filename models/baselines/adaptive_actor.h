// The inner loop SAVN and GMAN share, on the Baseline: each slot adapts its
// own copy θ_i of the actor head (W, b) during an episode by SGD on an inner
// loss over a window of its last K steps' hidden states, and the outer A3C
// gradient flows back through every inner step (second order).
//
//   inner steps   after every K = `inner_every` steps of an episode, at most
//                 `inner_max` times, θ_i ← θ_i − lr ∇_θ L(window; θ_i), at
//                 training and at evaluation (inside Step)
//   outer step    for an inner step θ' = θ − lr ∇_θ L: G ← G − lr H G, and
//                 the inner loss's own weights φ and the window's hidden
//                 states h_t get −lr ∂(Gᵀ∇_θ L); the Hessian-vector products
//                 are central differences of the gradient at θ ± εG (as
//                 DARTS does; in double, ‖εG‖ = 1e-5)
//
// Only the actor adapts (the agents adapt every weight): per-slot copies of
// the trunk would turn each batched product of the B slots into B
// matrix-vector products. h_t of a window that began in an earlier rollout
// passes no gradient to those older steps (truncated, as BPTT is).
//
// A subclass says what its inner loss is (InnerLoss, in double), which of
// its weights are φ (InnerParams), and what the policy reads as its
// "detections" input (DetInput: the DETR rows, or more).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "models/baselines/baseline_net.h"
#include "models/nav/nav_net.h"

namespace zsnav::models {

struct AdaptiveConfig {
  BaselineConfig policy;
  int inner_every = 6, inner_max = 4;
  double inner_lr = 1e-4;
};
// The three inner-loop fields into / out of a model's JSON (`where` names it).
void AdaptiveToJson(const AdaptiveConfig& c, pipeline::Json* j);
pipeline::Status AdaptiveFromJson(pipeline::JsonFields* f, AdaptiveConfig* c, const std::string& where);

class AdaptiveActorNet : public NavNet {
 public:
  explicit AdaptiveActorNet(const AdaptiveConfig& c, pipeline::Rng* init) : a_(c), policy_(c.policy, init) {}

  NavShape shape() const override { return ShapeOf(a_.policy); }
  std::unique_ptr<NavState> NewState(int B) const override;
  void BeginEpisode(int slot, NavState* state) const override;
  // inner_loss (mean over the inner steps taken), inner_rate (per slot step).
  std::vector<NavStat> TakeStats(NavState* state) const override;
  std::unique_ptr<NavRollout> NewRollout() const override;
  void Begin(int B, int T, NavRollout* r, const NavRollout* same_weights = nullptr) const override;
  void Step(const NavObs& in, NavState* state, Mat<float>* logits, Mat<float>* values, NavRollout* r) const override;
  void Backward(const NavRollout& r, const Mat<float>& dlogits, const Mat<float>& dvalues,
                const std::vector<std::vector<uint8_t>>& resets) override;

  // A slot's adapted actor (W, b) and its inner steps this episode.
  static void Adapted(const NavState& state, int slot, Mat<float>* w, Mat<float>* b, int* inner);

 protected:
  // L(h, θ) of a window h (K, hidden) at actor (w, b) for a slot seeking
  // `target` (its TI ++ attributes row); writes ∂L/∂w, ∂L/∂b, ∂L/∂h (when
  // non-null) and adds ∂L/∂φ into *dphi (InnerParams' order; when non-null).
  virtual double InnerLoss(const Mat<double>& target, const Mat<double>& h, const Mat<double>& w,
                           const Mat<double>& b, Mat<double>* dw, Mat<double>* db, Mat<double>* dh,
                           std::vector<Mat<double>>* dphi) const = 0;
  // The inner loss's own weights (SAVN's learned loss; none for GMAN).
  virtual std::vector<const Param<float>*> InnerParams() const { return {}; }
  std::vector<Param<float>*> MutableInnerParams();
  // The policy's "detections" input (B, policy.det_input()).
  virtual void DetInput(const NavObs& in, Mat<float>* det) const { *det = *in.det; }

  AdaptiveConfig a_;
  BaselineNet<float> policy_;
};

}  // namespace zsnav::models
