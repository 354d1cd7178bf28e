// The navigation networks by name: the one place the trainer, `select`,
// `evaluate`, `bench train` and checkpoint loading learn of a model.
// Adding an agent is a folder in models/ and one line in registry.cc.
//
// A model's own settings (its layer sizes) are JSON here, read strictly by
// the model itself (unknown keys and out-of-range values are errors naming
// the field); their defaults per profile come from `defaults`, and the
// world's observation sizes (NavShape) are filled in by `make`.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "models/nav/nav_net.h"
#include "pipeline/rng.h"

namespace zsnav::models {

struct NavNetEntry {
  std::string name;     // --model / --agent
  std::string summary;  // one line for --help
  // The model's settings at a profile (tiny | default | paper), as JSON.
  std::function<pipeline::Json(const std::string& profile)> defaults;
  // A fresh net for `shape` with `settings` (defaults merged with
  // overrides), its weights drawn from `init`. `where` names the source.
  std::function<pipeline::StatusOr<std::unique_ptr<NavNet>>(const pipeline::Json& settings, const NavShape& shape,
                                                            pipeline::Rng* init, const std::string& where)>
      make;
  // A net of a checkpoint's model_config (NavNet::ConfigJson(), the shape
  // included), weights unset (the caller reads them).
  std::function<pipeline::StatusOr<std::unique_ptr<NavNet>>(const pipeline::Json& model_config,
                                                            const std::string& where)>
      load;
  // What its nets read beyond the four common inputs (the loaders need it
  // before a net exists), and its default training targets (TrainSettings).
  NavNeeds needs = {};
  std::string targets = "known";
  // The environment's reward during its training by default (a name of
  // data/env/reward_shaping.h; TrainSettings::reward overrides it).
  std::string reward = "sparse";
  // Trains what the model pretrains before its first update (null: none);
  // `log` gets a line of what it reached.
  std::function<pipeline::Status(NavNet* net, const NavPretrainData& data, uint64_t seed, std::string* log)>
      pretrain = nullptr;
};

// nullptr when no model has that name.
const NavNetEntry* FindNavNet(const std::string& name);
// "baseline | ..." for messages.
std::string NavNetNames();
// Adds a model (tests register test-only models). A second entry of the
// same name replaces the first.
void RegisterNavNet(NavNetEntry entry);

// `defaults` with `overrides` applied key by key (nested objects merged);
// an override of a key the defaults lack is kept for the model to refuse.
pipeline::Json MergeSettings(pipeline::Json defaults, const pipeline::Json& overrides);

}  // namespace zsnav::models
