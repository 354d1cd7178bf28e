#include "stages/perception/detector_stage.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <thread>

#include "data/catalog/catalog.h"
#include "models/checkpoint.h"
#include "models/nn/optim.h"
#include "models/nn/parallel.h"
#include "models/perception/augment.h"
#include "pipeline/json_config.h"
#include "pipeline/log.h"
#include "pipeline/rng.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;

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

StatusOr<std::vector<DetectorSample>> BuildDetectorSamples(const std::string& dir, const data::WorldConfig& cfg,
                                                           const DetectorSettings& ds, int split,
                                                           bool with_perception, std::vector<std::string>* scenes) {
  const data::Catalog& cat = data::Catalog::Embedded();
  const auto& known = cat.Targets(cfg.family, data::TargetKind::kKnown);
  const auto& unseen = cat.Targets(cfg.family, data::TargetKind::kUnseen);
  const auto& unknown = cat.Targets(cfg.family, data::TargetKind::kUnknown);
  const double W = cfg.image_width, H = cfg.image_height;
  std::vector<DetectorSample> out;
  // Training: ListPerceptionTrainingScenes' order, which the detector stage's
  // feature files follow (a sample's `scene` indexes both).
  ZSNAV_RETURN_IF_ERROR(ForEachLabelledFrame(dir, cfg, split, with_perception, scenes, [&](const LabelledFrame& f) {
    DetectorSample b;
    b.scene = f.scene, b.state = f.state;
    std::vector<std::pair<int, models::DetTarget>> sized;
    for (const FrameObject& o : f.objects) {
      const auto it = std::find(known.begin(), known.end(), o.cls);
      const int32_t* bb = o.bbox;
      const models::Box xyxy{bb[0] / W, bb[1] / H, (bb[2] + 1) / W, (bb[3] + 1) / H};
      if (it == known.end()) {  // unknown (and, in val/test, unseen): background
        auto in = [&o](const std::vector<int>& v) { return std::find(v.begin(), v.end(), o.cls) != v.end(); };
        if (in(unseen)) b.unseen_boxes.push_back(xyxy);
        if (in(unknown)) b.unknown_boxes.push_back(xyxy);
        continue;  // furniture and structure (no target kind) are neither
      }
      models::GroundTruth g;
      g.cls = int(it - known.begin());
      g.xyxy = xyxy;
      g.ignore = o.pixels < ds.min_pixels;
      b.truths.push_back(g);
      if (g.ignore) continue;
      models::DetTarget t;
      t.cls = g.cls;
      t.cxcywh = {(xyxy[0] + xyxy[2]) / 2, (xyxy[1] + xyxy[3]) / 2, xyxy[2] - xyxy[0], xyxy[3] - xyxy[1]};
      sized.push_back({o.pixels, t});
    }
    // More objects than queries: keep the largest (stable, so deterministic).
    std::stable_sort(sized.begin(), sized.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
    if (int(sized.size()) > ds.net.queries) sized.resize(size_t(ds.net.queries));
    for (auto& p : sized) b.targets.push_back(p.second);
    out.push_back(std::move(b));
  }));
  if (out.empty())
    return Status::DataError(dir + ": no " + std::string(data::kSplits[split]) + "-scene frames for the detector");
  return out;
}

StatusOr<std::vector<DetectorSample>> BuildDetectorSamples(const std::string& dir, const data::WorldConfig& cfg,
                                                           int split, bool with_perception,
                                                           std::vector<std::string>* scenes) {
  return BuildDetectorSamples(dir, cfg, DetectorFor(cfg), split, with_perception, scenes);
}

Status RunDetectorStage(const std::string& dir, const data::WorldConfig& cfg, const StageOptions& opt, bool* skipped) {
  return RunDetectorStage(dir, cfg, DetectorFor(cfg), opt, skipped);
}

Status RunDetectorStage(const std::string& dir, const data::WorldConfig& cfg, DetectorSettings ds,
                        const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefuseImported(cfg, "detector"));
  std::string invalid;
  if (!ds.Validate(&invalid)) return Status::InvalidArgument("detector settings: " + invalid);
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
  auto samples = BuildDetectorSamples(dir, cfg, ds, 0, true, &names);  // scenes in `feats`' order
  if (!samples.ok()) return samples.status();
  pipeline::Rng init(pipeline::SplitSeed(cfg.seed, "detector/init", 0));
  models::Detector<float> net(ds.net, &init);
  auto params = models::CollectParams<float>(&net);
  // The batch is split between worker copies in a fixed order.
  models::GradientWorkers<models::Detector<float>> workers(net, params, ds.threads);
  const int T = workers.size();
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
        models::DropChannels(row, n.channels, n.map_side * n.map_side, ds.input_dropout, &drop);
        if (n.fine_layers > 0)
          models::DropChannels(row + int64_t(n.channels) * n.map_side * n.map_side, n.fine_channels, n.fine_side * n.fine_side,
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
      models::ZeroGrad<float>(&workers[t]);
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
      const auto got = workers[t].TrainBatch(maps, targets, lw, ce_norm, nb, noise_ptr);
      for (size_t i = 0; i < got.size(); ++i) terms[size_t(t) + i * size_t(T)] = got[i];
    };
    std::vector<std::thread> pool;
    for (int t = 1; t < T; ++t) pool.emplace_back(work, t);
    work(0);
    for (auto& th : pool) th.join();
    workers.SumGradients();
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

StatusOr<DetectorSettings> TrainedDetectorSettings(const std::string& dir, const data::WorldConfig& cfg) {
  auto info = pipeline::CheckArtifact(DetectorPath(dir), "detector", kDetectorSchema);
  if (!info.ok()) return info.status();
  return TrainedDetectorSettings(dir, cfg, info.value());
}

StatusOr<DetectorSettings> TrainedDetectorSettings(const std::string& dir, const data::WorldConfig& cfg,
                                                  const pipeline::ArtifactInfo& detector) {
  DetectorSettings ds = DetectorFor(cfg);
  Json j;
  try {
    j = Json::parse(detector.config_json);
  } catch (const std::exception& e) {
    return Status::DataError(DetectorPath(dir) + ": zsnav_config: expected JSON, found an unreadable value (" + e.what() +
                             ")");
  }
  try {
    if (j.contains("min_pixels")) ds.min_pixels = j["min_pixels"].get<int>();
    if (j.contains("present_threshold")) ds.present_threshold = j["present_threshold"].get<double>();
    if (j.contains("queries")) ds.net.queries = j["queries"].get<int>();
  } catch (const std::exception& e) {
    return Status::DataError(DetectorPath(dir) + ": zsnav_config: min_pixels / present_threshold / queries: expected "
                             "numbers, found " + detector.config_json);
  }
  return ds;
}

}  // namespace zsnav::stages
