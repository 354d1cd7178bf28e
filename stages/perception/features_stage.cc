#include "stages/perception/features_stage.h"

#include <algorithm>

#include "stages/perception/backbone_stage.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::H5File;

Status RunFeaturesStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                        const StageOptions& opt, bool* skipped) {
  return RunFeaturesStage(dir, cfg, spec, FeaturesCarryFineMaps(cfg), opt, skipped);
}

Status RunFeaturesStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec, bool fine,
                        const StageOptions& opt, bool* skipped) {
  WorldPaths w{dir};
  auto bi = pipeline::CheckArtifact(BackbonePath(dir), "backbone", kBackboneSchema);
  if (!bi.ok()) return bi.status();
  auto fi = pipeline::CheckArtifact(w.frames(spec.name), "render", kFramesSchema);
  if (!fi.ok()) return fi.status();
  pipeline::Provenance p;
  p.stage = "features";
  p.schema_version = kFeaturesSchema;
  p.config_json = bi.value().config_json;
  p.inputs["backbone"] = bi.value().fingerprint;
  p.inputs["frames"] = fi.value().fingerprint;
  p.inputs["float16"] = cfg.perception_float16 ? "1" : "0";
  if (fine) p.inputs["fine"] = "1";  // only then: other worlds keep their fingerprints
  const std::string out = FeaturesPath(dir, spec.name);
  *skipped = !opt.force && pipeline::IsUpToDate(out, p);
  if (*skipped) return Status::Ok();

  auto loaded = LoadBackbone(dir);
  if (!loaded.ok()) return loaded.status();
  models::Backbone& net = *loaded.value();
  const int side = net.config().input;

  auto ff = H5File::Open(w.frames(spec.name));
  if (!ff.ok()) return ff.status();
  auto shape = ff.value().Shape<uint8_t>("/rgb");
  if (!shape.ok()) return shape.status();
  const int S = int(shape.value()[0]), H = int(shape.value()[1]), W = int(shape.value()[2]);
  const int C = net.channels(), hw = net.map_side();
  pipeline::ArtifactWriter aw;
  ZSNAV_RETURN_IF_ERROR(aw.Open(out, p));
  pipeline::DatasetOptions o;
  o.chunk = {1, hsize_t(C) * hw * hw};
  o.float16 = cfg.perception_float16;
  ZSNAV_RETURN_IF_ERROR(aw.file().Create<float>("/features", Dims{hsize_t(S), hsize_t(C) * hw * hw}, o));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/features", "layout", std::string("(S, C*h*w) channel-major")));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "channels", int64_t{C}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "map_side", int64_t{hw}));
  const int FC = net.fine_channels(), fs = net.fine_side();
  if (fine) {
    pipeline::DatasetOptions of = o;
    of.chunk = {1, hsize_t(FC) * fs * fs};
    ZSNAV_RETURN_IF_ERROR(aw.file().Create<float>("/fine", Dims{hsize_t(S), hsize_t(FC) * fs * fs}, of));
    ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr(
        "/fine", "layout", "(S, C*h*w) channel-major, layer" + std::to_string(net.config().fine_layer)));
    ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "fine_channels", int64_t{FC}));
    ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "fine_side", int64_t{fs}));
  }
  const int kBlock = 16;
  models::Mat<float> x, maps, fmaps;
  for (int s0 = 0; s0 < S; s0 += kBlock) {
    const int n = std::min(kBlock, S - s0);
    x.resize(n, 3 * side * side);
    for (int k = 0; k < n; ++k) ZSNAV_RETURN_IF_ERROR(LoadFrame(ff.value(), s0 + k, H, W, side, x.row(k).data()));
    net.Features(x, &maps, fine ? &fmaps : nullptr);
    ZSNAV_RETURN_IF_ERROR(
        aw.file().WriteBlock("/features", hsize_t(s0), Dims{hsize_t(n), hsize_t(maps.cols())}, maps.data()));
    if (fine)
      ZSNAV_RETURN_IF_ERROR(
          aw.file().WriteBlock("/fine", hsize_t(s0), Dims{hsize_t(n), hsize_t(fmaps.cols())}, fmaps.data()));
    if (opt.progress) opt.progress->Update(s0 + n, S);
  }
  return aw.Commit();
}

}  // namespace zsnav::stages
