// Evaluation: SR and SPL (Anderson et al.; the SAVN line's compute_spl) per
// target kind (known / unknown / unseen / all) and bucket (L>=1, L>=5 where
// L is the shortest path in nodes, the final Done counted), mean and
// standard deviation over seeds.
#pragma once

#include <string>
#include <vector>

#include "data/store/nav_data.h"
#include "data/world/world_config.h"
#include "models/baselines/simple_agents.h"
#include "pipeline/json_config.h"
#include "pipeline/status.h"
#include "stages/nav/nav_world.h"

namespace zsnav::stages {

struct EpisodeResult {
  int kind = 0;
  int lstar = 0;
  int length = 0;  // actions taken, Done included
  bool success = false;
  std::vector<int32_t> states;  // the states visited, the start first (length + 1)
  std::vector<int8_t> actions;  // the actions taken (length)
};

// One row of the table.
struct MetricRow {
  std::string kind, bucket;
  double sr = 0, spl = 0, sr_std = 0, spl_std = 0;  // percent
  int episodes = 0;
};

// SPL of one episode: success * L* / max(L, L*).
double EpisodeSpl(const EpisodeResult& r);
// Rows for kinds {known, unknown, unseen, all} x buckets {L>=1, L>=5} from
// per-seed results (results[seed][episode]); std is the sample std over
// seeds (0 for one seed).
std::vector<MetricRow> Aggregate(const std::vector<std::vector<EpisodeResult>>& results);

// Runs `agent` on the episodes: seed k draws from SplitSeed(k, "eval", i).
std::vector<EpisodeResult> RunEpisodes(const std::vector<data::NavData>& scenes,
                                       const std::vector<data::Episode>& episodes, models::Agent* agent, uint64_t seed);

// Whether `agent` is a registered network (it needs --checkpoint), not
// random or oracle.
bool IsLearnedAgent(const std::string& agent);

struct EvalOptions {
  std::string world, agent = "random", split = "test", out;
  std::string checkpoint;  // a learned agent's trained model
  int seeds = 3;
  std::string obs = "auto";  // observations of a learned agent: auto | memory | stream
  // With a path: every episode's states, actions and outcome per seed
  // (JSON; `zsnav draw` reads it).
  std::string trajectories;
  // The CLS an agent of unlabeled objects reads: its UOI's (uoi) or the
  // ground truth (ground_truth: uoi_buffers_gt/, supplementary Table 2).
  std::string uoi_cls = "uoi";
};

// A split's episodes and the world they run in.
struct Loaded {
  std::vector<data::Episode> list;
  NavWorld world;
};
// The episodes of `split` and the scenes they use, perceived (features and
// buffers loaded) when `perceive` (a learned agent will run). val and test
// are the episode file's fixed lists; train draws max(episodes_per_room_type,
// 50) episodes per room type on the training scenes (the training sampler's
// draws, known and unknown targets, the evaluation step limit, starts with
// L* >= 2 as in val and test) from a seed of the world: the "SR on its
// training scenes" of a run.
pipeline::StatusOr<Loaded> LoadForEvaluation(const std::string& dir, const data::WorldConfig& cfg,
                                             const std::string& split, bool perceive, const std::string& obs = "auto",
                                             UoiSource uoi = UoiSource::kNone);
// Every seed's results of `agent` on the loaded episodes (RunEpisodes).
std::vector<std::vector<EpisodeResult>> EvaluateAgent(const Loaded& l, models::Agent* agent, int seeds);

// Loads the world's episodes and graphs, evaluates, writes the JSON
// (atomically) and returns it; `markdown` receives the printed table.
pipeline::StatusOr<pipeline::Json> Evaluate(const EvalOptions& opt, std::string* markdown);

// `zsnav select`: every snapshot of a training run (CKPT.snapshots/) on the
// val episodes whose target kinds the run trained on (known; known and
// unknown for a known+unknown run: unseen targets never rank), greedy, one
// seed; the best by SR then SPL (the SAVN protocol: choose on val, then
// evaluate that one on test once), copied to CKPT.best.h5. Returns the JSON
// (checkpoints, ranked_by_kinds, best, best_copy); `markdown` gets the
// table and the choice. `threads` snapshots are evaluated at a time (the
// result does not depend on it).
pipeline::StatusOr<pipeline::Json> SelectCheckpoint(const std::string& world, const std::string& ckpt,
                                                    std::string* markdown, const std::string& obs = "auto",
                                                    int threads = 2);

std::string MarkdownTable(const std::string& agent, const std::vector<MetricRow>& rows);
// The result JSON `zsnav evaluate --out` writes (rows, every episode's outcome).
pipeline::Json ResultJson(const EvalOptions& opt, const data::WorldConfig& cfg, const std::vector<MetricRow>& rows,
                          const std::vector<std::vector<EpisodeResult>>& results, const Loaded& l);

}  // namespace zsnav::stages
