// The target feature generator (TFG, the paper's G((ρ, AE(ħ)), ζ)): a
// conditional DDPM whose UNet predicts the noise of an image x_t at step t
// given an attribute condition, trained on crops of KNOWN classes and then
// asked for images of unknown and unseen classes from their attribute
// vectors alone. Two conditioning modes (issue 28 item 2):
//  - composable (Liu et al. 2022, Composable Diffusion): each training image
//    is conditioned on ONE of its class's attributes, drawn per step, so
//    ε(x, c_i) learns the score of p(x | c_i); sampling composes them,
//    ε̂ = ε(x, ∅) + Σ_i w (ε(x, c_i) − ε(x, ∅)) over the class's attributes;
//  - joint: one embedding of the whole attribute vector, classifier-free
//    guidance ε̂ = ε(x, ∅) + w (ε(x, c) − ε(x, ∅)).
// Both embed a condition vector (one-hot or the full vector) by the same
// MLP; the null condition ∅ is a learned embedding, used for a fraction of
// training rows. Images are channel-major rows in [−1, 1].
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "models/nn/ddpm.h"
#include "models/nn/unet.h"

namespace zsnav::models {

enum class TfgConditioning { kComposable, kJoint };
const char* TfgConditioningName(TfgConditioning m);
bool ParseTfgConditioning(const std::string& name, TfgConditioning* m);

struct TfgConfig {
  UNetConfig unet;
  int attributes = 39;  // the catalog's attribute count
  int diffusion_steps = 1000;
  TfgConditioning mode = TfgConditioning::kComposable;
  bool cosine = false;        // the cosine ᾱ schedule (else DDPM's linear β)
  bool v_prediction = false;  // the network predicts v = sqrt(ᾱ) ε − sqrt(1 − ᾱ) x_0 (else ε)
};

template <typename S>
class Tfg {
 public:
  struct Cache {
    typename UNet<S>::Cache unet;
    typename Linear<S>::Cache t1, t2, c1, c2;
    typename Activation<S>::Cache ta, ca;
    std::vector<uint8_t> null;
  };
  Tfg(const TfgConfig& c, pipeline::Rng* rng);
  const TfgConfig& config() const { return cfg_; }
  const DdpmSchedule& schedule() const { return schedule_; }
  int image_size() const { return unet_.input_size(); }

  // The network's output for x_t (N, image_size) at steps t (N) under
  // conditions cond (N, attributes), rows with null[i] using ∅: the
  // predicted noise, or v with v_prediction.
  void Predict(const Mat<S>& x, const std::vector<int>& t, const Mat<S>& cond, const std::vector<uint8_t>& null,
               Mat<S>* eps, Cache* c) const;
  // Accumulates parameter gradients from the gradient of the network's output.
  void Backward(const Mat<S>& deps, const Cache& c);

  // The training condition of an image of a class with attribute vector
  // `attrs` (0/1 per attribute): the whole vector (joint) or a one-hot of
  // one of its attributes drawn from rng (composable).
  void TrainingCondition(const uint8_t* attrs, pipeline::Rng* rng, S* row) const;
  // One training batch: x0 (N, image_size) in [−1, 1] and the classes'
  // attribute vectors (N·attributes, row-major); draws t, the noise, the
  // condition and the null rows (each with probability `drop`) from rng,
  // accumulates gradients and returns the mean loss (MSE to ε, or to v).
  S TrainBatch(const Mat<S>& x0, const std::vector<uint8_t>& attrs, double drop, pipeline::Rng* rng);
  // TrainBatch in two halves, so that threads can share a batch: the draws
  // (in TrainBatch's order), then the loss of rows [r0, r0 + n) times
  // `weight` with its gradients (weighted the same) accumulated. Weight n/N
  // on each of a split's parts sums to TrainBatch's loss and gradients.
  struct Batch {
    std::vector<int> t;
    std::vector<uint8_t> null;
    Mat<S> cond, xt, target;
  };
  Batch DrawBatch(const Mat<S>& x0, const std::vector<uint8_t>& attrs, double drop, pipeline::Rng* rng) const;
  S BatchLoss(const Batch& b, Eigen::Index r0, Eigen::Index n, S weight);

  // k images (k, image_size) in [−1, 1] of the class with attribute vector
  // `attrs`: DDIM (η = 0) over `steps` evenly spaced steps, guidance weight
  // w, the initial noise from rng. Nothing of the class but attrs is read.
  Mat<S> Sample(const std::vector<uint8_t>& attrs, int k, int steps, double w, pipeline::Rng* rng) const;
  // The guided noise estimate at one step for a batch of images of one class
  // (what Sample runs; public for tests): the guidance combines the
  // network's outputs; with v_prediction the combined v̂ becomes
  // ε̂ = sqrt(1 − ᾱ) x_t + sqrt(ᾱ) v̂.
  Mat<S> GuidedNoise(const Mat<S>& x, int t, const std::vector<uint8_t>& attrs, double w) const;

  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix);

 private:
  TfgConfig cfg_;
  DdpmSchedule schedule_;
  UNet<S> unet_;
  Linear<S> t1_, t2_, c1_, c2_;
  Param<S> null_;
  Activation<S> act_{Act::kSiLU};
};

extern template class Tfg<float>;
extern template class Tfg<double>;

}  // namespace zsnav::models
