// The paper's Random policy ("the agent will randomly walk and stop in the
// scene") and an Oracle that follows the shortest path (our correctness
// check of graphs, visibility and metrics: it must score SR 100 / SPL 100).
//
// Agents see only what the environment hands them in AgentInput; models/
// knows nothing of worlds or files.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "pipeline/rng.h"

namespace zsnav::models {

struct AgentInput {
  int step = 0;
  // Where the agent is: the scene (index into the episode file's scene
  // list), its state and the episode's target class. Learned agents look
  // their observation up from these (features, detections, target
  // indicator); the simple agents ignore them.
  int scene = 0, state = 0, target_class = 0;
  // The shortest-path action (0..5), given to the Oracle only; -1 otherwise.
  int optimal_action = -1;
};

class Agent {
 public:
  virtual ~Agent() = default;
  // A new episode; `seed` is tied to (evaluation seed, episode index).
  virtual void Reset(uint64_t seed) = 0;
  virtual int Act(const AgentInput& in) = 0;
  virtual bool needs_oracle() const { return false; }
};

// Uniform over the six actions, Done included.
class RandomAgent : public Agent {
 public:
  void Reset(uint64_t seed) override { rng_ = pipeline::Rng(seed); }
  int Act(const AgentInput&) override { return static_cast<int>(rng_.Below(6)); }

 private:
  pipeline::Rng rng_{0};
};

class OracleAgent : public Agent {
 public:
  void Reset(uint64_t) override {}
  int Act(const AgentInput& in) override { return in.optimal_action < 0 ? 5 : in.optimal_action; }
  bool needs_oracle() const override { return true; }
};

// "random" | "oracle"; nullptr for other names.
std::unique_ptr<Agent> MakeSimpleAgent(const std::string& name);

}  // namespace zsnav::models
