#include "stages/eval/draw.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "data/catalog/catalog.h"
#include "data/store/nav_data.h"
#include "pipeline/artifact.h"
#include "pipeline/json_config.h"
#include "stages/nav/plot.h"
#include "stages/world/render_context.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

using pipeline::Json;
using pipeline::Status;

namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;
constexpr int kPanel = 560, kHeader = 64;

void Label(cv::Mat* img, const std::string& s, cv::Point at, double scale, cv::Scalar c = {30, 30, 30}) {
  cv::putText(*img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, c, 1, cv::LINE_AA);
}

// One evaluated episode of a trajectory file: one seed's run, with its
// scene's map and state graph (read once; a video draws it many times).
struct EpisodeView {
  std::string agent, scene, kind;
  int index = 0, target = 0, lstar = 0;
  bool success = false;
  std::vector<int> states;
  data::Scene map;
  data::NavData graph;
};

pipeline::StatusOr<EpisodeView> LoadEpisode(const std::string& world, const std::string& file, int index, int seed) {
  if (!pipeline::FileExists(file))
    return Status::NotFound(file + ": cannot open (zsnav evaluate --trajectories FILE)");
  auto tj = pipeline::ReadJsonFile(file);
  if (!tj.ok()) return tj.status();
  const Json& t = tj.value();
  if (!t.contains("episodes") || !t["episodes"].is_array() || index < 0 || index >= int(t["episodes"].size()))
    return Status::InvalidArgument(file + ": --episode " + std::to_string(index) + ": expected 0.." +
                                   std::to_string(t.contains("episodes") ? int(t["episodes"].size()) - 1 : -1));
  const Json& e = t["episodes"][size_t(index)];
  if (seed < 0 || seed >= int(e["seeds"].size()))
    return Status::InvalidArgument(file + ": --seed " + std::to_string(seed) + ": the file holds " +
                                   std::to_string(e["seeds"].size()) + " seeds");
  EpisodeView v;
  v.agent = t.value("agent", std::string("?"));
  v.scene = e["scene"], v.kind = e["kind"], v.index = index, v.target = e["target_class"], v.lstar = e["lstar"];
  v.success = e["seeds"][size_t(seed)]["success"];
  v.states = e["seeds"][size_t(seed)]["states"].get<std::vector<int>>();
  std::string fp;
  auto sc = LoadSceneArtifact(world, v.scene, &fp);
  if (!sc.ok()) return sc.status();
  auto gf = pipeline::H5File::Open(WorldPaths{world}.graph(v.scene));
  if (!gf.ok()) return gf.status();
  auto nd = data::ReadNavData(gf.value());
  if (!nd.ok()) return nd.status();
  v.map = sc.take(), v.graph = nd.take();
  for (int st : v.states)
    if (st < 0 || st >= v.graph.num_states())
      return Status::DataError(file + ": episode " + std::to_string(index) + ": state " + std::to_string(st) +
                               " outside " + v.scene + "'s " + std::to_string(v.graph.num_states()));
  if (v.states.empty()) return Status::DataError(file + ": episode " + std::to_string(index) + ": no state");
  return v;
}

// Pixels per metre of the scene's map in a panel kPanel wide and height tall.
double MapScale(const data::Scene& s, int height) {
  const double bw = std::max(double(s.bounds.x1 - s.bounds.x0), 0.1),
               bh = std::max(double(s.bounds.z1 - s.bounds.z0), 0.1);
  return std::min((kPanel - 40) / bw, (height - kHeader - 30) / bh);
}

// The episode's panel at x_off of img; with upto ≥ 0 the path only to its
// upto-th state (a video's frame).
void DrawEpisodePanel(const EpisodeView& v, cv::Mat* img, int x_off, int upto = -1) {
  const data::Scene& s = v.map;
  const data::NavData& d = v.graph;
  const int steps = int(v.states.size()) - 1;
  const std::vector<int> states(v.states.begin(), v.states.begin() + (upto >= 0 ? std::min(upto, steps) : steps) + 1);
  const bool ended = upto < 0 || upto >= steps;
  const data::Catalog& cat = data::Catalog::Embedded();
  const double px = MapScale(s, img->rows);
  auto P = [&](double x, double z) {
    return cv::Point(x_off + 20 + int((x - s.bounds.x0) * px), kHeader + 10 + int((s.bounds.z1 - z) * px));
  };
  auto R = [&](const data::Box2& b) { return cv::Rect(P(b.x0, b.z1), P(b.x1, b.z0)); };
  for (const auto& r : s.rooms) cv::rectangle(*img, R(r.rect), cv::Scalar(238, 238, 238), cv::FILLED);
  for (const auto& w : s.walls)
    cv::rectangle(*img, R(w.rect), w.kind == 1 ? cv::Scalar(120, 170, 210) : cv::Scalar(70, 70, 70), cv::FILLED);
  for (const auto& o : s.instances) {
    const bool is_target = o.class_id == v.target;
    cv::rectangle(*img, R(o.footprint()), is_target ? cv::Scalar(0, 140, 255) : cv::Scalar(165, 165, 165),
                  is_target ? 3 : 1);
    if (is_target) Label(img, cat.cls(o.class_id).name, P(o.footprint().x0, o.footprint().z1) + cv::Point(0, -4), 0.4,
                         cv::Scalar(0, 110, 220));
  }
  const cv::Scalar path =
      !ended ? cv::Scalar(160, 100, 30) : v.success ? cv::Scalar(40, 160, 40) : cv::Scalar(40, 40, 210);
  std::vector<cv::Point> pts;
  for (int st : states) pts.push_back(P(d.X(st), d.Z(st)));
  cv::polylines(*img, pts, false, path, 2, cv::LINE_AA);
  for (int st : states) {  // heading: yaw 0 faces +z, 90 faces +x
    const double yaw = d.Rotation(st) * kDeg;
    cv::arrowedLine(*img, P(d.X(st), d.Z(st)), P(d.X(st) + 0.18 * std::sin(yaw), d.Z(st) + 0.18 * std::cos(yaw)), path,
                    1, cv::LINE_AA, 0, 0.4);
  }
  cv::circle(*img, pts.front(), 6, cv::Scalar(200, 90, 20), cv::FILLED);
  cv::circle(*img, pts.back(), 7, cv::Scalar(20, 20, 20), 2);
  char head[256];
  if (ended)
    std::snprintf(head, sizeof(head), "%s: %s in %d steps (L* %d)", v.agent.c_str(),
                  v.success ? "success" : "failure", steps, v.lstar);
  else
    std::snprintf(head, sizeof(head), "%s: step %d of %d (L* %d)", v.agent.c_str(), upto, steps, v.lstar);
  Label(img, head, {x_off + 20, 22}, 0.55, path);
  // Two short lines: one long line ran into the next panel.
  std::snprintf(head, sizeof(head), "episode %d, %s", v.index, v.scene.c_str());
  Label(img, head, {x_off + 20, 42}, 0.42);
  std::snprintf(head, sizeof(head), "target %s (%s); start blue, end ringed", cat.cls(v.target).name.c_str(),
                v.kind.c_str());
  Label(img, head, {x_off + 20, 58}, 0.42);
}

// A picture's height: the map at its scale in a square panel, no taller.
int PanelHeight(const data::Scene& s) {
  const double bh = std::max(double(s.bounds.z1 - s.bounds.z0), 0.1);
  return std::min(kPanel + kHeader, kHeader + 40 + int(std::ceil(bh * MapScale(s, kPanel + kHeader))));
}

}  // namespace

Status DrawVideo(const DrawOptions& opt) {
  if (opt.trajectories.size() != 1)
    return Status::InvalidArgument("zsnav draw --video: expected one --trajectories file, got " +
                                   std::to_string(opt.trajectories.size()));
  auto ep = LoadEpisode(opt.world, opt.trajectories[0], opt.episode, opt.seed);
  if (!ep.ok()) return ep.status();
  const EpisodeView& v = ep.value();
  auto cfg = LoadWorld(opt.world);
  if (!cfg.ok()) return cfg.status();
  const int H = cfg.value().image_height, W = cfg.value().image_width;
  auto frames = pipeline::H5File::Open(WorldPaths{opt.world}.frames(v.scene));
  if (!frames.ok()) return frames.status();
  // The first-person view scaled to the panel's height, beside the map.
  const int side = kPanel + kHeader, view_w = int(std::lround(double(W) * side / H));
  const cv::Size size(view_w + kPanel, side);
  const std::string partial = opt.video + ".partial.avi";
  // OpenCV's own MJPEG writer: no codec library needed.
  cv::VideoWriter writer(partial, cv::CAP_OPENCV_MJPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), opt.fps, size);
  if (!writer.isOpened()) return Status::IoError("cannot open " + partial + " for writing (OpenCV MJPEG)");
  std::vector<uint8_t> rgb(size_t(H) * W * 3);
  for (size_t t = 0; t < v.states.size(); ++t) {
    cv::Mat frame(size, CV_8UC3, cv::Scalar(255, 255, 255));
    ZSNAV_RETURN_IF_ERROR(frames.value().ReadBlock("/rgb", hsize_t(v.states[t]), pipeline::Dims{1, hsize_t(H), hsize_t(W), 3},
                                                   rgb.data()));
    cv::Mat view(H, W, CV_8UC3, rgb.data()), bgr;
    cv::cvtColor(view, bgr, cv::COLOR_RGB2BGR);
    cv::resize(bgr, frame(cv::Rect(0, 0, view_w, side)), cv::Size(view_w, side), 0, 0, cv::INTER_NEAREST);
    cv::Mat map = frame(cv::Rect(view_w, 0, kPanel, side));
    DrawEpisodePanel(v, &map, 0, int(t));
    // The last frame held for a second, so the outcome can be read.
    for (int k = 0; k < (t + 1 == v.states.size() ? std::max(1, int(opt.fps)) : 1); ++k) writer.write(frame);
  }
  writer.release();
  if (std::rename(partial.c_str(), opt.video.c_str()) != 0) return Status::IoError("cannot rename to " + opt.video);
  return Status::Ok();
}

Status DrawEpisode(const DrawOptions& opt) {
  if (opt.trajectories.empty()) return Status::InvalidArgument("zsnav draw: no --trajectories file");
  if (!opt.video.empty()) ZSNAV_RETURN_IF_ERROR(DrawVideo(opt));
  if (opt.out.empty()) {
    if (!opt.video.empty()) return Status::Ok();
    return Status::InvalidArgument("zsnav draw: --out PNG or --video AVI expected");
  }
  std::vector<EpisodeView> views;
  for (const auto& t : opt.trajectories) {
    auto ep = LoadEpisode(opt.world, t, opt.episode, opt.seed);
    if (!ep.ok()) return ep.status();
    views.push_back(ep.take());
  }
  int height = 0;
  for (const auto& v : views) height = std::max(height, PanelHeight(v.map));
  cv::Mat img(height, kPanel * int(views.size()), CV_8UC3, cv::Scalar(255, 255, 255));
  for (size_t k = 0; k < views.size(); ++k) DrawEpisodePanel(views[k], &img, int(k) * kPanel);
  return WriteImage(opt.out, img);
}

}  // namespace zsnav::stages
