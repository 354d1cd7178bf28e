#include "stages/perception/perception_stages.h"

#include "models/nn/parallel.h"
#include "pipeline/progress.h"

namespace zsnav::stages {

Status RunPerception(const std::string& dir, const data::WorldConfig& cfg, bool force) {
  const auto nav = data::ListScenes(cfg), all = data::ListAllScenes(cfg);
  bool skipped = false;
  auto per_scene = [&](const char* name, const std::vector<data::SceneSpec>& specs, auto run) -> Status {
    pipeline::StderrProgress pr(name, "scenes");
    for (size_t i = 0; i < specs.size(); ++i) {
      StageOptions o;
      o.force = force;
      ZSNAV_RETURN_IF_ERROR(run(specs[i], o));
      pr.Update(int64_t(i + 1), int64_t(specs.size()));
    }
    pr.Finish(std::to_string(specs.size()) + " scenes");
    return Status::Ok();
  };
  auto once = [&](const char* name, const char* unit, auto run) -> Status {
    pipeline::StderrProgress pr(name, unit);
    StageOptions o;
    o.force = force;
    o.progress = &pr;
    ZSNAV_RETURN_IF_ERROR(run(o));
    pr.Finish(skipped ? "up to date" : "trained");
    return Status::Ok();
  };
  ZSNAV_RETURN_IF_ERROR(
      once("backbone", "steps", [&](const StageOptions& o) { return RunBackboneStage(dir, cfg, o, &skipped); }));
  {
    // One process, scene after scene: the convolutions split each block of
    // frames between the cores (world.mk runs one scene per core instead).
    // Inference, so the bytes do not depend on the count.
    models::IntraOpThreads threads(BackboneFor(cfg).threads);
    ZSNAV_RETURN_IF_ERROR(per_scene("features", all, [&](const data::SceneSpec& s, const StageOptions& o) {
      return RunFeaturesStage(dir, cfg, s, o, &skipped);
    }));
  }
  ZSNAV_RETURN_IF_ERROR(
      once("detector", "steps", [&](const StageOptions& o) { return RunDetectorStage(dir, cfg, o, &skipped); }));
  return per_scene("buffers", nav, [&](const data::SceneSpec& s, const StageOptions& o) {
    return RunBuffersStage(dir, cfg, s, o, &skipped);
  });
}

}  // namespace zsnav::stages
