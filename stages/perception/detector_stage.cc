// The detector stage (DETR-style set prediction on the frozen backbone maps
// of the training scenes, known classes only), its evaluation on val, and
// the object buffers per state.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <thread>

#include "data/catalog/catalog.h"
#include "data/render/renderer.h"
#include "data/store/frames.h"
#include "data/store/object_buffers.h"
#include "data/world/scene.h"
#include "graph/state_graph.h"
#include "models/checkpoint.h"
#include "models/nn/optim.h"
#include "pipeline/artifact.h"
#include "pipeline/json_config.h"
#include "pipeline/log.h"
#include "pipeline/rng.h"
#include "stages/perception/perception_stages.h"
#include "stages/world/render_context.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;

std::string DetectorPath(const std::string& dir) { return dir + "/detector.h5"; }
std::string BuffersPath(const std::string& dir, const std::string& scene) { return dir + "/buffers/" + scene + ".h5"; }

DetectorSettings DetectorFor(const data::WorldConfig& cfg) {
  DetectorSettings s;
  auto& n = s.net;
  if (cfg.profile == "paper") {
    // DETR's own: lr 1e-4, clip 0.1, AdamW's weight decay 1e-4, the drop at 2/3 of the schedule.
    n.d = 256, n.heads = 8, n.ffn = 2048, n.enc_layers = 6, n.dec_layers = 6, n.queries = 100, n.dn_groups = 5;
    s.steps = 60000, s.batch = 32, s.min_pixels = 100, s.lr = 1e-4, s.clip = 0.1, s.lr_drop = 2.0 / 3;
    s.weight_decay = 1e-4;
  } else if (cfg.profile == "default") {
    // d 128: 12 training steps/s here against 3.2 for d 256 (6x6 maps),
    // image by image; batched 14.2 (18,000 steps in 21 min). The focal
    // head: val mAP@0.5 0.230 against 0.211 for the softmax on the same
    // maps (2026-12-17); its scores run lower, so a class is present from
    // 0.3 (val precision / recall 0.70 / 0.63; 0.92 / 0.31 at 0.5). The
    // finer map for the last two decoder layers: 0.230 → 0.247 on the
    // 4,800-step backbone, 0.269 → 0.302 on the 9,600-step one, at 29–32
    // steps/s against 39. 24,000 steps: 0.370 → 0.407 on the same maps
    // (2026-12-17), in the time budget since Conv2d and Linear run Eigen's
    // own kernels (Gemm): 26.7 min with the backbone, and 0.353 in that one
    // run, whose backbone came out weaker (presence AP 0.690 against 0.700);
    // lr 1e-3 (0.299) and batch 8 × 32,000 steps (0.346) lost to 5e-4 and
    // batch 16 (2026-12-18). Decoupled weight decay 0.05: the val mean AP
    // over the 14 classes with ≥ 50 boxes 0.416 → 0.447 and 0.437 → 0.450
    // on two backbones' maps (all 18: 0.353 → 0.379, 0.351 → 0.366);
    // channel dropout 0.1 on the input maps did not help (0.411; 2026-12-18).
    // Repeat factor sampling at threshold 0.1 (the rarest class, BasketBall,
    // is in 0.05% of the training images, so its images come round 14.7×
    // as often): val mAP@0.5 0.437 → 0.519, 0.510 → 0.570 over the 14
    // classes with ≥ 50 boxes, on the same maps; 0.03 gave 0.490 / 0.528,
    // 0.3 0.510 / 0.564, and 25 queries with it 0.521 / 0.576 (2026-12-18).
    // With the sampling, 32,000 steps against 24,000: 0.519 → 0.544 and,
    // with the detector's draws of another seed, 0.497 → 0.507 (over the
    // 14: 0.570 → 0.585, 0.547 → 0.556; 2026-12-18), for ≈ 3 min more.
    n.d = 128, n.heads = 8, n.ffn = 256, n.enc_layers = 2, n.dec_layers = 3, n.queries = 16;
    n.dn_groups = 3, n.focal = true, n.fine_layers = 2;
    s.steps = 32000, s.batch = 16, s.min_pixels = 100, s.lr = 5e-4, s.clip = 1.0, s.lr_drop = 0.75;
    s.present_threshold = 0.3, s.weight_decay = 0.05, s.repeat_threshold = 0.1;
  } else {
    n.d = 64, n.heads = 4, n.ffn = 128, n.enc_layers = 1, n.dec_layers = 2, n.queries = 12, n.dn_groups = 2;
    s.steps = 800, s.batch = 8, s.min_pixels = 8, s.lr = 5e-4, s.clip = 1.0, s.lr_drop = 0.75;
    // The tiny detector's scores stay low (val precision / recall 0.31 /
    // 0.04 at 0.3, none above 0.5 but by chance), as the default's do.
    s.present_threshold = 0.3;
  }
  return s;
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

namespace {

std::string DetectorConfigJson(const DetectorSettings& s) {
  const auto& n = s.net;
  Json j{{"d", n.d},
         {"heads", n.heads},
         {"ffn", n.ffn},
         {"enc_layers", n.enc_layers},
         {"dec_layers", n.dec_layers},
         {"queries", n.queries},
         {"anchors", n.anchors},
         {"channels", n.channels},
         {"map_side", n.map_side},
         {"classes", n.classes},
         {"steps", s.steps},
         {"batch", s.batch},
         {"threads", s.threads},
         {"lr", s.lr},
         {"clip", s.clip},
         {"lr_drop", s.lr_drop},
         {"min_pixels", s.min_pixels},
         {"present_threshold", s.present_threshold},
         {"loss", n.focal ? "focal 2 (alpha 0.25, gamma 2) + l1 5 + giou 2, aux at every decoder layer"
                          : "ce 1 (no-object 0.1) + l1 5 + giou 2, aux at every decoder layer"}};
  // Only denoising runs carry its keys: other runs keep their fingerprints.
  if (n.dn_groups > 0)
    j["denoising"] = {{"groups", n.dn_groups}, {"box_noise", n.dn_box_noise}, {"label_noise", n.dn_label_noise}};
  if (n.fine_layers > 0)  // the same for the finer map
    j["fine"] = {{"layers", n.fine_layers}, {"channels", n.fine_channels}, {"side", n.fine_side}};
  if (n.refine) j["refine"] = {{"detach", n.refine_detach}};  // and for box refinement
  if (s.input_dropout > 0) j["input_dropout"] = s.input_dropout;  // and the rest
  if (s.weight_decay > 0) j["weight_decay"] = s.weight_decay;
  if (s.repeat_threshold > 0) j["repeat_threshold"] = s.repeat_threshold;
  return j.dump();
}

// The backbone map's shape, from the features file's attributes.
Status MapShape(const H5File& f, int* channels, int* side) {
  auto c = f.GetAttrInt("/", "channels");
  auto s = f.GetAttrInt("/", "map_side");
  if (!c.ok()) return c.status();
  if (!s.ok()) return s.status();
  *channels = int(c.value()), *side = int(s.value());
  return Status::Ok();
}
// The same for the finer map, which a detector with fine_layers reads.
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
// Whether a features file holds the maps (and finer maps) of a detector's shapes.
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
// One state's detector input (Detector::input_size() values): its map,
// then its finer map when the detector reads one.
Status ReadDetectorInput(const H5File& f, int state, const models::DetectorConfig& n, float* row) {
  const int64_t coarse = int64_t(n.channels) * n.map_side * n.map_side;
  ZSNAV_RETURN_IF_ERROR(f.ReadBlock("/features", hsize_t(state), Dims{1, hsize_t(coarse)}, row));
  if (n.fine_layers == 0) return Status::Ok();
  const int64_t fine = int64_t(n.fine_channels) * n.fine_side * n.fine_side;
  return f.ReadBlock("/fine", hsize_t(state), Dims{1, hsize_t(fine)}, row + coarse);
}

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

std::vector<double> RepeatFactors(const std::vector<DetectorSample>& samples, int classes, double threshold) {
  std::vector<double> r(samples.size(), 1.0);
  if (threshold <= 0 || samples.empty()) return r;
  std::vector<double> f(size_t(classes), 0.0);  // images with a target of each class
  std::vector<char> seen(static_cast<size_t>(classes));
  for (const auto& s : samples) {
    std::fill(seen.begin(), seen.end(), 0);
    for (const auto& t : s.targets) seen[size_t(t.cls)] = 1;
    for (int c = 0; c < classes; ++c) f[size_t(c)] += seen[size_t(c)];
  }
  for (auto& v : f) v /= double(samples.size());
  for (int c = 0; c < classes; ++c)
    ZSNAV_LOG_DEBUG("detector") << "class " << c << ": in " << f[size_t(c)] << " of the training images";
  for (size_t i = 0; i < samples.size(); ++i)
    for (const auto& t : samples[i].targets) r[i] = std::max(r[i], std::sqrt(threshold / f[size_t(t.cls)]));
  return r;
}

void DropChannels(float* row, int channels, int plane, double p, pipeline::Rng* rng) {
  const float keep = float(1 / (1 - p));
  for (int c = 0; c < channels; ++c) {
    const float m = rng->Uniform() < p ? 0.f : keep;
    for (int i = 0; i < plane; ++i) row[int64_t(c) * plane + i] *= m;
  }
}

StatusOr<std::vector<DetectorSample>> BuildDetectorSamples(const std::string& dir, const data::WorldConfig& cfg,
                                                           int split, bool with_perception,
                                                           std::vector<std::string>* scenes) {
  const data::Catalog& cat = data::Catalog::Embedded();
  const auto& known = cat.Targets(cfg.family, data::TargetKind::kKnown);
  const auto& unseen = cat.Targets(cfg.family, data::TargetKind::kUnseen);
  const auto& unknown = cat.Targets(cfg.family, data::TargetKind::kUnknown);
  const DetectorSettings ds = DetectorFor(cfg);
  const double W = cfg.image_width, H = cfg.image_height;
  std::vector<DetectorSample> out;
  WorldPaths w{dir};
  // Training: ListPerceptionTrainingScenes' order, which the detector stage's
  // feature files follow (a sample's `scene` indexes both).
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
    const auto& fs = st.value();
    for (int s = 0; s < fs.num_states(); ++s) {
      DetectorSample b;
      b.scene = si, b.state = s;
      std::vector<std::pair<int, models::DetTarget>> sized;
      for (int k = fs.inst_offsets[size_t(s)]; k < fs.inst_offsets[size_t(s) + 1]; ++k) {
        const int cls = scene.value().instances[size_t(fs.inst_ids[size_t(k)] - 1)].class_id;
        const auto it = std::find(known.begin(), known.end(), cls);
        const int32_t* bb = &fs.inst_bbox[size_t(k) * 4];
        const models::Box xyxy{bb[0] / W, bb[1] / H, (bb[2] + 1) / W, (bb[3] + 1) / H};
        if (it == known.end()) {  // unknown (and, in val/test, unseen): background
          auto in = [cls](const std::vector<int>& v) { return std::find(v.begin(), v.end(), cls) != v.end(); };
          if (in(unseen)) b.unseen_boxes.push_back(xyxy);
          if (in(unknown)) b.unknown_boxes.push_back(xyxy);
          continue;  // furniture and structure (no target kind) are neither
        }
        models::GroundTruth g;
        g.cls = int(it - known.begin());
        g.xyxy = xyxy;
        g.ignore = fs.inst_pixels[size_t(k)] < ds.min_pixels;
        b.truths.push_back(g);
        if (g.ignore) continue;
        models::DetTarget t;
        t.cls = g.cls;
        t.cxcywh = {(xyxy[0] + xyxy[2]) / 2, (xyxy[1] + xyxy[3]) / 2, xyxy[2] - xyxy[0], xyxy[3] - xyxy[1]};
        sized.push_back({fs.inst_pixels[size_t(k)], t});
      }
      // More objects than queries: keep the largest (stable, so deterministic).
      std::stable_sort(sized.begin(), sized.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
      if (int(sized.size()) > ds.net.queries) sized.resize(size_t(ds.net.queries));
      for (auto& p : sized) b.targets.push_back(p.second);
      out.push_back(std::move(b));
    }
  }
  if (out.empty())
    return Status::DataError(dir + ": no " + std::string(data::kSplits[split]) + "-scene frames for the detector");
  return out;
}

Status RunDetectorStage(const std::string& dir, const data::WorldConfig& cfg, const StageOptions& opt, bool* skipped) {
  return RunDetectorStage(dir, cfg, DetectorFor(cfg), opt, skipped);
}

Status RunDetectorStage(const std::string& dir, const data::WorldConfig& cfg, DetectorSettings ds,
                        const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefuseImported(cfg, "detector"));
  const data::Catalog& cat = data::Catalog::Embedded();
  ds.net.classes = static_cast<int>(cat.Targets(cfg.family, data::TargetKind::kKnown).size());
  WorldPaths w{dir};
  auto bi = pipeline::CheckArtifact(BackbonePath(dir), "backbone", kBackboneSchema);
  if (!bi.ok()) return bi.status();
  pipeline::Provenance p;
  p.stage = "detector";
  p.schema_version = kDetectorSchema;
  p.inputs["seed"] = std::to_string(cfg.seed);
  p.inputs["backbone"] = bi.value().fingerprint;
  std::vector<H5File> feats;
  for (const auto& spec : data::ListPerceptionTrainingScenes(cfg)) {
    auto f = OpenFeatures(dir, spec.name);
    if (!f.ok()) return f.status();
    auto ri = pipeline::CheckArtifact(w.frames(spec.name), "render", kFramesSchema);
    if (!ri.ok()) return ri.status();
    p.inputs["features/" + spec.name] = f.value().info.fingerprint;
    p.inputs["frames/" + spec.name] = ri.value().fingerprint;
    ZSNAV_RETURN_IF_ERROR(MapShape(f.value().file, &ds.net.channels, &ds.net.map_side));
    if (ds.net.fine_layers > 0)
      ZSNAV_RETURN_IF_ERROR(FineMapShape(f.value().file, ds.net.fine_layers, &ds.net.fine_channels, &ds.net.fine_side));
    feats.push_back(std::move(f.value().file));
  }
  p.config_json = DetectorConfigJson(ds);
  *skipped = !opt.force && pipeline::IsUpToDate(DetectorPath(dir), p);
  if (*skipped) return Status::Ok();

  std::vector<std::string> names;
  auto samples = BuildDetectorSamples(dir, cfg, 0, true, &names);  // scenes in `feats`' order
  if (!samples.ok()) return samples.status();
  pipeline::Rng init(pipeline::SplitSeed(cfg.seed, "detector/init", 0));
  models::Detector<float> net(ds.net, &init);
  auto params = models::CollectParams<float>(&net);
  // Worker copies read the main weights (fast pointers) and keep their own
  // gradients; the batch is split between them in a fixed order.
  const int T = std::max(1, ds.threads);
  std::vector<models::Detector<float>> workers(size_t(T), net);
  std::vector<std::vector<models::Param<float>*>> wparams;
  for (auto& wk : workers) {
    wparams.push_back(models::CollectParams<float>(&wk));
    for (size_t i = 0; i < params.size(); ++i) wparams.back()[i]->fast = &params[i]->value;
  }
  models::AdamOptions ao;
  ao.lr = ds.lr;
  ao.eps = 1e-8;
  ao.amsgrad = false;
  ao.weight_decay = ds.weight_decay;
  models::Adam<float> adam(params, ao);
  const models::SetLossWeights lw = ds.net.focal ? models::SetLossWeights::Focal() : models::SetLossWeights();
  // Repeat factor sampling draws each image with weight its factor; without
  // it the draws are uniform (rng.Below), as before it existed.
  std::optional<pipeline::WeightedIndex> weighted;
  if (ds.repeat_threshold > 0) {
    const auto r = RepeatFactors(samples.value(), ds.net.classes, ds.repeat_threshold);
    weighted.emplace(r);
    ZSNAV_LOG_INFO("detector") << "repeat factor sampling (threshold " << ds.repeat_threshold << "): " << r.size()
                               << " images, weight " << weighted->total() << " (mean factor "
                               << weighted->total() / double(r.size()) << ", largest "
                               << *std::max_element(r.begin(), r.end()) << ")";
  }
  auto draw = [&](pipeline::Rng* rng) -> const DetectorSample& {
    const auto& all = samples.value();
    return all[weighted ? (*weighted)(rng) : rng->Below(all.size())];
  };
  // A step's batch: its images' maps, samples and loss normalisers. The
  // next step's is read on a side thread while this one trains (in perf the
  // reads were ≈ 5% of the stage's samples, on one thread while the other
  // core waited); only that thread touches the HDF5 files meanwhile.
  struct Batch {
    models::Mat<float> x;
    std::vector<const DetectorSample*> samples;
    double ce_norm = 0, nb = 0;
    Status status;
  };
  auto read_batch = [&](int step, Batch* bt) {
    pipeline::Rng rng(pipeline::SplitSeed(cfg.seed, "detector/batch", uint64_t(step)));
    bt->x.resize(ds.batch, net.input_size());
    bt->samples.assign(size_t(ds.batch), nullptr);
    bt->ce_norm = 0, bt->nb = 0;
    for (int b = 0; b < ds.batch; ++b) {
      const auto& s = draw(&rng);
      bt->samples[size_t(b)] = &s;
      bt->status = ReadDetectorInput(feats[size_t(s.scene)], s.state, ds.net, bt->x.row(b).data());
      if (!bt->status.ok()) return;
      if (ds.input_dropout > 0) {  // its own draws: the batches stay those of runs without it
        pipeline::Rng drop(
            pipeline::SplitSeed(cfg.seed, "detector/input_dropout", uint64_t(step) * uint64_t(ds.batch) + uint64_t(b)));
        float* row = bt->x.row(b).data();
        const auto& n = ds.net;
        DropChannels(row, n.channels, n.map_side * n.map_side, ds.input_dropout, &drop);
        if (n.fine_layers > 0)
          DropChannels(row + int64_t(n.channels) * n.map_side * n.map_side, n.fine_channels, n.fine_side * n.fine_side,
                       ds.input_dropout, &drop);
      }
      const double t = double(s.targets.size());
      bt->ce_norm += t + lw.no_object * (ds.net.queries - t), bt->nb += t;
    }
    bt->nb = std::max(bt->nb, 1.0);
  };
  Batch current, next;
  if (ds.steps > 0) read_batch(0, &current);
  std::vector<float> losses, ce, l1, giou, dnl;
  for (int step = 0; step < ds.steps; ++step) {
    ZSNAV_RETURN_IF_ERROR(current.status);
    std::thread reader;
    if (step + 1 < ds.steps) reader = std::thread(read_batch, step + 1, &next);
    // Joined on every path out of this step (an error returns mid-step).
    struct Join {
      std::thread* t;
      ~Join() {
        if (t->joinable()) t->join();
      }
    } join{&reader};
    const models::Mat<float>& x = current.x;
    const std::vector<const DetectorSample*>& batch = current.samples;
    const double ce_norm = current.ce_norm, nb = current.nb;
    std::vector<models::SetLossTerms> terms(size_t(ds.batch));
    // Each worker takes images t, t + T, ... of the batch in one pass.
    auto work = [&](int t) {
      models::ZeroGrad<float>(&workers[size_t(t)]);
      std::vector<const float*> maps;
      std::vector<const std::vector<models::DetTarget>*> targets;
      std::vector<pipeline::Rng> noise;
      std::vector<pipeline::Rng*> noise_ptr;
      for (int b = t; b < ds.batch; b += T) {
        maps.push_back(x.row(b).data()), targets.push_back(&batch[size_t(b)]->targets);
        noise.emplace_back(
            pipeline::SplitSeed(cfg.seed, "detector/dn", uint64_t(step) * uint64_t(ds.batch) + uint64_t(b)));
      }
      for (auto& n : noise) noise_ptr.push_back(&n);
      const auto got = workers[size_t(t)].TrainBatch(maps, targets, lw, ce_norm, nb, noise_ptr);
      for (size_t i = 0; i < got.size(); ++i) terms[size_t(t) + i * size_t(T)] = got[i];
    };
    std::vector<std::thread> pool;
    for (int t = 1; t < T; ++t) pool.emplace_back(work, t);
    work(0);
    for (auto& th : pool) th.join();
    for (size_t i = 0; i < params.size(); ++i) {
      params[i]->grad = wparams[0][i]->grad;
      for (int t = 1; t < T; ++t) params[i]->grad += wparams[size_t(t)][i]->grad;
    }
    double sce = 0, sl1 = 0, sg = 0;
    double sdn = 0;
    for (const auto& tm : terms) sce += tm.ce, sl1 += tm.l1, sg += tm.giou, sdn += tm.dn;
    const double loss = sce + sl1 + sg;
    if (!std::isfinite(loss + sdn))
      return Status::DataError("detector: non-finite loss at step " + std::to_string(step));
    ZSNAV_RETURN_IF_ERROR(models::CheckFiniteGradients(params, step));
    models::ClipGradNorm(params, ds.clip);
    adam.SetLearningRate(step >= int(ds.lr_drop * ds.steps) ? ds.lr / 10 : ds.lr);
    adam.Step();
    losses.push_back(float(loss)), ce.push_back(float(sce)), l1.push_back(float(sl1)), giou.push_back(float(sg));
    dnl.push_back(float(sdn));
    if (opt.progress) opt.progress->Update(step + 1, ds.steps);
    if (reader.joinable()) reader.join();
    std::swap(current, next);
  }
  pipeline::ArtifactWriter aw;
  ZSNAV_RETURN_IF_ERROR(aw.Open(DetectorPath(dir), p));
  models::CheckpointExtras ex;
  ex.counters["steps"] = ds.steps;
  ZSNAV_RETURN_IF_ERROR(models::WriteCheckpoint(&aw.file(), params, nullptr, ex));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/loss", losses));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/loss_ce", ce));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/loss_l1", l1));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/loss_giou", giou));
  if (ds.net.focal) ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "focal", int64_t{1}));
  if (ds.net.fine_layers > 0)
    for (const auto& [name, v] : {std::pair<const char*, int>{"fine_layers", ds.net.fine_layers},
                                  {"fine_channels", ds.net.fine_channels},
                                  {"fine_side", ds.net.fine_side}})
      ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", name, int64_t{v}));
  if (ds.net.refine) {
    ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "refine", int64_t{1}));
    ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "refine_detach", int64_t{ds.net.refine_detach ? 1 : 0}));
  }
  if (ds.net.dn_groups > 0) {
    ZSNAV_RETURN_IF_ERROR(aw.file().Write("/loss_dn", dnl));
    ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "dn_groups", int64_t{ds.net.dn_groups}));
  }
  const auto& n = ds.net;
  const std::pair<const char*, int> attrs[] = {{"d", n.d},
                                               {"heads", n.heads},
                                               {"ffn", n.ffn},
                                               {"enc_layers", n.enc_layers},
                                               {"dec_layers", n.dec_layers},
                                               {"queries", n.queries},
                                               {"channels", n.channels},
                                               {"map_side", n.map_side},
                                               {"classes", n.classes},
                                               {"anchors", n.anchors ? 1 : 0}};
  for (const auto& a : attrs) ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", a.first, int64_t{a.second}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "samples", int64_t(samples.value().size())));
  return aw.Commit();
}

StatusOr<models::Detector<float>> LoadDetector(const std::string& dir) {
  auto d = OpenDerived(DetectorPath(dir), "detector", kDetectorSchema, BackbonePath(dir), "backbone", kBackboneSchema);
  if (!d.ok()) return d.status();
  const H5File& f = d.value().file;
  models::DetectorConfig c;
  int anchors = 0;
  const std::pair<const char*, int*> attrs[] = {{"d", &c.d},
                                                {"heads", &c.heads},
                                                {"ffn", &c.ffn},
                                                {"enc_layers", &c.enc_layers},
                                                {"dec_layers", &c.dec_layers},
                                                {"queries", &c.queries},
                                                {"channels", &c.channels},
                                                {"map_side", &c.map_side},
                                                {"classes", &c.classes},
                                                {"anchors", &anchors}};
  for (const auto& a : attrs) {
    auto v = f.GetAttrInt("/", a.first);
    if (!v.ok()) return v.status();
    *a.second = int(v.value());
  }
  c.anchors = anchors != 0;
  // Written only by focal training (absent: the softmax head).
  if (f.HasAttr("/", "focal")) {
    auto v = f.GetAttrInt("/", "focal");
    if (!v.ok()) return v.status();
    if (v.value() != 0 && v.value() != 1)
      return Status::DataError(DetectorPath(dir) + ": attribute focal: expected 0 or 1, got " +
                               std::to_string(v.value()));
    c.focal = v.value() == 1;
  }
  // Written only by denoising training (its label embedding is stored too).
  if (f.HasAttr("/", "dn_groups")) {
    auto g = f.GetAttrInt("/", "dn_groups");
    if (!g.ok()) return g.status();
    c.dn_groups = int(g.value());
  }
  // Written only for a detector with box refinement (the detach flag only
  // matters to training; it is recorded to say how the weights were made).
  if (f.HasAttr("/", "refine")) {
    for (const auto& [name, flag] :
         {std::pair<const char*, bool*>{"refine", &c.refine}, {"refine_detach", &c.refine_detach}}) {
      auto v = f.GetAttrInt("/", name);
      if (!v.ok()) return v.status();
      if (v.value() != 0 && v.value() != 1)
        return Status::DataError(DetectorPath(dir) + ": attribute " + name + ": expected 0 or 1, got " +
                                 std::to_string(v.value()));
      *flag = v.value() == 1;
    }
  }
  // Written only for a detector that reads the finer map.
  if (f.HasAttr("/", "fine_layers")) {
    const std::pair<const char*, int*> fine[] = {
        {"fine_layers", &c.fine_layers}, {"fine_channels", &c.fine_channels}, {"fine_side", &c.fine_side}};
    for (const auto& a : fine) {
      auto v = f.GetAttrInt("/", a.first);
      if (!v.ok()) return v.status();
      *a.second = int(v.value());
    }
    if (c.fine_layers < 1 || c.fine_layers > c.dec_layers || c.fine_channels < 1 || c.map_side < 1 ||
        c.fine_side < c.map_side || c.fine_side % c.map_side != 0)
      return Status::DataError(DetectorPath(dir) + ": attributes fine_layers / fine_channels / fine_side: expected " +
                               "1.." + std::to_string(c.dec_layers) + " layers and a side that is a multiple of " +
                               "map_side " + std::to_string(c.map_side) + ", got " + std::to_string(c.fine_layers) +
                               " / " + std::to_string(c.fine_channels) + " / " + std::to_string(c.fine_side));
  }
  pipeline::Rng init(0);
  models::Detector<float> net(c, &init);
  models::CheckpointExtras ex;
  ZSNAV_RETURN_IF_ERROR(models::ReadCheckpoint(f, models::CollectParams<float>(&net), nullptr, &ex));
  return net;
}

namespace {

// The per-class best query of one image's final predictions.
struct BestQuery {
  int query = -1;
  double score = 0;
};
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

}  // namespace

Status CheckIou(double iou, const std::string& what) {
  if (iou > 0 && iou <= 1) return Status::Ok();
  char got[32];
  std::snprintf(got, sizeof(got), "%g", iou);
  return Status::InvalidArgument(what + ": expected in (0, 1], got " + got);
}

StatusOr<DetectorEvaluation> EvaluateDetector(const std::string& dir, const data::WorldConfig& cfg, int split,
                                              int max_states_per_scene, double iou) {
  ZSNAV_RETURN_IF_ERROR(CheckIou(iou, "EvaluateDetector(): iou"));
  const data::Catalog& cat = data::Catalog::Embedded();
  auto net = LoadDetector(dir);
  if (!net.ok()) return net.status();
  const DetectorSettings ds = DetectorFor(cfg);
  std::vector<std::string> names;
  auto samples = BuildDetectorSamples(dir, cfg, split, false, &names);
  if (!samples.ok()) return samples.status();
  std::vector<H5File> feats;
  for (const auto& n : names) {
    auto f = OpenFeatures(dir, n);
    if (!f.ok()) return f.status();
    ZSNAV_RETURN_IF_ERROR(CheckDetectorInputs(f.value().file, net.value().config()));
    feats.push_back(std::move(f.value().file));
  }
  std::vector<std::string> bnames;
  auto bsamples = BuildBackboneSamples(dir, cfg, split, false, &bnames);
  if (!bsamples.ok()) return bsamples.status();
  ZSNAV_CHECK(bnames == names && bsamples.value().size() == samples.value().size())
      << "EvaluateDetector(): backbone and detector samples differ";
  auto backbone = LoadBackbone(dir);
  if (!backbone.ok()) return backbone.status();
  DetectorEvaluation e;
  e.has_cell_head = backbone.value()->config().cell_head;
  std::vector<H5File> frames;  // the instance masks, for the cell head's targets
  for (const auto& n : e.has_cell_head ? names : std::vector<std::string>{}) {
    auto f = H5File::Open(WorldPaths{dir}.frames(n));
    if (!f.ok()) return f.status();
    frames.push_back(std::move(f.value()));
  }
  e.split = data::kSplits[split];
  for (int c : cat.Targets(cfg.family, data::TargetKind::kKnown)) e.names.push_back(cat.classes()[size_t(c)].name);
  const auto& dc = net.value().config();
  const int64_t row = int64_t(dc.channels) * dc.map_side * dc.map_side;
  std::vector<float> input(size_t(net.value().input_size()));
  std::vector<std::vector<models::Detection>> dets, dets1;
  std::vector<std::vector<models::GroundTruth>> gts, gts_unseen, gts_others;
  int64_t tp = 0, fp = 0, fn = 0;
  constexpr int kSweep = 9;  // thresholds 0.1 .. 0.9
  int64_t stp[kSweep] = {}, sfp[kSweep] = {}, sfn[kSweep] = {};
  std::vector<int> per_scene(names.size(), 0);
  const int K = dc.classes;
  std::vector<std::vector<float>> pscore(static_cast<size_t>(K));
  std::vector<std::vector<uint8_t>> plabel(static_cast<size_t>(K));
  models::Mat<float> map(1, row), plogits, clogits;
  const int cells = dc.map_side * dc.map_side;
  std::vector<std::vector<float>> cscore(static_cast<size_t>(K));
  std::vector<std::vector<uint8_t>> clabel(static_cast<size_t>(K));
  std::vector<uint16_t> mask(size_t(cfg.image_height) * cfg.image_width);
  std::vector<float> ctarget(size_t(K) * cells);
  for (size_t i = 0; i < samples.value().size(); ++i) {
    const auto& s = samples.value()[i];
    const auto& b = bsamples.value()[i];
    ZSNAV_CHECK(b.scene == s.scene && b.state == s.state) << "EvaluateDetector(): sample " << i << " differs";
    if (max_states_per_scene > 0 && per_scene[size_t(s.scene)]++ >= max_states_per_scene) continue;
    ZSNAV_RETURN_IF_ERROR(ReadDetectorInput(feats[size_t(s.scene)], s.state, dc, input.data()));
    map = Eigen::Map<const models::Mat<float>>(input.data(), 1, row);
    backbone.value()->LogitsOfMaps(map, &plogits);
    for (int c = 0; c < K; ++c)
      pscore[size_t(c)].push_back(plogits(0, c)), plabel[size_t(c)].push_back(b.labels[size_t(c)] > 0);
    if (e.has_cell_head) {
      ZSNAV_RETURN_IF_ERROR(frames[size_t(s.scene)].ReadBlock(
          "/instance", hsize_t(s.state), Dims{1, hsize_t(cfg.image_height), hsize_t(cfg.image_width)}, mask.data()));
      CellTargets(mask.data(), cfg.image_height, cfg.image_width, dc.map_side, b, K, ctarget.data());
      backbone.value()->CellLogitsOfMaps(map, &clogits);
      for (int c = 0; c < K; ++c)
        for (int j = 0; j < cells; ++j)
          cscore[size_t(c)].push_back(clogits(0, c * cells + j)),
              clabel[size_t(c)].push_back(ctarget[size_t(c) * cells + j] > 0);
    }
    models::Detector<float>::Output out;
    net.value().Forward(input.data(), &out, nullptr);
    dets.push_back(models::PostprocessTopK(out.logits.back(), out.boxes.back(), kDetectionsPerImage, dc.focal));
    dets1.push_back(models::Postprocess(out.logits.back(), out.boxes.back(), dc.focal));
    gts.push_back(s.truths);
    // The diagnostics: each other object's box, ignored for every known class.
    auto with_ignored = [&](const std::vector<models::Box>& boxes, std::vector<models::GroundTruth> g) {
      for (const auto& box : boxes)
        for (int c = 0; c < K; ++c) g.push_back({c, box, true});
      return g;
    };
    gts_unseen.push_back(with_ignored(s.unseen_boxes, s.truths));
    e.images_with_unseen += !s.unseen_boxes.empty();
    gts_others.push_back(with_ignored(s.unknown_boxes, gts_unseen.back()));
    // The buffers' present flags against the classes really there.
    const auto best = BestPerClass(out, dc);
    std::vector<char> there(best.size(), 0);
    for (const auto& t : s.targets) there[size_t(t.cls)] = 1;
    for (size_t c = 0; c < best.size(); ++c) {
      const bool said = best[c].score >= ds.present_threshold;
      tp += said && there[c], fp += said && !there[c], fn += !said && there[c];
      for (int k = 0; k < kSweep; ++k) {
        const bool at = best[c].score >= 0.1 * (k + 1);
        stp[k] += at && there[c], sfp[k] += at && !there[c], sfn[k] += !at && there[c];
      }
    }
  }
  e.images = int(dets.size());
  e.iou = iou;
  e.ap = models::AveragePrecision(dets, gts, dc.classes, iou);
  e.ap_one_per_query = models::AveragePrecision(dets1, gts, dc.classes, iou);
  const double cell = 1.0 / (double(dc.map_side) * dc.map_side);
  e.ap_within_cell = models::AveragePrecision(dets, gts, dc.classes, iou, {0, cell});
  e.ap_larger = models::AveragePrecision(dets, gts, dc.classes, iou, {cell, std::numeric_limits<double>::infinity()});
  double stable_sum = 0;
  for (int c = 0; c < K; ++c)
    if (e.ap.positives[size_t(c)] >= kStableApBoxes) stable_sum += e.ap.ap[size_t(c)], ++e.stable_classes;
  e.map_stable = e.stable_classes ? stable_sum / e.stable_classes : 0.0;
  e.ap_unseen_ignored = models::AveragePrecision(dets, gts_unseen, dc.classes, iou);
  e.ap_others_ignored = models::AveragePrecision(dets, gts_others, dc.classes, iou);
  e.precision = tp + fp ? double(tp) / double(tp + fp) : 0.0;
  e.recall = tp + fn ? double(tp) / double(tp + fn) : 0.0;
  for (int k = 0; k < kSweep; ++k) {
    e.sweep_threshold.push_back(0.1 * (k + 1));
    e.sweep_precision.push_back(stp[k] + sfp[k] ? double(stp[k]) / double(stp[k] + sfp[k]) : 0.0);
    e.sweep_recall.push_back(stp[k] + sfn[k] ? double(stp[k]) / double(stp[k] + sfn[k]) : 0.0);
  }
  auto mean = [](const std::vector<double>& v) {
    double sum = 0;
    int n = 0;
    for (double a : v)
      if (!std::isnan(a)) sum += a, ++n;
    return n ? sum / n : 0.0;
  };
  for (int c = 0; c < K; ++c) e.presence_ap.push_back(models::RankingAp(pscore[size_t(c)], plabel[size_t(c)]));
  e.presence_map = mean(e.presence_ap);
  if (e.has_cell_head) {
    for (int c = 0; c < K; ++c) e.cell_ap.push_back(models::RankingAp(cscore[size_t(c)], clabel[size_t(c)]));
    e.cell_map = mean(e.cell_ap);
  }
  return e;
}

std::string DetectorEvaluationMarkdown(const DetectorEvaluation& e) {
  char line[200];
  std::snprintf(line, sizeof(line), "| class | AP@%g | boxes | backbone presence AP |%s\n|---|---:|---:|---:|%s\n",
                e.iou, e.has_cell_head ? " backbone cell AP |" : "", e.has_cell_head ? "---:|" : "");
  std::string md = line;
  auto ap = [](double v) {
    char b[16];
    if (std::isnan(v)) return std::string("n/a");
    std::snprintf(b, sizeof(b), "%.3f", v);
    return std::string(b);
  };
  for (size_t c = 0; c < e.names.size(); ++c) {
    std::snprintf(line, sizeof(line), "| %s | %s | %d | %s |%s\n", e.names[c].c_str(), ap(e.ap.ap[c]).c_str(),
                  e.ap.positives[c], ap(e.presence_ap[c]).c_str(),
                  e.has_cell_head ? (" " + ap(e.cell_ap[c]) + " |").c_str() : "");
    md += line;
  }
  std::snprintf(line, sizeof(line), "| **mean** | **%.3f** | | %.3f |%s\n\n", e.ap.mean, e.presence_map,
                e.has_cell_head ? (" " + ap(e.cell_map) + " |").c_str() : "");
  md += line;
  std::snprintf(line, sizeof(line), "%s split, %d images; object buffers' present flags: precision %.3f, recall %.3f\n",
                e.split.c_str(), e.images, e.precision, e.recall);
  md += line;
  md += "present flags by threshold (precision/recall):";
  for (size_t k = 0; k < e.sweep_threshold.size(); ++k) {
    std::snprintf(line, sizeof(line), " %.1f %.2f/%.2f", e.sweep_threshold[k], e.sweep_precision[k], e.sweep_recall[k]);
    md += line;
  }
  md += "\n";
  auto boxes = [](const models::ApResult& r) {
    int n = 0;
    for (int p : r.positives) n += p;
    return n;
  };
  std::snprintf(line, sizeof(line), "by size: within one map cell %.4f (%d boxes), larger %.4f (%d boxes)\n",
                e.ap_within_cell.mean, boxes(e.ap_within_cell), e.ap_larger.mean, boxes(e.ap_larger));
  md += line;
  std::snprintf(line, sizeof(line),
                "detections on unseen objects not counted: %.4f; on unseen or unknown ones: %.4f (%d images with an "
                "unseen object)\n",
                e.ap_unseen_ignored.mean, e.ap_others_ignored.mean, e.images_with_unseen);
  md += line;
  std::snprintf(line, sizeof(line), "over the %d classes with at least %d boxes: %.4f\n", e.stable_classes,
                kStableApBoxes, e.map_stable);
  md += line;
  std::snprintf(line, sizeof(line), "one detection per query (DETR's PostProcess): mAP@%g %.4f\n", e.iou,
                e.ap_one_per_query.mean);
  md += line;
  std::snprintf(line, sizeof(line), "mAP@%g: %.4f\n", e.iou, e.ap.mean);
  return md + line;
}

std::string DetectorEvaluationJson(const DetectorEvaluation& e) {
  Json per = Json::object();
  auto num = [](double v) { return std::isnan(v) ? Json(nullptr) : Json(v); };
  for (size_t c = 0; c < e.names.size(); ++c) {
    per[e.names[c]] =
        Json{{"ap", num(e.ap.ap[c])}, {"boxes", e.ap.positives[c]}, {"backbone_presence_ap", num(e.presence_ap[c])}};
    if (e.has_cell_head) per[e.names[c]]["backbone_cell_ap"] = num(e.cell_ap[c]);
  }
  Json j{{"split", e.split},
         {"images", e.images},
         {"iou", e.iou},
         {"map", e.ap.mean},
         {"map_one_per_query", e.ap_one_per_query.mean},
         {"detections_per_image", kDetectionsPerImage},
         {"map_within_cell", e.ap_within_cell.mean},
         {"map_larger", e.ap_larger.mean},
         {"map_unseen_ignored", e.ap_unseen_ignored.mean},
         {"map_unseen_unknown_ignored", e.ap_others_ignored.mean},
         {"images_with_unseen", e.images_with_unseen},
         {"map_stable", e.map_stable},
         {"stable_classes", e.stable_classes},
         {"stable_min_boxes", kStableApBoxes},
         {"per_class", per},
         {"backbone_presence_map", e.presence_map},
         {"present_precision", e.precision},
         {"present_recall", e.recall},
         {"present_sweep",
          {{"threshold", e.sweep_threshold}, {"precision", e.sweep_precision}, {"recall", e.sweep_recall}}}};
  if (e.has_cell_head) j["backbone_cell_map"] = e.cell_map;
  return j.dump(2);
}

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
  const DetectorSettings ds = DetectorFor(cfg);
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
