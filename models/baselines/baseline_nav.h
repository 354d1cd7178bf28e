// The paper's Baseline (baseline_net.h) as a NavNet: its slots' state is
// the LSTM's (h, c), zeroed at each episode's start; it adapts nothing
// during an episode.
#pragma once

#include <memory>
#include <string>

#include "models/baselines/baseline_net.h"
#include "models/nav/nav_net.h"

namespace zsnav::models {

// The slots' LSTM (h, c): the whole state of a net that adapts nothing
// during an episode (the Baseline, SP).
struct LstmNavState final : NavState {
  Mat<float> h, c;  // (B, hidden)
  LstmNavState(int B, int hidden) : h(Mat<float>::Zero(B, hidden)), c(Mat<float>::Zero(B, hidden)) {}
  int slots() const override { return int(h.rows()); }
  std::unique_ptr<NavState> Clone() const override { return std::make_unique<LstmNavState>(*this); }
  void Export(std::map<std::string, Mat<float>>* out, const std::string& prefix) const override;
  pipeline::Status Import(const std::map<std::string, Mat<float>>& in, const std::string& prefix,
                          const std::string& where) override;
  void Zero(int slot) { h.row(slot).setZero(), c.row(slot).setZero(); }
};

// Layer sizes at a profile: tiny a small LSTM (64); default LSTM 256;
// paper SAVN's (64-channel embeddings, LSTM 512). JSON of the size fields.
pipeline::Json BaselineSettingsFor(const std::string& profile);

class BaselineNavNet final : public NavNet {
 public:
  explicit BaselineNavNet(BaselineNet<float> net) : net_(std::move(net)) {}

  std::string name() const override { return "baseline"; }
  pipeline::Json ConfigJson() const override { return BaselineConfigToJson(net_.config()); }
  NavShape shape() const override;
  std::unique_ptr<NavNet> Clone() const override { return std::make_unique<BaselineNavNet>(net_); }
  void VisitParameters(ParameterVisitor<float>* v) override { net_.VisitParameters(v, ""); }
  pipeline::Status SetGemm(const std::string& gemm) override;
  std::string gemm() const override { return net_.lstm.bf16_gemm ? "bf16" : "fp32"; }
  double TrainFlopsPerStep() const override;

  std::unique_ptr<NavState> NewState(int B) const override;
  void BeginEpisode(int slot, NavState* state) const override;

  std::unique_ptr<NavRollout> NewRollout() const override;
  void Begin(int B, int T, NavRollout* r, const NavRollout* same_weights) const override;
  void Step(const NavObs& in, NavState* state, Mat<float>* logits, Mat<float>* values,
            NavRollout* r) const override;
  void Backward(const NavRollout& r, const Mat<float>& dlogits, const Mat<float>& dvalues,
                const std::vector<std::vector<uint8_t>>& resets) override;

  BaselineNet<float>& net() { return net_; }
  const BaselineNet<float>& net() const { return net_; }

 private:
  BaselineNet<float> net_;
};

// For a model whose settings hold the Baseline's sizes as a "policy"
// object: the settings with the world's observation sizes filled into it
// (refused when the settings name them).
pipeline::StatusOr<pipeline::Json> WithPolicyShape(const pipeline::Json& settings, const NavShape& shape,
                                                   const std::string& model, const std::string& where);

// A registry make() / load() from a config parser and a net's constructor.
template <typename Net, typename Parse>
pipeline::StatusOr<std::unique_ptr<NavNet>> BuildNavNet(const pipeline::Json& config, const std::string& where,
                                                        Parse parse, pipeline::Rng* init = nullptr) {
  auto c = parse(config, where);
  if (!c.ok()) return c.status();
  pipeline::Rng unset(0);  // load(): the caller reads the weights
  return std::unique_ptr<NavNet>(new Net(c.value(), init ? init : &unset));
}

// The registry's entry points (registry.cc).
pipeline::StatusOr<std::unique_ptr<NavNet>> MakeBaselineNavNet(const pipeline::Json& settings, const NavShape& shape,
                                                              pipeline::Rng* init, const std::string& where);
pipeline::StatusOr<std::unique_ptr<NavNet>> LoadBaselineNavNet(const pipeline::Json& model_config,
                                                              const std::string& where);

}  // namespace zsnav::models
