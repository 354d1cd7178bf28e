// The trainer's settings: one typed struct, its defaults per profile built
// in ForProfile (the only place a profile decides them), strict JSON in and
// out (unknown keys are errors) and Validate(). `zsnav train --config
// over.json` merges overrides; the CLI's flags override single fields.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "pipeline/json_config.h"
#include "pipeline/status.h"

namespace zsnav::stages {

// Target kinds by TargetKind value: "known", "unknown", "unseen".
constexpr const char* kKindNames[] = {"known", "unknown", "unseen"};
// The kinds a `targets` setting names ("known" or "known+unknown").
std::vector<int> KindsOf(const std::string& targets);

struct TrainSettings {
  std::string model = "baseline";  // a name in models/nav/registry.h
  // The model's own settings (layer sizes), read by the model; the
  // defaults come from its registry entry at the profile.
  pipeline::Json net = pipeline::Json::object();
  int64_t steps = 0;  // the budget, environment steps of all workers
  int envs = 8;       // environments per worker, stepped together
  int rollout = 20;   // steps per update
  double lr = 1e-4;   // shared Adam (AMSGrad, eps 1e-3)
  double clip = 100;  // global gradient-norm clip per update
  int checkpoints = 10;  // checkpoints (and snapshots) over the budget
  int log_points = 100;  // curve rows over the budget
  // Target kinds of the training episodes: "known" (the paper's Baseline
  // and its peers) or "known+unknown" (its UOT row, and LWMCM).
  std::string targets = "known";
  std::string gemm = "fp32";  // the large products' precision (NavNet::SetGemm)
  // The training episodes (data::SamplerRule): the first this many
  // training scenes of each room type (robothor: apartments), 0 all; the
  // step limit, 0 the world's max_steps_train; the start states,
  // "reachable" (any from which the target can be reached) or
  // "within_limit" (L* at most the step limit, so every episode can
  // succeed). Recorded in a run only when not the default.
  // Under mpirun: run steps between the ranks' parameter averages (0: every
  // 8 updates of each worker). Not part of a run: a resume may change it.
  int64_t sync_every = 0;
  int scenes_per_room_type = 0;
  int max_steps = 0;
  std::string starts = "reachable";
  // The training reward (data/env/reward_shaping.h): "sparse" (−0.01 a
  // step, +5 on success), "gman" or "progress" (sparse plus geodesic
  // progress); the model's registry entry gives the default. Recorded in
  // a run only when not the entry's.
  std::string reward = "sparse";
  // Subtracted from the reward of every failed move: 0 on thor, 0.1 on
  // robothor (`family`). Recorded in a run only when not 0.
  double collision_penalty = 0;
  // Added to the reward of every move onto a grid cell the episode has not
  // visited: 0 by default. Recorded in a run only when not 0.
  double new_place_bonus = 0;

  // tiny: 300k steps, lr 3e-3, rollouts of 10; default: 2M steps (robothor
  // 6M), lr 3e-4;
  // paper (and imported worlds): 6M episodes ≈ 120M steps, 64
  // environments per worker, SAVN's lr 1e-4. The model's sizes from its
  // registry entry. Refuses an unknown model.
  // `family`: the world's ("thor" or "robothor").
  static pipeline::StatusOr<TrainSettings> ForProfile(const std::string& profile, const std::string& model,
                                                      const std::string& family = "thor");
  // Overrides on top of *this; unknown keys are errors naming them.
  // "model" cannot change here (the defaults depend on it).
  pipeline::Status MergeJson(const pipeline::Json& j, const std::string& where);
  pipeline::Json ToJson() const;
  // The first field out of range: its name, value and the allowed range.
  bool Validate(std::string* error) const;

  // Steps between checkpoints and between curve rows.
  int64_t checkpoint_every() const;
  int64_t log_every() const;
  // The kinds `targets` names (data::TargetKind values).
  std::vector<int> kinds() const;
  // The non-default episode settings above, as recorded in a run (the
  // reward against the model's registry entry's).
  pipeline::Json EpisodeJson() const;
};

}  // namespace zsnav::stages
