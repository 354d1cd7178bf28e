// Navigation learning (the SAVN line's asynchronous A3C): K worker threads
// share one set of parameters (Hogwild) and the shared Adam (lr 1e-4, eps
// 1e-3, AMSGrad). Each worker steps E environments together, so that its
// network runs batched; an environment whose episode ends starts the next
// one at the following step (its LSTM state zeroed, no gradient across the
// boundary). Every `rollout` steps a worker forms its own A3C loss (GAE
// γ 0.99, τ 1, entropy 0.01; returns cut at episode ends, bootstrapped
// from the critic otherwise), clips its gradient and applies it to the
// shared parameters.
//
// Episodes come from data::TrainingEpisodeSampler (room types cycled,
// training scenes, horizon-0 starts, targets of the allowed kinds), step
// limit 30, reward −0.01 per step and +5 on success.
//
// Files, for --out CKPT:
//   CKPT                 the latest checkpoint (parameters, Adam moments,
//                        counters, every worker's environments and Rngs):
//                        a run resumes from it when it exists
//   CKPT.snapshots/step_<N>.h5  parameters at each checkpoint (zsnav select)
//   CKPT.curves.csv, CKPT.curves.png  learning curves
//
// A CKPT trained on other perception (the world's backbone or detector was
// retrained since) is refused, naming both; with restart_stale the run's
// files (those above and select's CKPT.best.h5) move into
// CKPT.stale-<its detector fingerprint>/ and training starts anew.
#pragma once

#include <string>
#include <vector>

#include "data/store/nav_data.h"
#include "data/world/world_config.h"
#include "models/baselines/baseline_net.h"
#include "pipeline/status.h"
#include "stages/nav/nav_world.h"

namespace zsnav::stages {

struct TrainSettings {
  models::BaselineConfig sizes;  // the world's map and class sizes are filled in at training
  int64_t steps = 0;             // the default budget, environment steps of all workers
  int envs = 8, rollout = 20;
  double lr = 1e-4, clip = 100.0;
};
// tiny: a small LSTM, 300k steps; default: LSTM 256; paper: SAVN's sizes
// (64-channel embeddings, LSTM 512), 6M episodes ≈ 120M steps.
TrainSettings TrainFor(const data::WorldConfig& cfg);

struct TrainOptions {
  std::string world, model = "baseline", out;
  int64_t steps = 0;  // 0: the profile's budget
  uint64_t seed = 1;
  int workers = 2;
  int envs = 0, rollout = 0;  // 0: the profile's
  double lr = 0, clip = 0;    // 0: the profile's
  int64_t checkpoint_every = 0, log_every = 0;  // 0: a tenth, a hundredth of the budget
  std::string targets = "known";  // "known" (the paper's Baseline) or "known+unknown" (its UOT row)
  std::string obs = "auto";       // observations: auto | memory | stream (NavWorld's ObsStore)
  // The LSTM's W_ih products: fp32 | bf16 (bfloat16 operands, float32
  // sums, models/nn/bf16_gemm.h; CPUs with AVX512_BF16). bf16 is faster
  // (bench train, one run: ×1.36 at paper sizes, ×1.15 at default) but
  // not the default: at default, five seeds of each on the default thor
  // world gave bf16 the lower best val SR in four (README).
  std::string gemm = "fp32";
  bool restart_stale = false;  // a CKPT of other perception: move it aside and start anew (else refused)
  bool quiet = false;
  // Tests: train on these episodes (scene = index among the training
  // scenes), cycled per worker, instead of sampled ones.
  std::vector<data::Episode> episodes;
};

struct CurveRow {
  int64_t step = 0, episodes = 0;
  double reward = 0, success = 0, length = 0, seconds = 0;  // window means; success in percent
};

struct TrainReport {
  int64_t start_step = 0, steps = 0, episodes = 0, updates = 0;
  std::vector<int64_t> worker_steps, worker_updates;  // this run's, per worker
  std::vector<int64_t> tensor_updates;                 // shared Adam's step count per tensor
  double seconds = 0, steps_per_s = 0;
  int64_t peak_rss_kb = 0;
  std::vector<CurveRow> curve;
  std::vector<int> kinds_trained;  // target kinds of every episode started (tests: never unseen)
  std::string gemm;                // the precision the run used: fp32 | bf16
};

// Trains on the world's training scenes (--world), resuming from --out.
pipeline::Status Train(const TrainOptions& opt, TrainReport* report);
// The same on scenes already loaded (benchmarks; tests), with the settings
// resolved (opt.steps is the budget).
pipeline::Status TrainOn(const NavWorld& world, const TrainSettings& s, const TrainOptions& opt, TrainReport* report);

// A trained Baseline loaded from a checkpoint (latest or snapshot).
struct LoadedModel {
  std::string model;  // "baseline"
  models::BaselineConfig config;
  std::string backbone_fingerprint, detector_fingerprint;
  int64_t step = 0;
  std::vector<models::Mat<float>> params;  // in BaselineNet's visiting order
};
pipeline::StatusOr<LoadedModel> LoadModel(const std::string& path);

// Snapshots of a run, in step order.
std::vector<std::string> ListSnapshots(const std::string& ckpt);

// Writes the curves as CSV and a PNG plot (reward, success rate, episode
// length against steps), each atomically.
pipeline::Status WriteCurves(const std::string& csv, const std::string& png, const std::vector<CurveRow>& rows);
pipeline::StatusOr<std::vector<CurveRow>> ReadCurves(const std::string& csv);

// Peak resident memory of this process (VmHWM), kB; 0 if unknown.
int64_t PeakRssKb();

}  // namespace zsnav::stages
