// A trained Baseline as an evaluation agent: its observation looked up in a
// NavWorld from AgentInput (scene, state, target), one LSTM step per action,
// and, as the paper says, "the agent selects an action with the highest
// probability" (greedy: the same checkpoint gives the same episodes).
#pragma once

#include <memory>

#include "models/baselines/baseline_net.h"
#include "models/baselines/simple_agents.h"
#include "stages/nav/nav_world.h"
#include "stages/nav/train.h"

namespace zsnav::stages {

class BaselineAgent : public models::Agent {
 public:
  // `world` is borrowed; its scenes must be the episode file's, in order.
  BaselineAgent(const NavWorld* world, const LoadedModel& m);
  void Reset(uint64_t seed) override;
  int Act(const models::AgentInput& in) override;

 private:
  const NavWorld* world_;
  NavReader reader_;
  models::BaselineNet<float> net_;
  models::BaselineNet<float>::Rollout r_;
  models::Mat<float> maps_, tgt_, det_, prev_, h_, c_, logits_, values_;
  int last_ = -1;
};

// Refuses a checkpoint trained on another backbone or detector than the
// world's, or of other map/class sizes; the message names both.
pipeline::Status CheckModelFitsWorld(const LoadedModel& m, const std::string& ckpt, const NavWorld& w);

}  // namespace zsnav::stages
