#include "data/world/scene.h"
#include "pipeline/artifact.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

Status RunScenesStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                      const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefuseImported(cfg, "scenes"));
  const data::Catalog& cat = data::Catalog::Embedded();
  WorldPaths paths{dir};
  pipeline::Provenance p;
  p.stage = "scenes";
  p.schema_version = kScenesSchema;
  p.config_json = ScenesConfigJson(cfg);
  p.inputs["catalog"] = cat.hash();
  p.inputs["scene"] = spec.name + "@" + std::to_string(spec.seed);
  const std::string out = paths.scene(spec.name);
  *skipped = !opt.force && pipeline::IsUpToDate(out, p);
  if (*skipped) return Status::Ok();
  data::SceneGenStats stats;
  data::Scene scene = data::GenerateScene(cfg, cat, spec, &stats);
  pipeline::ArtifactWriter w;
  ZSNAV_RETURN_IF_ERROR(w.Open(out, p));
  ZSNAV_RETURN_IF_ERROR(data::WriteScene(&w.file(), "/scene", scene));
  ZSNAV_RETURN_IF_ERROR(w.file().SetAttr("/", "placed", int64_t{stats.placed}));
  ZSNAV_RETURN_IF_ERROR(w.file().SetAttr("/", "dropped", int64_t{stats.dropped}));
  ZSNAV_RETURN_IF_ERROR(w.file().SetAttr("/", "ceres_iterations", int64_t{stats.ceres_iterations}));
  return w.Commit();
}

}  // namespace zsnav::stages
