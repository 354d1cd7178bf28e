#include "stages/perception/perception_common.h"

#include <opencv2/imgproc.hpp>

#include "data/world/scene.h"
#include "models/perception/augment.h"
#include "models/perception/backbone.h"
#include "pipeline/json_config.h"
#include "pipeline/rng.h"
#include "stages/world/render_context.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;

std::string BackbonePath(const std::string& dir) { return dir + "/backbone.h5"; }
std::string FeaturesPath(const std::string& dir, const std::string& scene) {
  return dir + "/features/" + scene + ".h5";
}
std::string DetectorPath(const std::string& dir) { return dir + "/detector.h5"; }
std::string BuffersPath(const std::string& dir, const std::string& scene) { return dir + "/buffers/" + scene + ".h5"; }

PerceptionShape PerceptionShapeFor(const data::WorldConfig& cfg) {
  const BackboneSettings bs = BackboneFor(cfg);
  pipeline::Rng rng(0);
  const models::Backbone net(
      models::BackboneConfig{bs.input, bs.width, 1, bs.stem_pool, false, false, bs.fine_layer}, &rng);
  return {net.channels(), net.map_side(), DetectorFor(cfg).net.d};
}

Status ResizeFrame(uint8_t* rgb, int H, int W, int side, float* row) {
  if (H == side && W == side) {
    models::Backbone::Preprocess(rgb, side, row);
    return Status::Ok();
  }
  cv::Mat in(H, W, CV_8UC3, rgb), out;
  cv::resize(in, out, cv::Size(side, side), 0, 0, cv::INTER_AREA);
  models::Backbone::Preprocess(out.data, side, row);
  return Status::Ok();
}

Status ReadFrame(const H5File& f, int state, int H, int W, bool mirror, uint8_t* rgb) {
  ZSNAV_RETURN_IF_ERROR(f.ReadBlock("/rgb", hsize_t(state), Dims{1, hsize_t(H), hsize_t(W), 3}, rgb));
  if (mirror) models::MirrorImage(rgb, H, W, 3);
  return Status::Ok();
}

Status LoadFrame(const H5File& f, int state, int H, int W, int side, float* row) {
  std::vector<uint8_t> rgb(size_t(H) * W * 3);
  ZSNAV_RETURN_IF_ERROR(ReadFrame(f, state, H, W, false, rgb.data()));
  return ResizeFrame(rgb.data(), H, W, side, row);
}

StatusOr<Derived> OpenDerived(const std::string& path, const std::string& stage, int64_t schema,
                              const std::string& upstream_path, const std::string& upstream_stage,
                              int64_t upstream_schema) {
  auto info = pipeline::CheckArtifact(path, stage, schema);
  if (!info.ok()) return info.status();
  auto f = H5File::Open(path);
  if (!f.ok()) return f.status();
  auto inputs = f.value().GetAttrString("/", "zsnav_inputs");
  if (!inputs.ok()) return inputs.status();
  std::string made_from;
  try {
    made_from = Json::parse(inputs.value()).value(upstream_stage, std::string());
  } catch (const std::exception& e) {
    return Status::DataError(path + ": zsnav_inputs: expected JSON, found an unreadable value (" + e.what() + ")");
  }
  if (made_from.empty() && !pipeline::FileExists(upstream_path))  // imported
    return Derived{std::move(f.value()), std::move(info.value())};
  auto up = pipeline::CheckArtifact(upstream_path, upstream_stage, upstream_schema);
  if (!up.ok()) return up.status();
  if (made_from != up.value().fingerprint)
    return Status::DataError(path + ": made from " + upstream_stage + " " + (made_from.empty() ? "(none)" : made_from) +
                             ", but the world's " + upstream_path + " is " + up.value().fingerprint + " (settings " +
                             up.value().config_json + "); this file's settings: " + info.value().config_json +
                             ". Rerun its stage (zsnav stage " + stage + ")");
  return Derived{std::move(f.value()), std::move(info.value())};
}

StatusOr<Derived> OpenFeatures(const std::string& dir, const std::string& scene) {
  return OpenDerived(FeaturesPath(dir, scene), "features", kFeaturesSchema, BackbonePath(dir), "backbone",
                     kBackboneSchema);
}

Status MapShape(const H5File& f, int* channels, int* side) {
  auto c = f.GetAttrInt("/", "channels");
  auto s = f.GetAttrInt("/", "map_side");
  if (!c.ok()) return c.status();
  if (!s.ok()) return s.status();
  *channels = int(c.value()), *side = int(s.value());
  return Status::Ok();
}
Status FineMapShape(const H5File& f, int fine_layers, int* channels, int* side) {
  if (!f.HasAttr("/", "fine_channels") || !f.HasAttr("/", "fine_side"))
    return Status::DataError(f.path() + ": attribute fine_channels: expected the finer maps (/fine) that a detector " +
                             "with fine_layers " + std::to_string(fine_layers) +
                             " reads, found none; rerun the features stage (zsnav stage features)");
  auto c = f.GetAttrInt("/", "fine_channels");
  auto s = f.GetAttrInt("/", "fine_side");
  if (!c.ok()) return c.status();
  if (!s.ok()) return s.status();
  *channels = int(c.value()), *side = int(s.value());
  return Status::Ok();
}
Status CheckDetectorInputs(const H5File& f, const models::DetectorConfig& dc) {
  int C = 0, side = 0;
  ZSNAV_RETURN_IF_ERROR(MapShape(f, &C, &side));
  if (C != dc.channels || side != dc.map_side)
    return Status::DataError(f.path() + ": expected maps of " + std::to_string(dc.channels) + "x" +
                             std::to_string(dc.map_side) + "² (the detector's), found " + std::to_string(C) + "x" +
                             std::to_string(side) + "²");
  if (dc.fine_layers == 0) return Status::Ok();
  ZSNAV_RETURN_IF_ERROR(FineMapShape(f, dc.fine_layers, &C, &side));
  if (C != dc.fine_channels || side != dc.fine_side)
    return Status::DataError(f.path() + ": expected finer maps of " + std::to_string(dc.fine_channels) + "x" +
                             std::to_string(dc.fine_side) + "² (the detector's), found " + std::to_string(C) + "x" +
                             std::to_string(side) + "²");
  return Status::Ok();
}
Status ReadDetectorInput(const H5File& f, int state, const models::DetectorConfig& n, float* row) {
  const int64_t coarse = int64_t(n.channels) * n.map_side * n.map_side;
  ZSNAV_RETURN_IF_ERROR(f.ReadBlock("/features", hsize_t(state), Dims{1, hsize_t(coarse)}, row));
  if (n.fine_layers == 0) return Status::Ok();
  const int64_t fine = int64_t(n.fine_channels) * n.fine_side * n.fine_side;
  return f.ReadBlock("/fine", hsize_t(state), Dims{1, hsize_t(fine)}, row + coarse);
}

std::vector<BestQuery> BestPerClass(const models::Detector<float>::Output& o, const models::DetectorConfig& dc) {
  std::vector<BestQuery> best(size_t(dc.classes));
  std::vector<double> p;
  models::Box unused;
  for (int q = 0; q < int(o.logits.back().rows()); ++q) {
    models::detail::QueryOutput(o.logits.back(), o.boxes.back(), q, dc.focal, &p, &unused);
    for (int k = 0; k < dc.classes; ++k)
      if (p[size_t(k)] > best[size_t(k)].score) best[size_t(k)] = {q, p[size_t(k)]};
  }
  return best;
}

Status AddTrainingFrames(const std::string& dir, const data::WorldConfig& cfg, pipeline::Provenance* p) {
  const WorldPaths w{dir};
  for (const auto& spec : data::ListPerceptionTrainingScenes(cfg)) {
    auto fi = pipeline::CheckArtifact(w.frames(spec.name), "render", kFramesSchema);
    if (!fi.ok()) return fi.status();
    p->inputs["frames/" + spec.name] = fi.value().fingerprint;
  }
  return Status::Ok();
}

Status ForEachLabelledFrame(const std::string& dir, const data::WorldConfig& cfg, int split, bool with_perception,
                            std::vector<std::string>* scenes, const std::function<void(const LabelledFrame&)>& fn) {
  WorldPaths w{dir};
  const auto specs = with_perception && split == 0 ? data::ListPerceptionTrainingScenes(cfg) : data::ListScenes(cfg);
  LabelledFrame frame;
  for (const auto& spec : specs) {
    if (spec.split != split) continue;
    auto scene = LoadSceneArtifact(dir, spec.name, nullptr);
    if (!scene.ok()) return scene.status();
    auto ff = H5File::Open(w.frames(spec.name));
    if (!ff.ok()) return ff.status();
    auto st = data::ReadFrameStats(ff.value());
    if (!st.ok()) return st.status();
    const data::FrameStats& fs = st.value();
    frame.scene = static_cast<int>(scenes->size());
    scenes->push_back(spec.name);
    for (int s = 0; s < fs.num_states(); ++s) {
      frame.state = s;
      frame.objects.clear();
      for (int k = fs.inst_offsets[size_t(s)]; k < fs.inst_offsets[size_t(s) + 1]; ++k) {
        const int id = fs.inst_ids[size_t(k)];
        frame.objects.push_back(
            {id, scene.value().instances[size_t(id - 1)].class_id, fs.inst_pixels[size_t(k)], &fs.inst_bbox[size_t(k) * 4]});
      }
      fn(frame);
    }
  }
  return Status::Ok();
}

}  // namespace zsnav::stages
