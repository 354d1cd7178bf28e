// The navigation-network interface every agent implements (the Baseline,
// LWMCM, SP, SAVN, GMAN, test models), and what the trainer, `select`,
// `evaluate`, `bench train` and checkpoints know of a model.
//
// A NavNet is stepped over B environment slots together (one row per slot).
// The caller owns three things and the net says what is in them:
//   NavState    the slots' recurrent state (the Baseline's LSTM h, c) and,
//               for agents that adapt during an episode, each slot's adapted
//               parameters (LWMCM's α_i, β_i; SAVN's fast weights). Kept
//               per slot, beside the shared weights, never inside the net.
//   NavRollout  what Backward needs of up to T steps (the cache).
//   the shared weights, reached by name through VisitParameters.
//
// Episode hooks: BeginEpisode(slot) is called before a slot's first step of
// an episode (zero its recurrent state, reset its adapted parameters to the
// shared ones); EndEpisode(slot) after its last (an agent may record what
// it learned in the episode, or nothing). An agent that adapts inside an
// episode does its inner steps inside Step() on that slot's NavState, from
// what its NavRollout holds of the episode so far; the trainer's outer
// Backward reaches the shared weights through those adapted ones (first
// order by default; SAVN's second-order term is the agent's own business).
//
// Contract (models/nn/tensor.h): Step never changes the shared weights;
// Backward reads the rollout and accumulates (+=) into every parameter's
// gradient. The weights must not change between Begin() and the rollout's
// last Step().
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "models/nn/tensor.h"
#include "pipeline/json_config.h"
#include "pipeline/status.h"

namespace zsnav::models {

constexpr int kNumActions = 6;

// What the world gives every network: its observation sizes.
struct NavShape {
  int channels = 0, side = 0;  // the backbone map, C × side × side
  int classes = 0;             // I known classes
  int attributes = 0;          // attribute vector length
  int det_dim = 0;             // the detector's decoder feature width d

  int cells() const { return side * side; }
  int map_dim() const { return channels * cells(); }
  int target_dim() const { return classes + 1 + attributes; }  // TI ++ attributes
  int det_input() const { return classes * (det_dim + 5); }   // per known class [f_k^c, box, score]
  bool operator==(const NavShape& o) const {
    return channels == o.channels && side == o.side && classes == o.classes && attributes == o.attributes &&
           det_dim == o.det_dim;
  }
  bool operator!=(const NavShape& o) const { return !(*this == o); }
  pipeline::Json ToJson() const;
};

// What a net reads beyond the four inputs every net gets: its registry
// entry's (the loaders need it before a net exists; NavNet::needs() reads
// it there). The trainer and the evaluator fill only what is asked.
struct NavNeeds {
  bool uoi = false;   // NavObs::uoi: the UOI buffers (the world is loaded with them)
  bool pose = false;  // NavObs::pose
  // The training scenes' class co-visibility (data/store/class_prior.h),
  // given to the registry's make() as settings["prior"]: {"classes",
  // "attributes", "seen", "co"}; the net keeps it in its config.
  bool class_prior = false;
};

// What a model pretrains on before its first update (GMAN's generator and
// critic), from the training scenes only: per sample a frame's backbone map
// mean-pooled over its cells and the attribute vector of a KNOWN class in
// view there.
struct NavPretrainData {
  Mat<float> features;    // (N, channels)
  Mat<float> attributes;  // (N, attributes)
  std::vector<int> classes;  // (N) catalog ids
};

// One step's observations of B slots; each pointer is borrowed for the call.
struct NavObs {
  const Mat<float>* maps = nullptr;    // (B, map_dim) channel-major
  const Mat<float>* target = nullptr;  // (B, target_dim)
  const Mat<float>* det = nullptr;     // (B, det_input)
  const Mat<float>* prev = nullptr;    // (B, 6) the previous action one-hot, zeros at an episode's start
  // (B, 1 + det_dim): the UOI's CLS probability and f_t for an unlabeled
  // target at this state; zeros for a known target. Only when needs().uoi.
  const Mat<float>* uoi = nullptr;
  // (B, 4): the agent's x, z (m), yaw (deg; 0 faces +z, 90 +x), horizon
  // (deg, down). Only when needs().pose.
  const Mat<float>* pose = nullptr;
};

// A net's own training figure over some steps (LWMCM's inner losses and
// how often its inner steps ran): the curve shows sum / count per window.
struct NavStat {
  std::string name;
  double sum = 0;
  int64_t count = 0;
};

// `in[prefix + name]` into *m, whose shape it must have (NavState::Import's
// helper; `where` names the checkpoint).
pipeline::Status ImportStateMat(const std::map<std::string, Mat<float>>& in, const std::string& prefix,
                                const std::string& name, const std::string& where, Mat<float>* m);

class NavState {
 public:
  virtual ~NavState() = default;
  virtual int slots() const = 0;
  virtual std::unique_ptr<NavState> Clone() const = 0;  // caller owns the result
  // Every buffer a checkpoint must hold to continue mid-episode, by name
  // (the Baseline: "h", "c"); Import reads back the same names and shapes.
  virtual void Export(std::map<std::string, Mat<float>>* out, const std::string& prefix) const = 0;
  virtual pipeline::Status Import(const std::map<std::string, Mat<float>>& in, const std::string& prefix,
                                  const std::string& where) = 0;
};

class NavRollout {
 public:
  virtual ~NavRollout() = default;
  virtual int steps() const = 0;  // steps taken since Begin()
};

class NavNet {
 public:
  virtual ~NavNet() = default;

  virtual std::string name() const = 0;  // its registry name
  // The whole config, the world's shape included: a checkpoint's
  // model_config, from which the registry's load() rebuilds the net.
  virtual pipeline::Json ConfigJson() const = 0;
  virtual NavShape shape() const = 0;
  NavNeeds needs() const;  // its registry entry's (none for an unregistered net)
  virtual std::unique_ptr<NavNet> Clone() const = 0;  // the same weights; caller owns it
  // Every shared parameter by name, in a fixed order (checkpoints, the
  // optimizer, gradient checks).
  virtual void VisitParameters(ParameterVisitor<float>* v) = 0;
  // The precision of the large products: "fp32" (every model) or another
  // the model supports (the Baseline: "bf16"); an unsupported one is refused.
  virtual pipeline::Status SetGemm(const std::string& gemm);
  virtual std::string gemm() const { return "fp32"; }
  // Multiply-add FLOPs of the matrix products of one environment step in
  // training (forward, weight gradients, needed input gradients); 0 when
  // the model does not count them (`bench train` then prints none).
  virtual double TrainFlopsPerStep() const { return 0; }

  // B slots, zeroed (as after BeginEpisode of each).
  virtual std::unique_ptr<NavState> NewState(int B) const = 0;
  virtual void BeginEpisode(int slot, NavState* state) const = 0;
  virtual void EndEpisode(int /*slot*/, NavState* /*state*/) const {}
  // The figures gathered in `state` since the last call (then zeroed), in a
  // fixed order of names; none for most nets.
  virtual std::vector<NavStat> TakeStats(NavState* /*state*/) const { return {}; }

  virtual std::unique_ptr<NavRollout> NewRollout() const = 0;
  // Sizes `r` for B slots and up to T steps (steps() = 0). With
  // `same_weights` (a rollout begun on these weights, or one sharing them)
  // the net may reuse what it prepared from the weights (packed copies).
  virtual void Begin(int B, int T, NavRollout* r, const NavRollout* same_weights = nullptr) const = 0;
  // Step r->steps(): reads `in` and `state`, updates `state`, writes logits
  // (B, 6) and values (B, 1).
  virtual void Step(const NavObs& in, NavState* state, Mat<float>* logits, Mat<float>* values,
                    NavRollout* r) const = 0;
  // Backward through r.steps() steps: dlogits and dvalues (steps·B, ·),
  // rows t·B + n; resets[t][n] = 1 where slot n began an episode at step t
  // (no gradient crosses it). Accumulates into the parameters' gradients.
  virtual void Backward(const NavRollout& r, const Mat<float>& dlogits, const Mat<float>& dvalues,
                        const std::vector<std::vector<uint8_t>>& resets) = 0;
};

// The parameters of `net` in visiting order (borrowed, owned by the net).
std::vector<Param<float>*> NavParams(NavNet* net);

}  // namespace zsnav::models
