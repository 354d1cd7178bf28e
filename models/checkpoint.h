// Checkpoints in HDF5 (schema 1): the only place in models/ that touches
// files. Layout:
//   /params/<name>          float32 (rows, cols)   every parameter by name
//   /adam/<name>/{m,v,vmax} float32                optimizer moments (optional)
//   /buffers/<name>         float32                non-trained state (optional)
//   attributes: zsnav_checkpoint_schema = 1, adam_step, counters (JSON
//   object of int64), rng (JSON list of the four xoshiro words), zsnav_complete.
// Saving writes <path>.partial and renames. Loading checks every name and
// shape first and changes nothing on error; the message names the
// parameter and both shapes.
#pragma once

#include <functional>
#include <map>
#include <string>

#include "models/nn/optim.h"
#include "pipeline/h5.h"
#include "pipeline/status.h"

namespace zsnav::models {

struct CheckpointExtras {
  std::map<std::string, int64_t> counters;  // epoch, step, episodes, ...
  std::vector<uint64_t> rng_state;          // Rng::state() words, if any
  // Non-trained state by name (BatchNorm running statistics, ...), saved
  // under /buffers/<name>; on load, every name given here is read back
  // (shapes checked) and a missing one is an error.
  std::map<std::string, Mat<float>> buffers;
};

pipeline::Status SaveCheckpoint(const std::string& path, const std::vector<Param<float>*>& params, Adam<float>* adam,
                                const CheckpointExtras& extras);
// The same, with `more` writing the caller's own root attributes (a model's
// config, provenance) before the completion flag.
pipeline::Status SaveCheckpoint(const std::string& path, const std::vector<Param<float>*>& params, Adam<float>* adam,
                                const CheckpointExtras& extras,
                                const std::function<pipeline::Status(pipeline::H5File*)>& more);
pipeline::Status LoadCheckpoint(const std::string& path, const std::vector<Param<float>*>& params, Adam<float>* adam,
                                CheckpointExtras* extras);
// The same inside a file someone else owns (a stage's artifact: the caller
// writes zsnav_complete and renames).
pipeline::Status WriteCheckpoint(pipeline::H5File* file, const std::vector<Param<float>*>& params, Adam<float>* adam,
                                 const CheckpointExtras& extras);
pipeline::Status ReadCheckpoint(const pipeline::H5File& file, const std::vector<Param<float>*>& params,
                                Adam<float>* adam, CheckpointExtras* extras);

}  // namespace zsnav::models
