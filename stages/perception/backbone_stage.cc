#include "stages/perception/backbone_stage.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "data/catalog/catalog.h"
#include "models/checkpoint.h"
#include "models/nn/optim.h"
#include "models/nn/parallel.h"
#include "pipeline/json_config.h"
#include "pipeline/rng.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;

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

}  // namespace

StatusOr<std::vector<BackboneSample>> BuildBackboneSamples(const std::string& dir, const data::WorldConfig& cfg,
                                                           int split, bool with_perception,
                                                           std::vector<std::string>* scenes) {
  const auto& known = data::Catalog::Embedded().Targets(cfg.family, data::TargetKind::kKnown);
  std::vector<BackboneSample> out;
  ZSNAV_RETURN_IF_ERROR(ForEachLabelledFrame(dir, cfg, split, with_perception, scenes, [&](const LabelledFrame& f) {
    BackboneSample b;
    b.scene = f.scene, b.state = f.state;
    b.labels.assign(known.size(), 0.f);
    for (const FrameObject& o : f.objects) {
      if (o.pixels < cfg.min_visible_pixels) continue;
      for (size_t c = 0; c < known.size(); ++c)  // unknown (and, in val / test, unseen): background
        if (known[c] == o.cls) b.labels[c] = 1.f, b.instances.push_back({o.id, int(c)});
    }
    out.push_back(std::move(b));
  }));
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

Status RunBackboneStage(const std::string& dir, const data::WorldConfig& cfg, const StageOptions& opt, bool* skipped) {
  return RunBackboneStage(dir, cfg, BackboneFor(cfg), opt, skipped);
}

Status RunBackboneStage(const std::string& dir, const data::WorldConfig& cfg, const BackboneSettings& bs,
                        const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefuseImported(cfg, "backbone"));
  std::string invalid;
  if (!bs.Validate(&invalid)) return Status::InvalidArgument("backbone settings: " + invalid);
  const data::Catalog& cat = data::Catalog::Embedded();
  const int K = static_cast<int>(cat.Targets(cfg.family, data::TargetKind::kKnown).size());
  WorldPaths w{dir};
  pipeline::Provenance p;
  p.stage = "backbone";
  p.schema_version = kBackboneSchema;
  p.config_json = BackboneConfigJson(bs, K);
  p.inputs["seed"] = std::to_string(cfg.seed);
  ZSNAV_RETURN_IF_ERROR(AddTrainingFrames(dir, cfg, &p));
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
        if (mirror) models::MirrorImage(mask.data(), cfg.image_height, cfg.image_width, 1);
      }
      for (int c = 0; c < K; ++c) y(b, c) = s.labels[size_t(c)];
      if (!crop) {
        ZSNAV_RETURN_IF_ERROR(
            ReadFrame(frames[size_t(s.scene)], s.state, cfg.image_height, cfg.image_width, mirror, rgb.data()));
        if (bs.jitter > 0) models::JitterFrame(rgb.data(), cfg.image_height, cfg.image_width, bs.jitter, &rng);
        ZSNAV_RETURN_IF_ERROR(ResizeFrame(rgb.data(), cfg.image_height, cfg.image_width, side, x.row(b).data()));
      } else {
        const int H = cfg.image_height, W = cfg.image_width;
        const int c = std::max(1, int(std::lround((bs.crop_min + (1 - bs.crop_min) * rng.Uniform()) * std::min(H, W))));
        const int x0 = int(rng.Below(uint64_t(W - c + 1))), y0 = int(rng.Below(uint64_t(H - c + 1)));
        ZSNAV_RETURN_IF_ERROR(ReadFrame(frames[size_t(s.scene)], s.state, H, W, mirror, rgb.data()));
        zoomed.scene = s.scene, zoomed.state = s.state;
        models::CropTrainingFrame(rgb.data(), mask.data(), H, W, x0, y0, c, s.instances, cfg.min_visible_pixels, K,
                                  y.row(b).data(), &zoomed.instances);
        if (bs.jitter > 0) models::JitterFrame(rgb.data(), H, W, bs.jitter, &rng);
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

}  // namespace zsnav::stages
