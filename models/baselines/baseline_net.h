// The paper's Baseline ("we feed the current egocentric RGB image embedding,
// target indicator and the detection results of DETR to LSTM and use A3C"),
// built as the SAVN line's basemodel (allenai/savn models/basemodel.py):
//
//   image   1×1 conv C → img_emb on the backbone map, ReLU
//   target  TI = one-hot over the I known classes + one "unlabeled" slot,
//           concatenated with the target's attribute vector → Linear, ReLU
//   DETR    per known class [f_k^c (d), box (4), score (1)], zeros when
//           absent, flattened → Linear, ReLU
//   action  the previous action, one-hot (zeros at an episode's start) → Linear, ReLU
//   mix     pointwise conv over the cells of [image, target, DETR, action]
//           (the last three tiled over the cells, as SAVN tiles GloVe), ReLU
//   LSTMCell(mix · cells → hidden) → actor (6 logits), critic (1 value)
//
// Tiling a vector and convolving it pointwise equals adding its projection
// to every cell, which is how it is computed here (W_mix = [W_img | W_ctx]).
// The flattened LSTM input is cell-major (cell, channel), a fixed
// permutation of PyTorch's channel-major flatten. SAVN's dropout (0.25)
// after the pointwise conv is not used.
//
// Batched over B environments; one Rollout holds what Backward needs of up
// to T steps, stacked (rows t·B + n), so that every weight gradient is one
// GEMM over the whole rollout.
#pragma once

#include <memory>
#include <vector>

#include "models/nav/nav_net.h"
#include "models/nn/layers.h"
#include "models/nn/lstm.h"
#include "pipeline/json_config.h"
#include "pipeline/status.h"

namespace zsnav::models {

struct BaselineConfig {
  int channels = 512, side = 7;        // the backbone map, C × side × side
  int classes = 20, attributes = 0;    // I known classes; attribute vector length
  int det_dim = 256;                   // the detector's decoder feature width d
  int img_emb = 64, tgt_emb = 64, det_emb = 64, act_emb = 10, mix = 64, hidden = 512;
  // The width of the "detections" input when another module fills it
  // (LWMCM's flattened object-graph embedding F); 0: the DETR rows.
  int det_width = 0;

  int cells() const { return side * side; }
  int map_dim() const { return channels * cells(); }
  int target_dim() const { return classes + 1 + attributes; }
  int det_row() const { return det_dim + 5; }
  int det_input() const { return det_width > 0 ? det_width : classes * det_row(); }
  int ctx_dim() const { return tgt_emb + det_emb + act_emb; }
  int lstm_input() const { return mix * cells(); }
};
pipeline::Json BaselineConfigToJson(const BaselineConfig& c);
// The world's observation sizes a policy of this config reads.
NavShape ShapeOf(const BaselineConfig& c);
// `where` names the source (a checkpoint's path) in errors.
pipeline::StatusOr<BaselineConfig> BaselineConfigFromJson(const pipeline::Json& j, const std::string& where);

template <typename S>
class BaselineNet {
 public:
  // One step's inputs for B environments.
  struct Input {
    const Mat<S>* maps = nullptr;    // (B, C·cells) channel-major
    const Mat<S>* target = nullptr;  // (B, target_dim)
    const Mat<S>* det = nullptr;     // (B, det_input)
    const Mat<S>* prev = nullptr;    // (B, 6)
  };
  // What Backward needs of a rollout, stacked over steps.
  struct Rollout {
    int B = 0, T = 0, steps = 0;
    Mat<S> cells, e1, m;                   // (T·B·cells, C | img_emb | mix)
    Mat<S> target, det, prev, ctx, h;      // (T·B, ...)
    std::vector<typename LSTMCell<S>::Cache> lstm;
    // The LSTM weights as of Begin(), shareable between rollouts of the
    // same weights (a rollout and its bootstrap step).
    std::shared_ptr<const typename LSTMCell<S>::Packed> wt;
  };

  BaselineNet() = default;
  BaselineNet(const BaselineConfig& c, pipeline::Rng* rng)
      : c_(c),
        img(c.channels, c.img_emb, rng),
        tgt(c.target_dim(), c.tgt_emb, rng),
        det(c.det_input(), c.det_emb, rng),
        act(kNumActions, c.act_emb, rng),
        mix(c.img_emb, c.mix, rng),
        ctx(c.ctx_dim(), c.mix, rng, /*bias=*/false),
        lstm(c.lstm_input(), c.hidden, rng),
        actor(c.hidden, kNumActions, rng),
        critic(c.hidden, 1, rng) {
    // SAVN's norm_col_init: each output row of the actor at norm 0.01, of
    // the critic at 1.0 (biases 0).
    for (auto [w, norm] : {std::pair{&actor.weight.value, 0.01}, std::pair{&critic.weight.value, 1.0}})
      for (Eigen::Index r = 0; r < w->rows(); ++r) w->row(r) *= static_cast<S>(norm / w->row(r).norm());
  }
  const BaselineConfig& config() const { return c_; }

  // Sizes the rollout for B environments and up to T steps; steps = 0.
  // The weights must not change until the rollout's last Step(). With
  // `same_weights` (a rollout Begin() saw, or one sharing its weights), the
  // packed LSTM weights are kept: evaluation calls Begin per action.
  void Begin(int B, int T, Rollout* r, const Rollout* same_weights = nullptr) const;

  // Step r->steps of the rollout: (h, c) in, (h, c) out (rows of
  // environments that begin an episode must be zeroed by the caller).
  void Step(const Input& in, Mat<S>* h, Mat<S>* c, Mat<S>* logits, Mat<S>* values, Rollout* r) const;

  // Backward through the r->steps steps: dlogits (steps·B, 6), dvalues
  // (steps·B, 1); resets[t][n] = 1 where environment n began an episode at
  // step t. Accumulates into every parameter's gradient; with `ddet`, also
  // writes the gradient of the "detections" input (steps·B, det_input).
  // `dh_extra` (steps·B, hidden), when given, is added to the gradient of
  // the LSTM's outputs (heads outside this net: SAVN's adapted actor).
  void Backward(const Rollout& r, const Mat<S>& dlogits, const Mat<S>& dvalues,
                const std::vector<std::vector<uint8_t>>& resets, Mat<S>* ddet = nullptr,
                const Mat<S>* dh_extra = nullptr);

  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix) {
    img.VisitParameters(v, Join(prefix, "image"));
    tgt.VisitParameters(v, Join(prefix, "target"));
    det.VisitParameters(v, Join(prefix, "detections"));
    act.VisitParameters(v, Join(prefix, "action"));
    mix.VisitParameters(v, Join(prefix, "mix"));
    ctx.VisitParameters(v, Join(prefix, "mix_context"));
    lstm.VisitParameters(v, Join(prefix, "lstm"));
    actor.VisitParameters(v, Join(prefix, "actor"));
    critic.VisitParameters(v, Join(prefix, "critic"));
  }

 private:
  template <typename Out>
  static void Project(const Linear<S>& l, const Mat<S>& x, Out y) {
    y.noalias() = x * l.weight.Eff().transpose();
    y.rowwise() += l.bias.Eff().row(0);
    y = y.cwiseMax(S(0));
  }
  template <typename X, typename D>
  static void ProjectBackward(Linear<S>* l, const X& x, const D& dy) {
    l->weight.grad.noalias() += dy.transpose() * x;
    l->bias.grad.row(0) += dy.colwise().sum();
  }

  BaselineConfig c_;

 public:
  Linear<S> img, tgt, det, act, mix, ctx;
  LSTMCell<S> lstm;
  Linear<S> actor, critic;
};

// Compiled once, in baseline_net.cc: a change elsewhere does not recompile
// the step and its backward pass.
extern template class BaselineNet<float>;
extern template class BaselineNet<double>;

}  // namespace zsnav::models
