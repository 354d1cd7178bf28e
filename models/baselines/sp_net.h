// SP (Yang et al. 2018, "Visual semantic navigation using scene priors"),
// as the SAVN repository's models/gcn.py builds it, on the Baseline:
//
//   nodes     the prior's classes (known and unknown classes of the training
//             scenes) and one target node; node j's input is
//             [this frame's per-class detection scores ‖ its attribute
//             vector ‖ target flag] (SAVN: the classifier's scores, tiled,
//             beside GloVe, which we do not have and which would leak the
//             unseen classes' names)
//   edges     classes i, j are related when in view together in at least
//             `min_fraction` of the training states where the rarer of the
//             two is in view (data/store/class_prior.h); self loops; Â
//   GCN       three layers ReLU(Â X W), widths g, g, 1 (SAVN: 1024, 1024, 1)
//   output    the N node scalars → Linear → z (sp_emb), joined to the
//             Baseline's DETR input: the policy reads [DETR rows ‖ z]
//
// The target joins the graph by one rule, for every target: its node is
// linked to the `join_k` prior classes whose attribute vectors are most
// similar to its own (cosine) and to their related classes. A known or an
// unknown target is its own nearest class (its attributes are its class's);
// an unseen class, absent from the prior, joins through its neighbours.
// SAVN embeds the scores and GloVe by two linear maps before W0; those
// compose linearly with W0, so W0 over the concatenation is the same family.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "models/baselines/baseline_net.h"
#include "models/nav/nav_net.h"
#include "models/nn/gcn.h"

namespace zsnav::models {

struct SpConfig {
  BaselineConfig policy;  // its det_width = classes · (det_dim + 5) + sp_emb (derived when 0)
  int gcn_hidden = 32, sp_emb = 32;
  int join_k = 2;
  double min_fraction = 0.05;
  // The prior (from the training scenes; not a setting): catalog ids, their
  // attribute vectors (P, attributes), in-view counts and co-visibility.
  std::vector<int> prior_classes;
  Mat<float> prior_attributes;
  std::vector<int64_t> seen;
  std::vector<std::vector<int64_t>> co;

  int nodes() const { return int(prior_classes.size()) + 1; }
  int node_input() const { return policy.classes + policy.attributes + 1; }
  int det_width() const { return policy.classes * policy.det_row() + sp_emb; }
};
pipeline::Json SpConfigToJson(const SpConfig& c);
pipeline::StatusOr<SpConfig> SpConfigFromJson(const pipeline::Json& j, const std::string& where);
pipeline::Json SpSettingsFor(const std::string& profile);

class SpNet final : public NavNet {
 public:
  SpNet(const SpConfig& c, pipeline::Rng* init);

  std::string name() const override { return "sp"; }
  pipeline::Json ConfigJson() const override { return SpConfigToJson(c_); }
  NavShape shape() const override;
  std::unique_ptr<NavNet> Clone() const override { return std::make_unique<SpNet>(*this); }
  void VisitParameters(ParameterVisitor<float>* v) override;

  std::unique_ptr<NavState> NewState(int B) const override;
  void BeginEpisode(int slot, NavState* state) const override;
  std::unique_ptr<NavRollout> NewRollout() const override;
  void Begin(int B, int T, NavRollout* r, const NavRollout* same_weights = nullptr) const override;
  void Step(const NavObs& in, NavState* state, Mat<float>* logits, Mat<float>* values, NavRollout* r) const override;
  void Backward(const NavRollout& r, const Mat<float>& dlogits, const Mat<float>& dvalues,
                const std::vector<std::vector<uint8_t>>& resets) override;

  const SpConfig& config() const { return c_; }
  // The 0/1 adjacency (N × N, no self loops) of the graph a target with
  // these attributes sees: the prior's edges and the target node's.
  Mat<float> Adjacency(const float* target_attributes) const;

 private:
  SpConfig c_;
  Mat<float> related_;  // (P, P) the prior's edges
  BaselineNet<float> policy_;
  GcnLayer<float> g0_, g1_, g2_;
  Linear<float> out_;
};

pipeline::StatusOr<std::unique_ptr<NavNet>> MakeSpNavNet(const pipeline::Json& settings, const NavShape& shape,
                                                        pipeline::Rng* init, const std::string& where);
pipeline::StatusOr<std::unique_ptr<NavNet>> LoadSpNavNet(const pipeline::Json& model_config,
                                                        const std::string& where);

}  // namespace zsnav::models
