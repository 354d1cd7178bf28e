#include "stages/perception/perception_stages.h"

#include <algorithm>
#include <cstdio>
#include <opencv2/imgproc.hpp>

#include "data/catalog/catalog.h"
#include "data/store/frames.h"
#include "data/world/scene.h"
#include "models/checkpoint.h"
#include "models/nn/optim.h"
#include "models/nn/parallel.h"
#include "models/perception/backbone.h"
#include "pipeline/artifact.h"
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

BackboneSettings BackboneFor(const data::WorldConfig& cfg) {
  BackboneSettings s;
  if (cfg.profile == "paper")
    s.input = 224, s.width = 64, s.steps = 20000, s.batch = 32, s.lr_drop = 0.75, s.cell_head = true;
  else if (cfg.profile == "default")
    // 400 steps left the backbone under-trained (presence AP 0.53 on its own
    // training rooms' frames, 0.41 on val), 1,200 still (0.62 / 0.49), and
    // 1,600 (0.51 on val); 4,800 with flips reach 0.64 on val and lift the
    // detector's val mAP from 0.14 to 0.21 (softmax head), and 9,600 0.68
    // (focal head: 0.230 → 0.269; with the finer map 0.247 → 0.302). The
    // 9,600 steps take ≈ 18 min on a fast day (8.8 steps/s). The 96² frames
    // are taken as they are, without the max-pool, instead of upsampled to
    // 192² (the same 6×6 maps, the stem at a quarter of the work), which
    // buys the steps. The cell head teaches the maps where the classes are
    // (the detector's boxes need it); the fine cell head teaches layer3,
    // the detector's finer map, the same at 12×12: val mAP 0.302 → 0.370
    // (presence AP 0.676 → 0.700, cell AP 0.479 → 0.513; 2026-12-17).
    // Decoupled weight decay 0.05: the val mean AP over the 14 classes with
    // ≥ 50 boxes 0.416 → 0.437 with the same detector (presence AP 0.690 →
    // 0.706); photometric jitter 0.2 lost (0.412; 2026-12-18, one run each).
    s.input = 96, s.width = 16, s.stem_pool = false, s.steps = 9600, s.batch = 16, s.lr_drop = 0.75, s.cell_head = true,
    s.flip = true, s.fine_cell_head = true, s.weight_decay = 0.05;
  else  // 60 steps: too few to anneal, and with the cell head the tiny detector found nothing
    s.input = 64, s.width = 8, s.steps = 60, s.batch = 8;
  return s;
}

PerceptionShape PerceptionShapeFor(const data::WorldConfig& cfg) {
  const BackboneSettings bs = BackboneFor(cfg);
  pipeline::Rng rng(0);
  const models::Backbone net(
      models::BackboneConfig{bs.input, bs.width, 1, bs.stem_pool, false, false, bs.fine_layer}, &rng);
  return {net.channels(), net.map_side(), DetectorFor(cfg).net.d};
}

namespace {

std::string BackboneConfigJson(const BackboneSettings& s, int classes) {
  Json j{{"input", s.input},
         {"width", s.width},
         {"stem_pool", s.stem_pool},
         {"cell_head", s.cell_head},
         {"steps", s.steps},
         {"batch", s.batch},
         {"lr", s.lr},
         {"lr_drop", s.lr_drop},
         {"classes", classes},
         {"threads", s.threads},
         {"normalise", "(v/255-0.5)/0.25"}};
  if (s.flip) j["flip"] = true;  // only flipping runs carry the key: other runs keep their fingerprints
  if (s.fine_cell_head) j["fine_cell_head"] = true;  // the same
  if (s.fine_layer != 3) j["fine_layer"] = s.fine_layer;
  if (s.crop_min < 1) j["crop_min"] = s.crop_min;
  if (s.jitter > 0) j["jitter"] = s.jitter;
  if (s.weight_decay > 0) j["weight_decay"] = s.weight_decay;
  if (s.low_input > 0) j["progressive"] = {{"low_input", s.low_input}, {"low_fraction", s.low_fraction}};
  return j.dump();
}

// An (H, W) RGB frame resized to the backbone's input, as a normalised row.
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

}  // namespace

void JitterFrame(uint8_t* rgb, int H, int W, double jitter, pipeline::Rng* rng) {
  const double b = rng->Uniform(1 - jitter, 1 + jitter);
  float gain[3];
  for (float& g : gain) g = float(b * rng->Uniform(1 - jitter / 2, 1 + jitter / 2));
  for (size_t i = 0, n = size_t(H) * size_t(W); i < n; ++i)
    for (int c = 0; c < 3; ++c) {
      const float v = std::round(float(rgb[3 * i + size_t(c)]) * gain[c]);
      rgb[3 * i + size_t(c)] = uint8_t(std::min(255.f, std::max(0.f, v)));
    }
}

namespace {

// State `state`'s (H, W) RGB frame from a frames file, mirrored with `mirror`.
Status ReadFrame(const H5File& f, int state, int H, int W, bool mirror, uint8_t* rgb) {
  ZSNAV_RETURN_IF_ERROR(f.ReadBlock("/rgb", hsize_t(state), Dims{1, hsize_t(H), hsize_t(W), 3}, rgb));
  if (mirror) MirrorImage(rgb, H, W, 3);
  return Status::Ok();
}

// The same frame, unmirrored, resized to the backbone's input, as a normalised row.
Status LoadFrame(const H5File& f, int state, int H, int W, int side, float* row) {
  std::vector<uint8_t> rgb(size_t(H) * W * 3);
  ZSNAV_RETURN_IF_ERROR(ReadFrame(f, state, H, W, false, rgb.data()));
  return ResizeFrame(rgb.data(), H, W, side, row);
}

}  // namespace

StatusOr<std::vector<BackboneSample>> BuildBackboneSamples(const std::string& dir, const data::WorldConfig& cfg,
                                                           int split, bool with_perception,
                                                           std::vector<std::string>* scenes) {
  const data::Catalog& cat = data::Catalog::Embedded();
  const auto& known = cat.Targets(cfg.family, data::TargetKind::kKnown);
  std::vector<BackboneSample> out;
  WorldPaths w{dir};
  const auto specs = with_perception && split == 0 ? data::ListPerceptionTrainingScenes(cfg) : data::ListScenes(cfg);
  for (const auto& spec : specs) {
    if (spec.split != split) continue;
    auto scene = LoadSceneArtifact(dir, spec.name, nullptr);
    if (!scene.ok()) return scene.status();
    auto ff = H5File::Open(w.frames(spec.name));
    if (!ff.ok()) return ff.status();
    auto st = data::ReadFrameStats(ff.value());
    if (!st.ok()) return st.status();
    const int si = static_cast<int>(scenes->size());
    scenes->push_back(spec.name);
    for (int s = 0; s < st.value().num_states(); ++s) {
      BackboneSample b;
      b.scene = si, b.state = s;
      b.labels.assign(known.size(), 0.f);
      for (int k = st.value().inst_offsets[size_t(s)]; k < st.value().inst_offsets[size_t(s) + 1]; ++k) {
        if (st.value().inst_pixels[size_t(k)] < cfg.min_visible_pixels) continue;
        const int cls = scene.value().instances[size_t(st.value().inst_ids[size_t(k)] - 1)].class_id;
        for (size_t c = 0; c < known.size(); ++c)  // unknown (and, in val / test, unseen): background
          if (known[c] == cls) b.labels[c] = 1.f, b.instances.push_back({st.value().inst_ids[size_t(k)], int(c)});
      }
      out.push_back(std::move(b));
    }
  }
  if (out.empty())
    return Status::DataError(dir + ": no " + std::string(data::kSplits[split]) + "-scene frames for the backbone");
  return out;
}

void CellTargets(const uint16_t* mask, int H, int W, int side, const BackboneSample& s, int K, float* out) {
  const int cells = side * side, n = int(s.instances.size());
  std::fill(out, out + size_t(K) * cells, 0.f);
  if (n == 0) return;
  // pixels[i·cells + cell] of labelled instance i.
  std::vector<int> pixels(size_t(n) * cells, 0);
  for (int y = 0; y < H; ++y) {
    const int cy = y * side / H;
    for (int x = 0; x < W; ++x) {
      const int id = mask[size_t(y) * W + x];
      if (id == 0) continue;
      for (int i = 0; i < n; ++i)
        if (s.instances[size_t(i)].first == id) {
          ++pixels[size_t(i) * cells + cy * side + x * side / W];
          break;
        }
    }
  }
  std::vector<int> by_class(size_t(K) * cells, 0);
  for (int i = 0; i < n; ++i) {
    const int k = s.instances[size_t(i)].second;
    const int* p = &pixels[size_t(i) * cells];
    const int best = int(std::max_element(p, p + cells) - p);
    if (p[best] > 0) out[size_t(k) * cells + best] = 1.f;
    for (int c = 0; c < cells; ++c) by_class[size_t(k) * cells + c] += p[c];
  }
  // A cell's pixels: the rows and columns that map to it (sides need not divide).
  for (int cy = 0; cy < side; ++cy)
    for (int cx = 0; cx < side; ++cx) {
      const int rows = ((cy + 1) * H + side - 1) / side - (cy * H + side - 1) / side;
      const int cols = ((cx + 1) * W + side - 1) / side - (cx * W + side - 1) / side;
      for (int k = 0; k < K; ++k)
        if (16 * by_class[size_t(k) * cells + cy * side + cx] >= rows * cols)
          out[size_t(k) * cells + cy * side + cx] = 1.f;
    }
}

void CropTrainingFrame(uint8_t* rgb, uint16_t* mask, int H, int W, int x0, int y0, int c, const BackboneSample& s,
                       int min_pixels, int K, float* labels, BackboneSample* zoomed) {
  const cv::Rect roi(x0, y0, c, c);
  cv::Mat frame(H, W, CV_8UC3, rgb), ids(H, W, CV_16UC1, mask), f2, m2;
  cv::resize(frame(roi), f2, cv::Size(W, H), 0, 0, cv::INTER_LINEAR);
  cv::resize(ids(roi), m2, cv::Size(W, H), 0, 0, cv::INTER_NEAREST);
  f2.copyTo(frame), m2.copyTo(ids);
  std::vector<int> pixels(s.instances.size(), 0);
  for (size_t i = 0; i < size_t(H) * W; ++i)
    if (mask[i] != 0)
      for (size_t k = 0; k < s.instances.size(); ++k)
        if (s.instances[k].first == mask[i]) {
          ++pixels[k];
          break;
        }
  *zoomed = s;
  zoomed->instances.clear();
  std::fill(labels, labels + K, 0.f);
  for (size_t k = 0; k < s.instances.size(); ++k)
    if (pixels[k] >= min_pixels) labels[s.instances[k].second] = 1.f, zoomed->instances.push_back(s.instances[k]);
  zoomed->labels.assign(labels, labels + K);
}

Status RunBackboneStage(const std::string& dir, const data::WorldConfig& cfg, const StageOptions& opt, bool* skipped) {
  return RunBackboneStage(dir, cfg, BackboneFor(cfg), opt, skipped);
}

Status RunBackboneStage(const std::string& dir, const data::WorldConfig& cfg, const BackboneSettings& bs,
                        const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefuseImported(cfg, "backbone"));
  if (bs.fine_layer != 2 && bs.fine_layer != 3)
    return Status::InvalidArgument("backbone settings: fine_layer: expected 2 or 3, got " +
                                   std::to_string(bs.fine_layer));
  const data::Catalog& cat = data::Catalog::Embedded();
  const int K = static_cast<int>(cat.Targets(cfg.family, data::TargetKind::kKnown).size());
  WorldPaths w{dir};
  pipeline::Provenance p;
  p.stage = "backbone";
  p.schema_version = kBackboneSchema;
  p.config_json = BackboneConfigJson(bs, K);
  p.inputs["seed"] = std::to_string(cfg.seed);
  for (const auto& spec : data::ListPerceptionTrainingScenes(cfg)) {
    auto fi = pipeline::CheckArtifact(w.frames(spec.name), "render", kFramesSchema);
    if (!fi.ok()) return fi.status();
    p.inputs["frames/" + spec.name] = fi.value().fingerprint;
  }
  *skipped = !opt.force && pipeline::IsUpToDate(BackbonePath(dir), p);
  if (*skipped) return Status::Ok();

  std::vector<std::string> names;
  auto samples = BuildBackboneSamples(dir, cfg, 0, true, &names);
  if (!samples.ok()) return samples.status();
  std::vector<H5File> frames;
  for (const auto& n : names) {
    auto f = H5File::Open(w.frames(n));
    if (!f.ok()) return f.status();
    frames.push_back(std::move(f.value()));
  }
  pipeline::Rng init(pipeline::SplitSeed(cfg.seed, "backbone/init", 0));
  models::Backbone net({bs.input, bs.width, K, bs.stem_pool, bs.cell_head, bs.fine_cell_head, bs.fine_layer}, &init);
  auto params = models::CollectParams<float>(&net);
  models::AdamOptions ao;
  ao.lr = bs.lr;
  ao.eps = 1e-8;
  ao.amsgrad = false;
  ao.weight_decay = bs.weight_decay;
  models::Adam<float> adam(params, ao);
  // The low-resolution phase's network reads `net`'s weights (fast
  // pointers) and keeps its own gradients and BatchNorm statistics.
  const bool progressive = bs.low_input > 0 && bs.low_fraction > 0;
  const int low_steps = progressive ? int(bs.low_fraction * bs.steps) : 0;
  std::unique_ptr<models::Backbone> low;
  std::vector<models::Param<float>*> low_params;
  if (progressive) {
    pipeline::Rng unused(pipeline::SplitSeed(cfg.seed, "backbone/low_init", 0));  // its own weights are never read
    low = std::make_unique<models::Backbone>(
        models::BackboneConfig{bs.low_input, bs.width, K, bs.stem_pool, bs.cell_head, bs.fine_cell_head, bs.fine_layer},
        &unused);
    low_params = models::CollectParams<float>(low.get());
    ZSNAV_CHECK_EQ(low_params.size(), params.size()) << "backbone: the low-resolution network's parameters";
    for (size_t i = 0; i < params.size(); ++i) low_params[i]->fast = &params[i]->value;
  }
  models::Mat<float> x, y(bs.batch, K), yc, yf;
  std::vector<uint16_t> mask(size_t(cfg.image_height) * cfg.image_width);
  std::vector<uint8_t> rgb(size_t(cfg.image_height) * cfg.image_width * 3);
  BackboneSample zoomed;  // a cropped frame's instances
  std::vector<float> losses, cell_losses, fine_cell_losses;
  models::IntraOpThreads threads(bs.threads);
  for (int step = 0; step < bs.steps; ++step) {
    const bool lo = step < low_steps;
    models::Backbone& trained = lo ? *low : net;
    const int side = lo ? bs.low_input : bs.input, map_side = trained.map_side(), fine_side = trained.fine_side();
    x.resize(bs.batch, 3 * side * side);
    yc.resize(bs.batch, K * map_side * map_side);
    yf.resize(bs.fine_cell_head ? bs.batch : 0, K * fine_side * fine_side);
    if (progressive && step == low_steps) {  // the full-size phase starts from the low phase's statistics
      std::map<std::string, models::Mat<float>> stats;
      low->ExportBuffers(&stats);
      net.ImportBuffers(stats);
    }
    pipeline::Rng rng(pipeline::SplitSeed(cfg.seed, "backbone/batch", uint64_t(step)));
    for (int b = 0; b < bs.batch; ++b) {
      const auto& s = samples.value()[rng.Below(samples.value().size())];
      const bool mirror = bs.flip && rng.Below(2) == 1;  // no draw without flips: their batches stay the same
      const bool crop = bs.crop_min < 1;                 // the same for crops
      const bool need_mask = bs.cell_head || bs.fine_cell_head || crop;
      if (need_mask) {
        ZSNAV_RETURN_IF_ERROR(frames[size_t(s.scene)].ReadBlock(
            "/instance", hsize_t(s.state), Dims{1, hsize_t(cfg.image_height), hsize_t(cfg.image_width)}, mask.data()));
        if (mirror) MirrorImage(mask.data(), cfg.image_height, cfg.image_width, 1);
      }
      for (int c = 0; c < K; ++c) y(b, c) = s.labels[size_t(c)];
      if (!crop) {
        ZSNAV_RETURN_IF_ERROR(
            ReadFrame(frames[size_t(s.scene)], s.state, cfg.image_height, cfg.image_width, mirror, rgb.data()));
        if (bs.jitter > 0) JitterFrame(rgb.data(), cfg.image_height, cfg.image_width, bs.jitter, &rng);
        ZSNAV_RETURN_IF_ERROR(ResizeFrame(rgb.data(), cfg.image_height, cfg.image_width, side, x.row(b).data()));
      } else {
        const int H = cfg.image_height, W = cfg.image_width;
        const int c = std::max(1, int(std::lround((bs.crop_min + (1 - bs.crop_min) * rng.Uniform()) * std::min(H, W))));
        const int x0 = int(rng.Below(uint64_t(W - c + 1))), y0 = int(rng.Below(uint64_t(H - c + 1)));
        ZSNAV_RETURN_IF_ERROR(ReadFrame(frames[size_t(s.scene)], s.state, H, W, mirror, rgb.data()));
        CropTrainingFrame(rgb.data(), mask.data(), H, W, x0, y0, c, s, cfg.min_visible_pixels, K, y.row(b).data(),
                          &zoomed);
        if (bs.jitter > 0) JitterFrame(rgb.data(), H, W, bs.jitter, &rng);
        ZSNAV_RETURN_IF_ERROR(ResizeFrame(rgb.data(), H, W, side, x.row(b).data()));
      }
      const BackboneSample& t = crop ? zoomed : s;
      if (bs.cell_head) CellTargets(mask.data(), cfg.image_height, cfg.image_width, map_side, t, K, yc.row(b).data());
      if (bs.fine_cell_head)
        CellTargets(mask.data(), cfg.image_height, cfg.image_width, fine_side, t, K, yf.row(b).data());
    }
    adam.SetLearningRate(step >= int(bs.lr_drop * bs.steps) ? bs.lr / 10 : bs.lr);
    models::ZeroGrad<float>(&trained);
    const auto loss = trained.TrainLoss(x, y, bs.cell_head ? &yc : nullptr, bs.fine_cell_head ? &yf : nullptr);
    if (!std::isfinite(loss.total()))
      return Status::DataError("backbone: non-finite loss at step " + std::to_string(step));
    if (lo)
      for (size_t i = 0; i < params.size(); ++i) params[i]->grad = low_params[i]->grad;
    ZSNAV_RETURN_IF_ERROR(models::CheckFiniteGradients(params, step));
    adam.Step();
    losses.push_back(loss.presence);
    cell_losses.push_back(loss.cells);
    fine_cell_losses.push_back(loss.fine_cells);
    if (opt.progress) opt.progress->Update(step + 1, bs.steps);
  }
  pipeline::ArtifactWriter aw;
  ZSNAV_RETURN_IF_ERROR(aw.Open(BackbonePath(dir), p));
  models::CheckpointExtras ex;
  net.ExportBuffers(&ex.buffers);
  ex.counters["steps"] = bs.steps;
  ZSNAV_RETURN_IF_ERROR(models::WriteCheckpoint(&aw.file(), params, nullptr, ex));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/loss", losses));
  if (bs.cell_head) ZSNAV_RETURN_IF_ERROR(aw.file().Write("/cell_loss", cell_losses));
  if (bs.fine_cell_head) {
    ZSNAV_RETURN_IF_ERROR(aw.file().Write("/fine_cell_loss", fine_cell_losses));
    ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "fine_cell_head", int64_t{1}));
  }
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "fine_layer", int64_t{bs.fine_layer}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "input", int64_t{bs.input}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "width", int64_t{bs.width}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "stem_pool", int64_t{bs.stem_pool}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "cell_head", int64_t{bs.cell_head}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "classes", int64_t{K}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "samples", int64_t(samples.value().size())));
  return aw.Commit();
}

StatusOr<std::unique_ptr<models::Backbone>> LoadBackbone(const std::string& dir) {
  auto bf = H5File::Open(BackbonePath(dir));
  if (!bf.ok()) return bf.status();
  auto input = bf.value().GetAttrInt("/", "input");
  auto width = bf.value().GetAttrInt("/", "width");
  auto classes = bf.value().GetAttrInt("/", "classes");
  for (const Status* s : {&input.status(), &width.status(), &classes.status()})
    if (!s->ok()) return *s;
  // An attribute of two allowed values, lo or lo + 1. Files written before
  // these attributes existed all had the max-pool, no cell head and the
  // fine map on layer3.
  auto pick = [&](const char* name, int lo, int absent, int* out) -> Status {
    *out = absent;
    if (!bf.value().HasAttr("/", name)) return Status::Ok();
    auto v = bf.value().GetAttrInt("/", name);
    if (!v.ok()) return v.status();
    if (v.value() != lo && v.value() != lo + 1)
      return Status::DataError(BackbonePath(dir) + ": attribute " + name + ": expected " + std::to_string(lo) + " or " +
                               std::to_string(lo + 1) + ", got " + std::to_string(v.value()));
    *out = int(v.value());
    return Status::Ok();
  };
  int stem_pool = 1, cell_head = 0, fine_cell_head = 0, fine_layer = 3;
  ZSNAV_RETURN_IF_ERROR(pick("stem_pool", 0, 1, &stem_pool));
  ZSNAV_RETURN_IF_ERROR(pick("cell_head", 0, 0, &cell_head));
  ZSNAV_RETURN_IF_ERROR(pick("fine_cell_head", 0, 0, &fine_cell_head));
  ZSNAV_RETURN_IF_ERROR(pick("fine_layer", 2, 3, &fine_layer));
  pipeline::Rng init(0);
  auto net = std::make_unique<models::Backbone>(
      models::BackboneConfig{int(input.value()), int(width.value()), int(classes.value()), stem_pool == 1,
                             cell_head == 1, fine_cell_head == 1, fine_layer},
      &init);
  models::CheckpointExtras ex;
  net->ExportBuffers(&ex.buffers);  // names and shapes to read back
  ZSNAV_RETURN_IF_ERROR(models::ReadCheckpoint(bf.value(), models::CollectParams<float>(net.get()), nullptr, &ex));
  net->ImportBuffers(ex.buffers);
  return net;
}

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
