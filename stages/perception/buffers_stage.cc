#include "stages/perception/buffers_stage.h"

#include <algorithm>

#include "data/render/renderer.h"
#include "data/store/object_buffers.h"
#include "graph/state_graph.h"
#include "pipeline/json_config.h"
#include "stages/perception/detector_stage.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;

namespace {

data::AgentPose PoseOf(const data::FrameStats& st, int s) {
  const int32_t* q = &st.states[size_t(s) * 4];
  data::AgentPose p;
  p.x = float(st.grid[2] + q[0] * st.grid[4]);
  p.z = float(st.grid[3] + q[1] * st.grid[4]);
  p.yaw_deg = float(q[2] * 45);
  p.horizon_deg = float(graph::kHorizonDeg[q[3]]);
  return p;
}

}  // namespace

Status RunBuffersStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                       const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefusePerceptionOnly(spec, "buffers"));
  WorldPaths w{dir};
  auto di = pipeline::CheckArtifact(DetectorPath(dir), "detector", kDetectorSchema);
  if (!di.ok()) return di.status();
  auto fd = OpenFeatures(dir, spec.name);
  if (!fd.ok()) return fd.status();
  H5File& ff = fd.value().file;
  auto ri = pipeline::CheckArtifact(w.frames(spec.name), "render", kFramesSchema);
  if (!ri.ok()) return ri.status();
  auto trained = TrainedDetectorSettings(dir, cfg, di.value());
  if (!trained.ok()) return trained.status();
  const DetectorSettings& ds = trained.value();
  pipeline::Provenance p;
  p.stage = "buffers";
  p.schema_version = kBuffersSchema;
  p.config_json = Json{{"present_threshold", ds.present_threshold},
                       {"float16", cfg.perception_float16},
                       {"fov_deg", cfg.fov_deg},
                       {"camera_height", cfg.camera_height}}
                      .dump();
  p.inputs["detector"] = di.value().fingerprint;
  p.inputs["features"] = fd.value().info.fingerprint;
  p.inputs["frames"] = ri.value().fingerprint;
  const std::string out = BuffersPath(dir, spec.name);
  *skipped = !opt.force && pipeline::IsUpToDate(out, p);
  if (*skipped) return Status::Ok();

  auto net = LoadDetector(dir);
  if (!net.ok()) return net.status();
  const auto& dc = net.value().config();
  ZSNAV_RETURN_IF_ERROR(CheckDetectorInputs(ff, dc));
  const int C = dc.channels, side = dc.map_side;
  auto fr = H5File::Open(w.frames(spec.name));
  if (!fr.ok()) return fr.status();
  auto st = data::ReadFrameStats(fr.value());
  if (!st.ok()) return st.status();
  const int S = st.value().num_states(), H = cfg.image_height, W = cfg.image_width, hw = side * side;
  data::ObjectBuffers b;
  b.classes = dc.classes, b.dim = dc.d, b.app_dim = C, b.present_threshold = ds.present_threshold;
  data::RenderOptions camera;  // the renderer's camera model, for back-projection
  camera.width = W, camera.height = H, camera.fov_deg = cfg.fov_deg, camera.camera_height = cfg.camera_height;
  std::vector<float> x(static_cast<size_t>(net.value().input_size()));  // the map (C·hw values), then the finer map
  std::vector<uint16_t> depth(size_t(H) * W);
  for (int s = 0; s < S; ++s) {
    const data::AgentPose pose = PoseOf(st.value(), s);
    const data::CameraPose cam_pose{pose.x, pose.z, int(pose.yaw_deg), int(pose.horizon_deg)};
    b.pose.insert(b.pose.end(), {pose.x, pose.z, pose.yaw_deg, pose.horizon_deg});
    ZSNAV_RETURN_IF_ERROR(ReadDetectorInput(ff, s, dc, x.data()));
    models::Detector<float>::Output o;
    net.value().Forward(x.data(), &o, nullptr);
    const auto best = BestPerClass(o, dc);
    bool depth_read = false;
    for (int c = 0; c < dc.classes; ++c) {
      const BestQuery& bq = best[size_t(c)];
      if (bq.query < 0 || bq.score < ds.present_threshold) continue;
      if (!depth_read) {
        ZSNAV_RETURN_IF_ERROR(
            fr.value().ReadBlock("/depth", hsize_t(s), Dims{1, hsize_t(H), hsize_t(W)}, depth.data()));
        depth_read = true;
      }
      const int q = bq.query;
      const models::Box xy = models::CxcywhToXyxy(
          {o.boxes.back()(q, 0), o.boxes.back()(q, 1), o.boxes.back()(q, 2), o.boxes.back()(q, 3)});
      b.cls.push_back(c);
      b.query.push_back(q);
      b.score.push_back(float(bq.score));
      for (double v : xy) b.box.push_back(float(std::clamp(v, 0.0, 1.0)));
      for (int k = 0; k < dc.d; ++k) b.feature.push_back(o.features(q, k));
      // Appearance: the map's cells that the box overlaps (at least the one
      // holding its centre), mean-pooled per channel.
      const double cx = (xy[0] + xy[2]) / 2, cy = (xy[1] + xy[3]) / 2;
      std::vector<int> cells;
      for (int gy = 0; gy < side; ++gy)
        for (int gx = 0; gx < side; ++gx) {
          const double x0 = double(gx) / side, x1 = double(gx + 1) / side;
          const double y0 = double(gy) / side, y1 = double(gy + 1) / side;
          if (xy[0] < x1 && xy[2] > x0 && xy[1] < y1 && xy[3] > y0) cells.push_back(gy * side + gx);
        }
      if (cells.empty())
        cells.push_back(std::clamp(int(cy * side), 0, side - 1) * side + std::clamp(int(cx * side), 0, side - 1));
      for (int ch = 0; ch < C; ++ch) {
        double sum = 0;
        for (int cell : cells) sum += x[size_t(ch) * hw + size_t(cell)];
        b.appearance.push_back(float(sum / double(cells.size())));
      }
      // Position: the median depth of the box's central half, back-projected
      // through the box centre (the renderer's pinhole camera).
      std::vector<float> ds_m;
      const int u0 = std::clamp(int((xy[0] * 0.75 + xy[2] * 0.25) * W), 0, W - 1);
      const int u1 = std::clamp(int((xy[0] * 0.25 + xy[2] * 0.75) * W), 0, W - 1);
      const int v0 = std::clamp(int((xy[1] * 0.75 + xy[3] * 0.25) * H), 0, H - 1);
      const int v1 = std::clamp(int((xy[1] * 0.25 + xy[3] * 0.75) * H), 0, H - 1);
      for (int v = v0; v <= v1; ++v)
        for (int u = u0; u <= u1; ++u)
          if (depth[size_t(v) * W + size_t(u)] > 0) ds_m.push_back(depth[size_t(v) * W + size_t(u)] / 1000.f);
      float D = 0;
      if (!ds_m.empty()) {
        std::nth_element(ds_m.begin(), ds_m.begin() + ds_m.size() / 2, ds_m.end());
        D = ds_m[ds_m.size() / 2];
      }
      b.distance.push_back(D);
      const Eigen::Vector3f at = data::BackProject(camera, cam_pose, cx, cy, D);
      b.position.insert(b.position.end(), {at.x(), at.y(), at.z()});
    }
    b.offsets.push_back(int32_t(b.cls.size()));
    if (opt.progress) opt.progress->Update(s + 1, S);
  }
  pipeline::ArtifactWriter aw;
  ZSNAV_RETURN_IF_ERROR(aw.Open(out, p));
  ZSNAV_RETURN_IF_ERROR(data::WriteObjectBuffers(&aw.file(), b, cfg.perception_float16));
  return aw.Commit();
}

}  // namespace zsnav::stages
