// GMAN (Zhang et al. 2022, "Generative meta-adversarial network for unseen
// object navigation", sx-zhang/GMAN), on the Baseline with SAVN's inner loop
// (adaptive_actor.h, windows of 20 steps as its num_steps):
//
//   generator G   fc1 [z ‖ a] → LeakyReLU(0.2) → fc2 → a visual feature of
//                 the backbone's width (a frame's mean-pooled map); at
//                 navigation z = 0, as its code fixes the noise
//   critic D      fc1 [x ‖ a] → LeakyReLU(0.2) → fc2 → 1. GMAN's critic
//                 reads x alone; with z fixed, nothing would then make G(a)
//                 depend on a, so here it is conditional (f-CLSWGAN's)
//   pretraining   WGAN-GP (critic steps 5 per generator step, λ 10, Adam
//                 1e-4, β (0.5, 0.999)) on the training scenes' frames with a
//                 KNOWN class in view, the class's attributes as a; run by
//                 `train` before the first update; then frozen (they stay
//                 parameters, so checkpoints hold them, and get no gradient)
//   policy        the Baseline with G(0, a) beside the DETR rows (GMAN tiles
//                 its embedding into the pointwise convolution)
//   inner loss    GMAN's learned_loss: L = ‖Σ_t π_t · (−D(G(0, a), a))‖₂ over
//                 the window: the critic's verdict on the imagined target
//                 weights the action distribution
//   reward        its shaping (data/env/reward_shaping.h, "gman")
//
// GMAN's attribute-in-view embedding (45 × 49 linear stack over the
// attributes of the objects in view) is not built.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "models/baselines/adaptive_actor.h"
#include "models/nn/layers.h"

namespace zsnav::models {

// G and D with WGAN-GP's losses (batches as rows).
template <typename S>
struct GmanGan {
  GmanGan() = default;
  GmanGan(int attributes, int feature, int gen_hidden, int critic_hidden, pipeline::Rng* rng);
  int A = 0, C = 0;
  Linear<S> g1, g2, d1, d2;

  // G([z ‖ a]) (N, C); with a cache for GeneratorBackward.
  struct GenCache {
    typename Linear<S>::Cache c1, c2;
    Mat<S> pre;
  };
  void Generate(const Mat<S>& z, const Mat<S>& a, Mat<S>* x, GenCache* cache) const;
  void GeneratorBackward(const Mat<S>& dx, const GenCache& cache);
  // D([x ‖ a]) (N, 1); dx (N, C) when non-null; accumulates D's gradients
  // only when `grads` (the generator step reads D without training it).
  void Critic(const Mat<S>& x, const Mat<S>& a, Mat<S>* d) const;
  void CriticBackward(const Mat<S>& x, const Mat<S>& a, const Mat<S>& dd, Mat<S>* dx, bool grads);
  // mean D(fake) − mean D(real) + λ mean (‖∇_x D(x̂)‖ − 1)², x̂ = α real +
  // (1 − α) fake; accumulates D's gradients (the penalty's exactly: D is
  // piecewise linear in its weights' products).
  S CriticLoss(const Mat<S>& real, const Mat<S>& fake, const Mat<S>& a, const Mat<S>& alpha, double lambda);
  // −mean D(G(z, a), a); accumulates G's gradients.
  S GeneratorLoss(const Mat<S>& z, const Mat<S>& a);
  void VisitGenerator(ParameterVisitor<S>* v, const std::string& p);
  void VisitCritic(ParameterVisitor<S>* v, const std::string& p);
};

struct GmanConfig : AdaptiveConfig {
  int gen_hidden = 256, critic_hidden = 256;
  int gan_steps = 2000, gan_batch = 64;
  double gan_lr = 1e-4, gp = 10;
  int feature() const { return policy.channels; }
  int det_width() const { return policy.classes * policy.det_row() + feature(); }
};
pipeline::Json GmanConfigToJson(const GmanConfig& c);
pipeline::StatusOr<GmanConfig> GmanConfigFromJson(const pipeline::Json& j, const std::string& where);
pipeline::Json GmanSettingsFor(const std::string& profile);

struct GanReport {
  double critic_loss = 0, generator_loss = 0;  // means over the last tenth of the steps
  int samples = 0, classes = 0;
  // Of the classes, those whose G(0, a) lies nearest their own frames' mean
  // feature (among every class's mean): does G tell the classes apart?
  int nearest_own = 0;
};

class GmanNet final : public AdaptiveActorNet {
 public:
  GmanNet(const GmanConfig& c, pipeline::Rng* init);

  std::string name() const override { return "gman"; }
  pipeline::Json ConfigJson() const override { return GmanConfigToJson(c_); }
  std::unique_ptr<NavNet> Clone() const override { return std::make_unique<GmanNet>(*this); }
  void VisitParameters(ParameterVisitor<float>* v) override;

  // WGAN-GP on `data` (its known-class frames), seeded; G and D only.
  pipeline::StatusOr<GanReport> PretrainGan(const NavPretrainData& data, uint64_t seed);
  // G(0, a) for attribute rows a (N, A).
  Mat<float> Imagine(const Mat<float>& a) const;
  const GmanGan<float>& gan() const { return gan_; }
  const GmanConfig& config() const { return c_; }

 protected:
  double InnerLoss(const Mat<double>& target, const Mat<double>& h, const Mat<double>& w, const Mat<double>& b,
                   Mat<double>* dw, Mat<double>* db, Mat<double>* dh, std::vector<Mat<double>>* dphi) const override;
  void DetInput(const NavObs& in, Mat<float>* det) const override;

 private:
  GmanConfig c_;
  GmanGan<float> gan_;
};

pipeline::StatusOr<std::unique_ptr<NavNet>> MakeGmanNavNet(const pipeline::Json& settings, const NavShape& shape,
                                                          pipeline::Rng* init, const std::string& where);
pipeline::StatusOr<std::unique_ptr<NavNet>> LoadGmanNavNet(const pipeline::Json& model_config,
                                                          const std::string& where);
pipeline::Status PretrainGmanNavNet(NavNet* net, const NavPretrainData& data, uint64_t seed, std::string* log);

extern template struct GmanGan<float>;
extern template struct GmanGan<double>;

}  // namespace zsnav::models
