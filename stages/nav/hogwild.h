// The trainer's moving parts (internal to stages/nav): the shared
// parameters and optimizer every worker pushes to (Shared), one worker's
// environments, network copy and draws (Worker), and the rollout loop each
// worker thread runs (RunWorker, rollout.cc). train.cc starts and stops
// them; run_files.cc saves and restores them.
#pragma once

#include "data/env/reward_shaping.h"

#include <atomic>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <vector>

#include "data/env/episode_sampler.h"
#include "data/env/offline_env.h"
#include "models/nav/nav_net.h"
#include "models/nn/optim.h"
#include "pipeline/rng.h"
#include "stages/nav/nav_world.h"
#include "stages/nav/train.h"

namespace zsnav::stages {

// One worker: its local copy of the network, its environments and draws.
struct Worker {
  int id = 0;
  std::unique_ptr<models::NavNet> net;        // owned; weights pulled from Shared before each rollout
  std::vector<models::Param<float>*> params;  // net's, in visiting order
  std::vector<data::OfflineEnv> envs;
  std::vector<int> prev;       // previous action per environment (-1: none)
  std::vector<float> returns;  // reward so far of the current episode
  std::unique_ptr<models::NavState> state;  // the slots' recurrent / adapted state
  std::unique_ptr<models::NavRollout> rollout, boot;
  std::unique_ptr<data::TrainingEpisodeSampler> sampler;
  std::unique_ptr<NavReader> reader;
  pipeline::Rng rng{0};
  int64_t fixed_next = 0;
  int64_t steps = 0, updates = 0;  // this run
};

// Finished episodes since the last curve row.
struct Window {
  int64_t episodes = 0;
  double reward = 0, success = 0, length = 0;
  double a3c = 0;  // summed over updates
  int64_t updates = 0;
  std::vector<models::NavStat> stats;  // the net's, summed
};

struct Shared {
  const NavWorld* world = nullptr;  // borrowed
  TrainSettings s;
  const TrainOptions* opt = nullptr;  // borrowed
  std::unique_ptr<models::NavNet> net;  // the shared weights
  std::unique_ptr<data::RewardShaping> shaping;  // the model's training reward (null: the default)
  // The longest episode's steps + 1 when the reward uses places (a
  // checkpoint keeps each environment's); 0 otherwise.
  int places_width = 0;
  std::vector<models::Param<float>*> params;
  std::unique_ptr<models::SharedAdam<float>> adam;
  std::atomic<int64_t> steps{0}, episodes{0}, updates{0};
  // Checkpoints and curve rows fall where a worker's rollout crosses a
  // multiple of their interval, decided by that worker (with one worker
  // their steps are those of the run, not of thread timing). A checkpoint
  // pauses the workers between rollouts: the crossing worker sets
  // pause_requested, every worker parks, the main thread saves.
  int64_t log_every = 1, ckpt_every = 1;
  bool checkpoints = false;  // an --out to write
  int64_t next_ckpt = 0;     // under pause_mu
  std::mutex pause_mu;
  std::condition_variable pause_cv;
  bool pause_requested = false;
  int parked = 0;
  int finished = 0;  // under pause_mu
  std::mutex stats_mu;
  Window window;
  int64_t next_log = 0;         // under stats_mu
  std::vector<CurveRow> curve;  // under stats_mu
  double t0 = 0, prior_seconds = 0;  // this run's start; seconds of the rows resumed
  int64_t start_step = 0;
  std::vector<int> kinds;    // target kind of every episode started
  std::vector<int> lengths;  // steps of every episode finished
  // MPI ranks (pipeline::Ranks): each rank's steps count `ranks` times
  // towards the run's, so budget, intervals and labels stay the run's;
  // every `sync_every` steps (and at the end) the ranks average the shared
  // parameters and count their exact steps and episodes (SyncRanks).
  int ranks = 1, rank = 0;
  int64_t sync_every = 0, next_sync = 0;  // under pause_mu
  int64_t local_episodes = 0;  // this rank's since the start (under stats_mu)
  int64_t start_episodes = 0;
  std::atomic<bool> stop{false};
  std::mutex err_mu;
  pipeline::Status error;
};

// Adds the window's row at `step` to the curve (stats_mu held) and
// prints it unless quiet.
void CutCurveRow(Shared* sh, int64_t step);
double NowSeconds();

// Records the first error and stops every worker.
void SetError(Shared* sh, pipeline::Status s);
// A worker thread: rollouts until the budget is spent or stop is set.
void RunWorker(Shared* sh, Worker* w);

}  // namespace zsnav::stages
