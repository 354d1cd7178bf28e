#include "models/baselines/simple_agents.h"

namespace zsnav::models {

std::unique_ptr<Agent> MakeSimpleAgent(const std::string& name) {
  if (name == "random") return std::make_unique<RandomAgent>();
  if (name == "oracle") return std::make_unique<OracleAgent>();
  return nullptr;
}

}  // namespace zsnav::models
