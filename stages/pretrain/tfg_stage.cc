#include "stages/pretrain/tfg_stage.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "data/catalog/catalog.h"
#include "models/checkpoint.h"
#include "models/nn/parallel.h"
#include "pipeline/artifact.h"
#include "pipeline/settings_check.h"
#include "stages/perception/backbone_stage.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;

TfgSettings TfgSettings::ForProfile(const std::string& profile) {
  TfgSettings s;
  // default and paper: joint conditioning with a weight average and w = 4,
  // chosen at default by evaluate-tfg on the UNKNOWN classes (generated
  // images nearest their own real val centroid: composable w 0.3 / 1 / 2
  // 0.097 / 0.104 / 0.083, joint w 1 / 2 / 4 0.160 / 0.208 / 0.299;
  // docs/notebook/2026-12-22-tfg.md). tiny keeps composable, so the stage
  // tests run both modes. default's 2,000 steps: LWMCM's val SR over 3 seeds
  // 50.10 against 50.55 at 4,000, 9 min less (docs/notebook/2026-12-23-budgets.md).
  if (profile == "paper") {
    s.base = 64, s.mults = {1, 2, 2, 4}, s.emb = 256, s.groups = 16;
    s.steps = 50000, s.batch = 64, s.lr = 2e-4, s.sample_steps = 100, s.images_per_class = 16;
    s.mode = "joint", s.ema = 0.9995, s.guidance = 4.0;
  } else if (profile == "default") {
    s.base = 32, s.mults = {1, 2, 2}, s.emb = 128, s.groups = 8;
    s.steps = 2000, s.batch = 32, s.lr = 1e-3, s.sample_steps = 50, s.images_per_class = 16;
    s.mode = "joint", s.ema = 0.999, s.guidance = 4.0;
  }
  return s;
}

Status TfgSettings::MergeJson(const Json& j, const std::string& where) {
  if (!j.is_object()) return Status::InvalidArgument(where + ": expected a JSON object of tfg settings");
  pipeline::JsonFields f(j, where);
  f.Get("mode", &mode), f.Get("schedule", &schedule), f.Get("prediction", &prediction);
  f.Get("diffusion_steps", &diffusion_steps), f.Get("base", &base), f.Get("mults", &mults);
  f.Get("emb", &emb), f.Get("groups", &groups), f.Get("steps", &steps), f.Get("batch", &batch), f.Get("lr", &lr);
  f.Get("lr_drop", &lr_drop), f.Get("drop", &drop), f.Get("ema", &ema), f.Get("flip", &flip), f.Get("threads", &threads);
  f.Get("sample_steps", &sample_steps), f.Get("guidance", &guidance), f.Get("images_per_class", &images_per_class);
  f.Get("object_fraction", &object_fraction);
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  std::string err;
  if (!Validate(&err)) return Status::InvalidArgument(where + ": " + err);
  return Status::Ok();
}

Json TfgSettings::TrainJson() const {
  Json j = {{"mode", mode},   {"schedule", schedule}, {"prediction", prediction}, {"diffusion_steps", diffusion_steps}, {"base", base},     {"mults", mults},
          {"emb", emb},     {"groups", groups},                   {"steps", steps},   {"batch", batch},
          {"lr", lr},       {"lr_drop", lr_drop},                 {"drop", drop},     {"flip", flip},
          {"threads", threads}};
  if (ema > 0) j["ema"] = ema;  // absent when off: generators trained before it stay up to date
  return j;
}

Json TfgSettings::GenerateJson() const {
  return {{"sample_steps", sample_steps},
          {"guidance", guidance},
          {"images_per_class", images_per_class},
          {"object_fraction", object_fraction}};
}

Json TfgSettings::ToJson() const {
  Json j = TrainJson();
  j.update(GenerateJson());
  return j;
}

bool TfgSettings::Validate(std::string* e) const {
  pipeline::RangeCheck c{e};
  models::TfgConditioning m;
  if (!models::ParseTfgConditioning(mode, &m)) c.Fail("mode: expected composable or joint, got '" + mode + "'");
  if (c.ok && schedule != "linear" && schedule != "cosine")
    c.Fail("schedule: expected linear or cosine, got '" + schedule + "'");
  if (c.ok && prediction != "eps" && prediction != "v") c.Fail("prediction: expected eps or v, got '" + prediction + "'");
  c.Range("diffusion_steps", diffusion_steps, 10, 100000);
  c.Range("base", base, 1, 1024);
  c.Range("emb", emb, 2, 4096);
  c.Range("groups", groups, 1, 1024);
  c.Range("steps", steps, 1, 10000000);
  c.Range("batch", batch, 1, 4096);
  c.Range("lr", lr, 1e-8, 1.0);
  c.Range("lr_drop", lr_drop, 0.0, 1.0);
  c.Range("drop", drop, 0.0, 0.5);
  c.Range("ema", ema, 0.0, 0.99999);
  c.Range("threads", threads, 1, 256);
  c.Range("sample_steps", sample_steps, 1, 100000);
  c.Range("guidance", guidance, 0.0, 100.0);
  c.Range("images_per_class", images_per_class, 1, 4096);
  c.Range("object_fraction", object_fraction, 0.05, 1.0);
  if (c.ok && (mults.empty() || mults.size() > 6))
    c.Fail("mults: expected 1 to 6 levels, got " + std::to_string(mults.size()));
  for (int mu : mults)
    if (c.ok && (mu < 1 || mu > 16 || (base * mu) % groups != 0))
      c.Fail("mults: expected multipliers in 1..16 whose channels base·mult are divisible by groups (" +
             std::to_string(groups) + "), got " + std::to_string(mu) + " (" + std::to_string(base * mu) + " channels)");
  if (c.ok && emb % 2 != 0) c.Fail("emb: expected an even width, got " + std::to_string(emb));
  return c.ok;
}

models::TfgConfig TfgSettings::ModelConfig(int side, int attributes) const {
  models::TfgConfig c;
  c.unet.side = side, c.unet.channels = 3, c.unet.base = base, c.unet.mults = mults;
  c.unet.emb = emb, c.unet.groups = groups;
  c.attributes = attributes, c.diffusion_steps = diffusion_steps;
  c.cosine = schedule == "cosine", c.v_prediction = prediction == "v";
  models::ParseTfgConditioning(mode, &c.mode);
  return c;
}

std::string TfgPath(const std::string& dir) { return dir + "/tfg.h5"; }
std::string TfgImagesPath(const std::string& dir) { return dir + "/tfg_images.h5"; }
std::string TfgSheetPath(const std::string& dir, const std::string& class_name) {
  return dir + "/tfg/" + class_name + ".png";
}

void CanvasFeatures(models::Backbone* net, const uint8_t* images, size_t n, int side, int background,
                    double object_fraction, models::Mat<float>* maps) {
  const int in = net->config().input, obj = std::max(1, int(std::lround(object_fraction * in)));
  const int off = (in - obj) / 2;
  const size_t chunk = 64;
  models::Mat<float> x, m;
  maps->resize(Eigen::Index(n), net->channels() * net->map_side() * net->map_side());
  for (size_t i0 = 0; i0 < n; i0 += chunk) {
    const size_t k = std::min(chunk, n - i0);
    x.resize(Eigen::Index(k), 3 * in * in);
    for (size_t i = 0; i < k; ++i) {
      cv::Mat canvas(in, in, CV_8UC3, cv::Scalar::all(background));
      cv::Mat img(side, side, CV_8UC3, const_cast<uint8_t*>(images + (i0 + i) * size_t(side) * side * 3));
      cv::resize(img, canvas(cv::Rect(off, off, obj, obj)), cv::Size(obj, obj), 0, 0,
                 obj < side ? cv::INTER_AREA : cv::INTER_LINEAR);
      models::Backbone::Preprocess(canvas.data, in, x.row(Eigen::Index(i)).data());
    }
    net->Features(x, &m);
    maps->middleRows(Eigen::Index(i0), Eigen::Index(k)) = m;
  }
}

void ToRgb(const models::Mat<float>& x, int side, uint8_t* out) {
  const int hw = side * side;
  for (Eigen::Index n = 0; n < x.rows(); ++n)
    for (int p = 0; p < hw; ++p)
      for (int c = 0; c < 3; ++c) {
        const float v = std::clamp((x(n, c * hw + p) + 1.f) * 127.5f, 0.f, 255.f);
        out[(size_t(n) * hw + p) * 3 + c] = uint8_t(std::lround(v));
      }
}

namespace {

// crops.h5's image side, images and attribute rows, after checking it.
struct Crops {
  int side = 0, background = 128, attributes = 0;
  std::vector<uint8_t> images, attrs;
  std::vector<int32_t> cls;
  std::string fingerprint;
};

StatusOr<Crops> ReadCrops(const std::string& dir) {
  auto info = pipeline::CheckArtifact(CropsPath(dir), "crops", kCropsSchema);
  if (!info.ok()) return info.status();
  auto f = H5File::Open(CropsPath(dir));
  if (!f.ok()) return f.status();
  Crops c;
  c.fingerprint = info.value().fingerprint;
  auto side = f.value().GetAttrInt("/", "side");
  auto bg = f.value().GetAttrInt("/", "background");
  if (!side.ok()) return side.status();
  if (!bg.ok()) return bg.status();
  c.side = int(side.value()), c.background = int(bg.value());
  Dims d;
  ZSNAV_RETURN_IF_ERROR(f.value().Read("/images", &c.images, &d, {-1, c.side, c.side, 3}));
  ZSNAV_RETURN_IF_ERROR(f.value().Read("/class", &c.cls, nullptr, {(long long)d[0]}));
  Dims a;
  ZSNAV_RETURN_IF_ERROR(f.value().Read("/attributes", &c.attrs, &a, {(long long)d[0], -1}));
  c.attributes = int(a[1]);
  if (d[0] == 0) return Status::DataError(CropsPath(dir) + ": /images: expected at least one crop, got 0");
  return c;
}

}  // namespace

Status RunTfgStage(const std::string& dir, const data::WorldConfig& cfg, const TfgSettings& ts,
                   const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefuseImported(cfg, "tfg"));
  std::string invalid;
  if (!ts.Validate(&invalid)) return Status::InvalidArgument("tfg settings: " + invalid);
  auto crops = ReadCrops(dir);
  if (!crops.ok()) return crops.status();
  const Crops& cr = crops.value();
  const data::Catalog& cat = data::Catalog::Embedded();
  if (cr.attributes != cat.num_attributes())
    return Status::DataError(CropsPath(dir) + ": /attributes: expected " + std::to_string(cat.num_attributes()) +
                             " columns (the catalog's attributes), got " + std::to_string(cr.attributes));
  const int levels = int(ts.mults.size());
  if (cr.side % (1 << (levels - 1)) != 0)
    return Status::InvalidArgument("tfg settings: field 'mults': " + std::to_string(levels) +
                                   " levels need a crop side divisible by " + std::to_string(1 << (levels - 1)) +
                                   ", crops.h5 has side " + std::to_string(cr.side));
  // Strict zero-shot: the generator learns from known classes only.
  for (int32_t c : cr.cls)
    if (cat.Kind(cfg.family, c) != data::TargetKind::kKnown)
      return Status::DataError(CropsPath(dir) + ": /class: class '" + cat.cls(c).name +
                               "' is not a known class of " + cfg.family + "; the TFG trains on known classes only");
  pipeline::Provenance p;
  p.stage = "tfg";
  p.schema_version = kTfgSchema;
  p.config_json = ts.TrainJson().dump();
  p.inputs["seed"] = std::to_string(cfg.seed);
  p.inputs["crops"] = cr.fingerprint;
  *skipped = !opt.force && pipeline::IsUpToDate(TfgPath(dir), p);
  if (*skipped) return Status::Ok();

  const int S = cr.side, A = cr.attributes, hw = S * S;
  const size_t N = cr.cls.size();
  pipeline::Rng init(pipeline::SplitSeed(cfg.seed, "tfg/init", 0));
  models::Tfg<float> g(ts.ModelConfig(S, A), &init);
  auto params = models::CollectParams<float>(&g);
  models::AdamOptions ao;
  ao.lr = ts.lr, ao.eps = 1e-8, ao.amsgrad = false;
  models::Adam<float> adam(params, ao);
  models::WeightAverage<float> average(params, ts.ema);
  // Each thread a share of every batch (GroupNorm is per image): one thread gives TrainBatch's bytes.
  models::GradientWorkers<models::Tfg<float>> workers(g, params, std::min(ts.threads, ts.batch));
  models::Mat<float> x0(ts.batch, 3 * hw);
  std::vector<uint8_t> attrs(size_t(ts.batch) * size_t(A));
  std::vector<float> losses;
  for (int step = 0; step < ts.steps; ++step) {
    pipeline::Rng rng(pipeline::SplitSeed(cfg.seed, "tfg/batch", uint64_t(step)));
    for (int b = 0; b < ts.batch; ++b) {
      const size_t i = rng.Below(N);
      const bool mirror = ts.flip && rng.Below(2) == 1;
      const uint8_t* img = &cr.images[i * size_t(hw) * 3];
      for (int y = 0; y < S; ++y)
        for (int xx = 0; xx < S; ++xx)
          for (int c = 0; c < 3; ++c)
            x0(b, c * hw + y * S + xx) = img[(size_t(y) * S + (mirror ? S - 1 - xx : xx)) * 3 + c] / 127.5f - 1.f;
      std::copy(&cr.attrs[i * size_t(A)], &cr.attrs[(i + 1) * size_t(A)], &attrs[size_t(b) * size_t(A)]);
    }
    adam.SetLearningRate(step >= int(ts.lr_drop * ts.steps) ? ts.lr / 10 : ts.lr);
    const models::Tfg<float>::Batch batch = g.DrawBatch(x0, attrs, ts.drop, &rng);
    const float loss = workers.Step(ts.batch, [&](models::Tfg<float>& w, long b0, long n, float share) {
      return w.BatchLoss(batch, b0, n, share);
    });
    if (!std::isfinite(loss)) return Status::DataError("tfg: non-finite loss at step " + std::to_string(step));
    ZSNAV_RETURN_IF_ERROR(models::CheckFiniteGradients(params, step));
    adam.Step();
    if (ts.ema > 0) average.Update();
    losses.push_back(loss);
    if (opt.progress) opt.progress->Update(step + 1, ts.steps);
  }
  if (ts.ema > 0) average.CopyTo();
  pipeline::ArtifactWriter aw;
  ZSNAV_RETURN_IF_ERROR(aw.Open(TfgPath(dir), p));
  models::CheckpointExtras ex;
  ex.counters["steps"] = ts.steps;
  ZSNAV_RETURN_IF_ERROR(models::WriteCheckpoint(&aw.file(), params, nullptr, ex));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/loss", losses));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "side", int64_t{S}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "attributes", int64_t{A}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "background", int64_t{cr.background}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "crops", int64_t(N)));
  return aw.Commit();
}

StatusOr<std::unique_ptr<models::Tfg<float>>> LoadTfg(const std::string& dir) {
  auto info = pipeline::CheckArtifact(TfgPath(dir), "tfg", kTfgSchema);
  if (!info.ok()) return info.status();
  auto f = H5File::Open(TfgPath(dir));
  if (!f.ok()) return f.status();
  TfgSettings ts;
  ZSNAV_RETURN_IF_ERROR(ts.MergeJson(Json::parse(info.value().config_json), TfgPath(dir) + ": zsnav_config"));
  auto side = f.value().GetAttrInt("/", "side");
  auto attributes = f.value().GetAttrInt("/", "attributes");
  if (!side.ok()) return side.status();
  if (!attributes.ok()) return attributes.status();
  pipeline::Rng init(0);
  auto g = std::make_unique<models::Tfg<float>>(ts.ModelConfig(int(side.value()), int(attributes.value())), &init);
  models::CheckpointExtras ex;
  ZSNAV_RETURN_IF_ERROR(models::ReadCheckpoint(f.value(), models::CollectParams<float>(g.get()), nullptr, &ex));
  return g;
}

Status TfgGenerateProvenance(const std::string& dir, const data::WorldConfig& cfg, const TfgSettings& ts,
                             pipeline::Provenance* p) {
  auto tfg_info = pipeline::CheckArtifact(TfgPath(dir), "tfg", kTfgSchema);
  if (!tfg_info.ok()) return tfg_info.status();
  auto bb_info = pipeline::CheckArtifact(BackbonePath(dir), "backbone", kBackboneSchema);
  if (!bb_info.ok()) return bb_info.status();
  p->stage = "tfg-generate";
  p->schema_version = kTfgImagesSchema;
  p->config_json = ts.GenerateJson().dump();
  p->inputs["seed"] = std::to_string(cfg.seed);
  p->inputs["tfg"] = tfg_info.value().fingerprint;
  p->inputs["backbone"] = bb_info.value().fingerprint;
  p->inputs["catalog"] = data::Catalog::Embedded().hash();
  return Status::Ok();
}

Status RunTfgGenerateStage(const std::string& dir, const data::WorldConfig& cfg, const TfgSettings& ts,
                           const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefuseImported(cfg, "tfg-generate"));
  std::string invalid;
  if (!ts.Validate(&invalid)) return Status::InvalidArgument("tfg settings: " + invalid);
  const data::Catalog& cat = data::Catalog::Embedded();
  pipeline::Provenance p;
  ZSNAV_RETURN_IF_ERROR(TfgGenerateProvenance(dir, cfg, ts, &p));
  *skipped = !opt.force && pipeline::IsUpToDate(TfgImagesPath(dir), p);
  if (*skipped) return Status::Ok();

  auto g = LoadTfg(dir);
  if (!g.ok()) return g.status();
  auto net = LoadBackbone(dir);
  if (!net.ok()) return net.status();
  auto tf = H5File::Open(TfgPath(dir));
  if (!tf.ok()) return tf.status();
  auto bg = tf.value().GetAttrInt("/", "background");
  if (!bg.ok()) return bg.status();
  const int S = g.value()->config().unet.side, K = ts.images_per_class, background = int(bg.value());
  std::vector<int> classes, kinds;
  for (auto kind : {data::TargetKind::kUnknown, data::TargetKind::kUnseen})
    for (int c : cat.Targets(cfg.family, kind)) classes.push_back(c), kinds.push_back(int(kind));
  const size_t M = classes.size(), img_bytes = size_t(K) * S * S * 3;
  const int D = net.value()->channels() * net.value()->map_side() * net.value()->map_side();
  std::vector<uint8_t> images(M * img_bytes);
  std::vector<float> maps(M * size_t(K) * size_t(D)), mean(M * size_t(D));
  // Classes split between threads, each with its own copies (the layers' workspaces are per object); every
  // class draws from its own seed, so the bytes do not depend on the count.
  const int T = int(std::min<size_t>(size_t(ts.threads), M));
  std::vector<models::Tfg<float>> gens(size_t(T), *g.value());
  std::vector<models::Backbone> nets(size_t(T), *net.value());
  std::atomic<int64_t> done{0};
  models::ParallelChunks(long(M), T, [&](int t, long m0, long m1) {
    for (size_t m = size_t(m0); m < size_t(m1); ++m) {
      const auto& a = cat.cls(classes[m]).attributes;  // the class's attribute vector, and nothing else of it
      pipeline::Rng rng(pipeline::SplitSeed(cfg.seed, "tfg-generate/" + cat.cls(classes[m]).name, 0));
      models::Mat<float> x =
          gens[size_t(t)].Sample(std::vector<uint8_t>(a.begin(), a.end()), K, ts.sample_steps, ts.guidance, &rng);
      ToRgb(x, S, &images[m * img_bytes]);
      models::Mat<float> f;
      CanvasFeatures(&nets[size_t(t)], &images[m * img_bytes], size_t(K), S, background, ts.object_fraction, &f);
      std::copy(f.data(), f.data() + f.size(), &maps[m * size_t(K) * size_t(D)]);
      Eigen::Map<models::Mat<float>>(&mean[m * size_t(D)], 1, D) = f.colwise().mean();
      ++done;
      if (t == 0 && opt.progress) opt.progress->Update(done.load(), int64_t(M));  // one thread reports
    }
  });
  // The sheets (generated above real val crops, for people), then the artifact.
  CropsSettings cs = CropsFor(cfg);
  cs.side = S, cs.max_per_class = K;
  CropSet real;
  ZSNAV_RETURN_IF_ERROR(CutCrops(dir, cfg, cs, 1, false, classes, "tfg-sheet", nullptr, &real));
  for (size_t m = 0; m < M; ++m) {
    std::vector<const uint8_t*> cells(size_t(2 * K), nullptr);
    for (int k = 0; k < K; ++k) cells[size_t(k)] = &images[m * img_bytes + size_t(k) * S * S * 3];
    int r = 0;
    for (size_t i = 0; i < real.size() && r < K; ++i)
      if (real.cls[i] == classes[m]) cells[size_t(K + r++)] = real.image(i, S);
    ZSNAV_RETURN_IF_ERROR(
        WriteImageSheet(TfgSheetPath(dir, cat.cls(classes[m]).name), cells, S, K, 2, background));
  }
  pipeline::ArtifactWriter aw;
  ZSNAV_RETURN_IF_ERROR(aw.Open(TfgImagesPath(dir), p));
  std::vector<int32_t> cls32(classes.begin(), classes.end()), kinds32(kinds.begin(), kinds.end());
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/classes", cls32));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/kinds", kinds32));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/images", Dims{M, hsize_t(K), hsize_t(S), hsize_t(S), 3}, images.data()));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/maps", Dims{M, hsize_t(K), hsize_t(D)}, maps.data()));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/g_t", Dims{M, hsize_t(D)}, mean.data()));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "side", int64_t{S}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "background", int64_t{background}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "channels", int64_t{net.value()->channels()}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "map_side", int64_t{net.value()->map_side()}));
  ZSNAV_RETURN_IF_ERROR(
      aw.file().SetAttr("/", "mode", std::string(models::TfgConditioningName(g.value()->config().mode))));
  return aw.Commit();
}

}  // namespace zsnav::stages
