// Navigation learning (the SAVN line's asynchronous A3C) of any registered
// network (models/nav/registry.h): K worker threads share one set of
// parameters (Hogwild) and the shared Adam (AMSGrad, eps 1e-3). Each worker
// steps E environment slots together, so that its network runs batched; a
// slot whose episode ends starts the next one at the following step
// (NavNet::BeginEpisode; no gradient across the boundary). Every `rollout`
// steps a worker forms its own A3C loss, clips its gradient and applies it
// to the shared parameters (rollout.cc).
//
// Episodes come from data::TrainingEpisodeSampler (room types cycled,
// training scenes, horizon-0 starts, targets of the allowed kinds), the
// world's max_steps_train as step limit, reward −0.01 per step and +5 on
// success. The run's files and their resume: run_files.h; settings:
// train_settings.h; curves: curves.h.
//
// A CKPT trained on other perception (the world's backbone or detector was
// retrained since) is refused, naming both; with restart_stale the run's
// files move into CKPT.stale-<its detector fingerprint>/ and training
// starts anew.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "data/store/nav_data.h"
#include "data/world/world_config.h"
#include "pipeline/status.h"
#include "stages/nav/curves.h"
#include "stages/nav/nav_world.h"
#include "stages/nav/run_files.h"
#include "stages/nav/train_settings.h"

namespace zsnav::stages {

// What one `zsnav train` run is asked: where, which model, and optional
// overrides of the profile's TrainSettings (unset: the settings' value).
struct TrainOptions {
  std::string world, model = "baseline", out;
  std::string config;  // a JSON file of TrainSettings overrides ("" none)
  std::optional<int64_t> steps;
  std::optional<int> envs, rollout;
  std::optional<double> lr, clip;
  std::optional<std::string> targets, gemm;
  // Steps between checkpoints / curve rows (unset: the settings' counts).
  std::optional<int64_t> checkpoint_every, log_every;
  uint64_t seed = 1;
  int workers = 2;
  std::string obs = "auto";  // observations: auto | memory | stream (NavWorld's ObsStore)
  bool restart_stale = false;  // a CKPT of other perception: move it aside and start anew (else refused)
  bool quiet = false;
  // Tests: train on these episodes (scene = index among the training
  // scenes), cycled per worker, instead of sampled ones.
  std::vector<data::Episode> episodes;
};

// The profile's settings for opt.model, then opt.config's overrides, then
// the flags'; validated.
pipeline::StatusOr<TrainSettings> ResolveTrainSettings(const data::WorldConfig& cfg, const TrainOptions& opt);

struct TrainReport {
  int64_t start_step = 0, steps = 0, episodes = 0, updates = 0;
  std::vector<int64_t> worker_steps, worker_updates;  // this run's, per worker
  std::vector<int64_t> tensor_updates;                 // shared Adam's step count per tensor
  double seconds = 0, steps_per_s = 0;
  int64_t peak_rss_kb = 0;
  std::vector<CurveRow> curve;
  std::vector<int> kinds_trained;  // target kinds of every episode started (tests: never unseen)
  std::vector<int> lengths;        // steps of every episode finished (tests)
  std::string gemm;                // the precision the run used: fp32 | bf16
};

// Trains on the world's training scenes (--world), resuming from --out.
pipeline::Status Train(const TrainOptions& opt, TrainReport* report);
// The same on scenes already loaded (benchmarks; tests) with resolved
// settings; of `opt` only the run's identity (seed, workers, out, obs,
// episodes, quiet, restart_stale, checkpoint_every, log_every) is read.
pipeline::Status TrainOn(const NavWorld& world, const TrainSettings& s, const TrainOptions& opt, TrainReport* report);

// Peak resident memory of this process (VmHWM), kB; 0 if unknown.
int64_t PeakRssKb();

}  // namespace zsnav::stages
