// A training run's files, for `zsnav train --out CKPT`, and the one module
// that reads and writes them (train, select, evaluate):
//   CKPT                 the latest checkpoint (parameters, Adam moments,
//                        counters, every worker's environments, slot states
//                        and Rngs): a run resumes from it when it exists
//   CKPT.snapshots/step_<N>.h5  parameters at each checkpoint (zsnav select)
//   CKPT.curves.csv, CKPT.curves.png  learning curves (curves.h)
//   CKPT.best.h5         select's choice on val
// Every file is written to <name>.partial and renamed. Root attributes:
// zsnav_nav_checkpoint_schema, model (a registry name), model_config
// (NavNet::ConfigJson), run (the options a resume must match), gemm,
// world, backbone_fingerprint, detector_fingerprint, step.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "models/nav/nav_net.h"
#include "pipeline/json_config.h"
#include "pipeline/status.h"
#include "stages/nav/nav_world.h"

namespace zsnav::stages {

struct Shared;
struct Worker;

constexpr int64_t kNavCheckpointSchema = 1;

std::string CurvesCsv(const std::string& ckpt);
std::string CurvesPng(const std::string& ckpt);
std::string SnapshotDir(const std::string& ckpt);
std::string SnapshotPath(const std::string& ckpt, int64_t step);
std::string BestPath(const std::string& ckpt);
// Snapshots of a run, in step order.
std::vector<std::string> ListSnapshots(const std::string& ckpt);

// The options a resumed run must share with the saved one.
pipeline::Json RunJson(const Shared& sh, int workers);
// A snapshot and the latest checkpoint (with every worker's state) at the
// shared step count.
pipeline::Status SaveRun(Shared* sh, const std::vector<std::unique_ptr<Worker>>& workers, const pipeline::Json& run);
// Restores parameters, Adam, counters and (with workers_too) the workers
// from `path`; refused (naming both) when it was saved with other options
// or workers. Without workers_too (MPI ranks other than 0) the workers
// start fresh.
pipeline::Status ResumeRun(const std::string& path, Shared* sh, std::vector<std::unique_ptr<Worker>>* workers,
                           const pipeline::Json& run, bool workers_too = true);
// Ok when `ckpt` was trained on the world's perception; else refused or,
// with `restart`, the run's files moved into CKPT.stale-<detector>/.
pipeline::Status CheckRunPerception(const std::string& ckpt, const NavWorld& world, bool restart, bool quiet);

// A trained network loaded from a checkpoint (latest, snapshot or best).
struct LoadedModel {
  std::string model;            // its registry name
  pipeline::Json config;        // model_config
  std::string targets = "known";  // the target kinds it trained on (run's "targets")
  std::string backbone_fingerprint, detector_fingerprint;
  std::string uoi_fingerprint;  // "" unless it read the UOI buffers
  int64_t step = 0;
  std::shared_ptr<models::NavNet> net;  // weights loaded; shared read-only

  std::vector<models::Mat<float>> Params() const;  // copies, in visiting order
};
pipeline::StatusOr<LoadedModel> LoadModel(const std::string& path);

// Refuses a checkpoint trained on another backbone or detector than the
// world's, or of other map/class sizes; the message names both.
pipeline::Status CheckModelFitsWorld(const LoadedModel& m, const std::string& ckpt, const NavWorld& w);

}  // namespace zsnav::stages
