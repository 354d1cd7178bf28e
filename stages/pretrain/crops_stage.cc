#include "stages/pretrain/crops_stage.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <tuple>
#include <opencv2/imgproc.hpp>

#include "data/catalog/catalog.h"
#include "pipeline/artifact.h"
#include "pipeline/h5.h"
#include "pipeline/rng.h"
#include "pipeline/settings_check.h"
#include "stages/nav/plot.h"
#include "stages/perception/perception_common.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;

CropsSettings CropsSettings::ForProfile(const std::string& profile) {
  CropsSettings s;
  if (profile == "paper") {
    s.side = 64, s.min_pixels = 400, s.max_per_class = 2000;
  } else if (profile == "default") {
    s.side = 32, s.min_pixels = 100, s.max_per_class = 1000;
  } else {  // tiny
    s.side = 16, s.min_pixels = 40, s.max_per_class = 200;
  }
  return s;
}

Status CropsSettings::MergeJson(const Json& j, const std::string& where) {
  if (!j.is_object()) return Status::InvalidArgument(where + ": expected a JSON object of crops settings");
  pipeline::JsonFields f(j, where);
  f.Get("side", &side), f.Get("min_pixels", &min_pixels), f.Get("max_per_class", &max_per_class);
  f.Get("background", &background), f.Get("margin", &margin), f.Get("sheet_columns", &sheet_columns);
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  std::string err;
  if (!Validate(&err)) return Status::InvalidArgument(where + ": " + err);
  return Status::Ok();
}

Json CropsSettings::ToJson() const {
  return {{"side", side},         {"min_pixels", min_pixels}, {"max_per_class", max_per_class},
          {"background", background}, {"margin", margin},     {"sheet_columns", sheet_columns}};
}

bool CropsSettings::Validate(std::string* e) const {
  pipeline::RangeCheck c{e};
  c.Range("side", side, 4, 512);
  c.Range("min_pixels", min_pixels, 1, 1 << 24);
  c.Range("max_per_class", max_per_class, 1, 1 << 24);
  c.Range("background", background, 0, 255);
  c.Range("margin", margin, 0.0, 2.0);
  c.Range("sheet_columns", sheet_columns, 1, 64);
  return c.ok;
}

std::string CropsPath(const std::string& dir) { return dir + "/crops.h5"; }
std::string CropSheetPath(const std::string& dir, const std::string& class_name) {
  return dir + "/crops/" + class_name + ".png";
}

namespace {

struct Candidate {
  int scene = 0, state = 0, id = 0, cls = 0, pixels = 0;
  int box[4] = {0, 0, 0, 0};  // x0, y0, x1, y1, inclusive
};

// The instance's pixels in a square around its box (grown by `margin`), the
// rest `background`, resized to side × side (area averaging).
void CutCrop(const uint8_t* rgb, const uint16_t* mask, int H, int W, const Candidate& c, const CropsSettings& cs,
             uint8_t* out) {
  const int w = c.box[2] - c.box[0] + 1, h = c.box[3] - c.box[1] + 1;
  const int side = std::max(1, int(std::ceil(std::max(w, h) * (1 + cs.margin))));
  const int x0 = (c.box[0] + c.box[2] + 1) / 2 - side / 2, y0 = (c.box[1] + c.box[3] + 1) / 2 - side / 2;
  cv::Mat square(side, side, CV_8UC3, cv::Scalar::all(cs.background));
  for (int y = 0; y < side; ++y)
    for (int x = 0; x < side; ++x) {
      const int fx = x0 + x, fy = y0 + y;
      if (fx < 0 || fy < 0 || fx >= W || fy >= H || mask[size_t(fy) * W + fx] != c.id) continue;
      for (int k = 0; k < 3; ++k) square.at<cv::Vec3b>(y, x)[k] = rgb[(size_t(fy) * W + fx) * 3 + k];
    }
  cv::Mat small(cs.side, cs.side, CV_8UC3, out);
  cv::resize(square, small, cv::Size(cs.side, cs.side), 0, 0, cv::INTER_AREA);
}

}  // namespace

Status WriteImageSheet(const std::string& path, const std::vector<const uint8_t*>& images, int side, int columns,
                       int max_rows, int background) {
  const int n = std::min<int>(int(images.size()), max_rows * columns), s = side;
  const int cols = std::max(1, std::min(n, columns)), rows = std::max(1, (n + cols - 1) / cols);
  cv::Mat sheet(rows * s, cols * s, CV_8UC3, cv::Scalar::all(background));
  for (int i = 0; i < n; ++i) {
    if (!images[size_t(i)]) continue;
    cv::Mat rgb(s, s, CV_8UC3, const_cast<uint8_t*>(images[size_t(i)])), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    bgr.copyTo(sheet(cv::Rect((i % cols) * s, (i / cols) * s, s, s)));
  }
  return WriteImage(path, sheet);
}

Status CutCrops(const std::string& dir, const data::WorldConfig& cfg, const CropsSettings& cs, int split,
                bool with_perception, const std::vector<int>& classes, const std::string& tag,
                pipeline::Progress* progress, CropSet* out) {
  const data::Catalog& cat = data::Catalog::Embedded();
  WorldPaths w{dir};
  std::map<int, std::vector<Candidate>> by_class;
  for (int c : classes) by_class[c];
  *out = CropSet{};
  ZSNAV_RETURN_IF_ERROR(ForEachLabelledFrame(dir, cfg, split, with_perception, &out->scenes, [&](const LabelledFrame& f) {
    for (const FrameObject& o : f.objects) {
      auto it = by_class.find(o.cls);
      if (o.pixels < cs.min_pixels || it == by_class.end()) continue;
      Candidate c;
      c.scene = f.scene, c.state = f.state, c.id = o.id, c.cls = o.cls, c.pixels = o.pixels;
      std::copy(o.bbox, o.bbox + 4, c.box);
      it->second.push_back(c);
    }
  }));
  // A seeded draw of at most max_per_class per class, then in reading order.
  std::vector<Candidate> chosen;
  for (int cls : classes) {
    auto& v = by_class[cls];
    pipeline::Rng rng(pipeline::SplitSeed(cfg.seed, tag + "/" + cat.cls(cls).name, 0));
    for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[rng.Below(i)]);
    if (int(v.size()) > cs.max_per_class) v.resize(size_t(cs.max_per_class));
    std::stable_sort(v.begin(), v.end(), [](const Candidate& a, const Candidate& b) {
      return std::tie(a.scene, a.state, a.id) < std::tie(b.scene, b.state, b.id);
    });
    chosen.insert(chosen.end(), v.begin(), v.end());
  }
  const int H = cfg.image_height, W = cfg.image_width, S = cs.side;
  const size_t crop_bytes = size_t(S) * S * 3;
  out->images.resize(chosen.size() * crop_bytes);
  out->cls.resize(chosen.size()), out->source.resize(chosen.size() * 3), out->pixels.resize(chosen.size());
  std::vector<uint8_t> rgb(size_t(H) * W * 3);
  std::vector<uint16_t> mask(size_t(H) * W);
  std::vector<H5File> frames;
  for (const auto& n : out->scenes) {
    auto f = H5File::Open(w.frames(n));
    if (!f.ok()) return f.status();
    frames.push_back(std::move(f.value()));
  }
  int loaded_scene = -1, loaded_state = -1;
  for (size_t i = 0; i < chosen.size(); ++i) {
    const Candidate& c = chosen[i];
    if (c.scene != loaded_scene || c.state != loaded_state) {
      const H5File& f = frames[size_t(c.scene)];
      ZSNAV_RETURN_IF_ERROR(f.ReadBlock("/rgb", hsize_t(c.state), Dims{1, hsize_t(H), hsize_t(W), 3}, rgb.data()));
      ZSNAV_RETURN_IF_ERROR(f.ReadBlock("/instance", hsize_t(c.state), Dims{1, hsize_t(H), hsize_t(W)}, mask.data()));
      loaded_scene = c.scene, loaded_state = c.state;
    }
    CutCrop(rgb.data(), mask.data(), H, W, c, cs, &out->images[i * crop_bytes]);
    out->cls[i] = c.cls, out->pixels[i] = c.pixels;
    out->source[3 * i] = c.scene, out->source[3 * i + 1] = c.state, out->source[3 * i + 2] = c.id;
    if (progress) progress->Update(int64_t(i + 1), int64_t(chosen.size()));
  }
  return Status::Ok();
}

Status RunCropsStage(const std::string& dir, const data::WorldConfig& cfg, const CropsSettings& cs,
                     const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefuseImported(cfg, "crops"));
  std::string invalid;
  if (!cs.Validate(&invalid)) return Status::InvalidArgument("crops settings: " + invalid);
  const data::Catalog& cat = data::Catalog::Embedded();
  pipeline::Provenance p;
  p.stage = "crops";
  p.schema_version = kCropsSchema;
  p.config_json = cs.ToJson().dump();
  p.inputs["seed"] = std::to_string(cfg.seed);
  p.inputs["catalog"] = cat.hash();
  ZSNAV_RETURN_IF_ERROR(AddTrainingFrames(dir, cfg, &p));
  *skipped = !opt.force && pipeline::IsUpToDate(CropsPath(dir), p);
  if (*skipped) return Status::Ok();

  // Every known-class instance seen large enough in a training frame.
  const auto& known = cat.Targets(cfg.family, data::TargetKind::kKnown);
  CropSet set;
  ZSNAV_RETURN_IF_ERROR(CutCrops(dir, cfg, cs, 0, true, known, "crops", opt.progress, &set));
  if (set.size() == 0)
    return Status::DataError(dir + ": no known-class instance of at least " + std::to_string(cs.min_pixels) +
                             " pixels in the training frames");
  const int S = cs.side, A = cat.num_attributes();
  const size_t crop_bytes = size_t(S) * S * 3;
  const std::vector<uint8_t>& images = set.images;
  const std::vector<int32_t>& cls = set.cls;
  const std::vector<std::string>& scenes = set.scenes;
  std::vector<uint8_t> attributes(set.size() * size_t(A));
  for (size_t i = 0; i < set.size(); ++i)
    std::copy(cat.cls(cls[i]).attributes.begin(), cat.cls(cls[i]).attributes.end(), &attributes[i * size_t(A)]);
  // The sheets first: crops.h5, written last, says the stage is complete.
  for (int k : known) {
    std::vector<const uint8_t*> of;
    for (size_t i = 0; i < set.size(); ++i)
      if (cls[i] == k) of.push_back(&images[i * crop_bytes]);
    if (!of.empty()) ZSNAV_RETURN_IF_ERROR(WriteImageSheet(CropSheetPath(dir, cat.cls(k).name), of, S, cs.sheet_columns, 8, cs.background));
  }
  pipeline::ArtifactWriter aw;
  ZSNAV_RETURN_IF_ERROR(aw.Open(CropsPath(dir), p));
  const hsize_t N = set.size();
  pipeline::DatasetOptions o;
  o.chunk = {std::min<hsize_t>(N, 256), hsize_t(S), hsize_t(S), 3};
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/images", Dims{N, hsize_t(S), hsize_t(S), 3}, images.data(), o));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/class", cls));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/attributes", Dims{N, hsize_t(A)}, attributes.data()));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/source", Dims{N, 3}, set.source.data()));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/pixels", set.pixels));
  std::string names;
  for (const auto& n : scenes) names += (names.empty() ? "" : ",") + n;
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "scenes", names));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "side", int64_t{S}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "background", int64_t{cs.background}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/images", "layout", std::string("(N, side, side, 3) RGB")));
  return aw.Commit();
}

}  // namespace zsnav::stages
