#include "stages/pretrain/uoi_stage.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>

#include "data/catalog/catalog.h"
#include "data/store/nav_data.h"
#include "models/checkpoint.h"
#include "models/nn/losses.h"
#include "models/nn/optim.h"
#include "models/nn/parallel.h"
#include "pipeline/settings_check.h"
#include "stages/perception/detector_stage.h"
#include "stages/nav/plot.h"
#include "stages/perception/perception_common.h"
#include "stages/pretrain/tfg_stage.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;

UoiSettings UoiSettings::ForProfile(const std::string& profile) {
  UoiSettings s;
  if (profile == "paper") {
    s.d_model = 256, s.heads = 8, s.ffn = 1024, s.layers = 8, s.epochs = 10, s.samples_per_epoch = 50000;
    s.batch = 64, s.lr = 1e-4, s.val_states = 400;
  } else if (profile == "default") {
    s.d_model = 64, s.heads = 4, s.ffn = 128, s.layers = 4, s.epochs = 10, s.samples_per_epoch = 8192;
    s.batch = 32, s.lr = 5e-4, s.val_states = 400;
  }
  return s;
}

Status UoiSettings::MergeJson(const Json& j, const std::string& where) {
  if (!j.is_object()) return Status::InvalidArgument(where + ": expected a JSON object of uoi settings");
  pipeline::JsonFields f(j, where);
  f.Get("d_model", &d_model), f.Get("heads", &heads), f.Get("ffn", &ffn), f.Get("layers", &layers);
  f.Get("epochs", &epochs), f.Get("samples_per_epoch", &samples_per_epoch), f.Get("batch", &batch), f.Get("lr", &lr);
  f.Get("classes_per_sample", &classes_per_sample), f.Get("threshold", &threshold), f.Get("val_states", &val_states);
  f.Get("random_map", &random_map), f.Get("ground_truth_cls", &ground_truth_cls), f.Get("threads", &threads);
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  std::string err;
  if (!Validate(&err)) return Status::InvalidArgument(where + ": " + err);
  return Status::Ok();
}

Json UoiSettings::ToJson() const {
  Json j = TrainJson();
  j["ground_truth_cls"] = ground_truth_cls;
  return j;
}

Json UoiSettings::TrainJson() const {
  return {{"d_model", d_model}, {"heads", heads},
          {"ffn", ffn},         {"layers", layers},
          {"epochs", epochs},   {"samples_per_epoch", samples_per_epoch},
          {"batch", batch},     {"lr", lr},
          {"classes_per_sample", classes_per_sample}, {"threshold", threshold},
          {"val_states", val_states}, {"random_map", random_map},
          {"threads", threads}};
}

bool UoiSettings::Validate(std::string* e) const {
  pipeline::RangeCheck c{e};
  c.Range("d_model", d_model, 4, 4096);
  c.Range("heads", heads, 1, 64);
  c.Range("ffn", ffn, 1, 16384);
  c.Range("layers", layers, 1, 64);
  c.Range("epochs", epochs, 1, 1000);
  c.Range("samples_per_epoch", samples_per_epoch, 2, 100000000);
  c.Range("batch", batch, 1, 4096);
  c.Range("lr", lr, 1e-8, 1.0);
  c.Range("classes_per_sample", classes_per_sample, 1, 16);
  c.Open("threshold", threshold, 0.0, 1.0);
  c.Range("val_states", val_states, 1, 1000000);
  c.Range("threads", threads, 1, 256);
  if (c.ok && (d_model % heads != 0 || d_model % 4 != 0))
    c.Fail("d_model: expected a multiple of 4 and of heads (" + std::to_string(heads) + "), got " +
           std::to_string(d_model));
  return c.ok;
}

std::string UoiPath(const std::string& dir) { return dir + "/uoi.h5"; }

IsrFigures ComputeIsr(const std::vector<float>& scores, const std::vector<uint8_t>& labels, double threshold) {
  IsrFigures f;
  f.pairs = int64_t(scores.size());
  int64_t tp = 0, predicted = 0;
  for (size_t i = 0; i < scores.size(); ++i) {
    f.positives += labels[i];
    predicted += scores[i] >= threshold;
    tp += scores[i] >= threshold && labels[i];
  }
  f.precision = predicted ? double(tp) / double(predicted) : 0;
  f.recall = f.positives ? double(tp) / double(f.positives) : 0;
  std::vector<size_t> order(scores.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return scores[a] > scores[b]; });
  double hits = 0, sum = 0;
  for (size_t r = 0; r < order.size(); ++r)
    if (labels[order[r]]) hits += 1, sum += hits / double(r + 1);
  f.ap = f.positives ? sum / double(f.positives) : 0;
  return f;
}


StatusOr<GeneratedMaps> ReadGenerated(const std::string& dir) {
  auto info = pipeline::CheckArtifact(TfgImagesPath(dir), "tfg-generate", kTfgImagesSchema);
  if (!info.ok()) return info.status();
  auto f = H5File::Open(TfgImagesPath(dir));
  if (!f.ok()) return f.status();
  GeneratedMaps g;
  g.fingerprint = info.value().fingerprint;
  Dims d;
  ZSNAV_RETURN_IF_ERROR(f.value().Read("/classes", &g.classes));
  ZSNAV_RETURN_IF_ERROR(f.value().Read("/kinds", &g.kinds, nullptr, {(long long)g.classes.size()}));
  ZSNAV_RETURN_IF_ERROR(f.value().Read("/maps", &g.maps, &d, {(long long)g.classes.size(), -1, -1}));
  ZSNAV_RETURN_IF_ERROR(f.value().Read("/g_t", &g.gt, nullptr, {(long long)g.classes.size(), (long long)d[2]}));
  auto c = f.value().GetAttrInt("/", "channels");
  auto s = f.value().GetAttrInt("/", "map_side");
  if (!c.ok()) return c.status();
  if (!s.ok()) return s.status();
  g.K = int(d[1]), g.D = int(d[2]), g.channels = int(c.value()), g.side = int(s.value());
  return g;
}


StatusOr<SceneMaps> LoadSceneMaps(const std::string& dir, const std::string& name, int D) {
  WorldPaths w{dir};
  auto feat = OpenFeatures(dir, name);
  if (!feat.ok()) return feat.status();
  SceneMaps sm;
  sm.name = name;
  std::vector<float> v;
  Dims d;
  ZSNAV_RETURN_IF_ERROR(feat.value().file.Read("/features", &v, &d, {-1, D}));
  sm.maps = Eigen::Map<models::Mat<float>>(v.data(), Eigen::Index(d[0]), D);
  auto gf = H5File::Open(w.graph(name));
  if (!gf.ok()) return gf.status();
  auto nav = data::ReadNavData(gf.value());
  if (!nav.ok()) return nav.status();
  const data::NavData& n = nav.value();
  if (n.num_states() != int(d[0]))
    return Status::DataError(FeaturesPath(dir, name) + ": /features: expected " + std::to_string(n.num_states()) +
                             " states (the graph's), got " + std::to_string(d[0]));
  sm.visible.resize(size_t(n.num_states()));
  for (int s = 0; s < n.num_states(); ++s) {
    auto& cl = sm.visible[size_t(s)];
    for (int k = n.visible_offsets[size_t(s)]; k < n.visible_offsets[size_t(s) + 1]; ++k)
      cl.push_back(n.instance_class[size_t(n.visible_instances[size_t(k)])]);
    std::sort(cl.begin(), cl.end());
    cl.erase(std::unique(cl.begin(), cl.end()), cl.end());
  }
  for (size_t i = 1; i < n.instance_class.size(); ++i) sm.present.push_back(n.instance_class[i]);
  std::sort(sm.present.begin(), sm.present.end());
  sm.present.erase(std::unique(sm.present.begin(), sm.present.end()), sm.present.end());
  return sm;
}

bool Visible(const SceneMaps& s, int state, int cls) {
  const auto& v = s.visible[size_t(state)];
  return std::binary_search(v.begin(), v.end(), cls);
}

namespace {

// A measured pair: a state of a scene and one generated class.
struct Pair {
  int scene = 0, state = 0, m = 0;
  uint8_t label = 0;
};

// The val pairs: a seeded subset of each scene's states, crossed with the
// unlabeled classes present in the scene.
std::vector<Pair> MeasuredPairs(const std::vector<SceneMaps>& scenes, const GeneratedMaps& g, const data::WorldConfig& cfg,
                                int states_per_scene) {
  std::vector<Pair> out;
  for (size_t si = 0; si < scenes.size(); ++si) {
    const SceneMaps& s = scenes[si];
    std::vector<int> states(s.visible.size());
    for (size_t i = 0; i < states.size(); ++i) states[i] = int(i);
    pipeline::Rng rng(pipeline::SplitSeed(cfg.seed, "uoi/measured/" + s.name, 0));
    for (size_t i = states.size(); i > 1; --i) std::swap(states[i - 1], states[rng.Below(i)]);
    if (int(states.size()) > states_per_scene) states.resize(size_t(states_per_scene));
    std::sort(states.begin(), states.end());
    for (int st : states)
      for (int c : s.present) {
        const int m = g.Index(c);
        if (m >= 0) out.push_back(Pair{int(si), st, m, uint8_t(Visible(s, st, c))});
      }
  }
  return out;
}

// CLS probabilities of pairs (one class each, the mean generated map).
// Chunks of 256 pairs, `threads` chunks at a time (the scores do not depend on it).
std::vector<float> Score(const models::Uoi<float>& u, const std::vector<SceneMaps>& scenes, const GeneratedMaps& g,
                         const std::vector<Pair>& pairs, int threads) {
  std::vector<float> out(pairs.size());
  const long chunk = 256, chunks = (long(pairs.size()) + chunk - 1) / chunk;
  models::ParallelChunks(chunks, threads, [&](int, long c0, long c1) {
    models::Mat<float> obs, gen, ft, logit;
    for (size_t i0 = size_t(c0 * chunk); i0 < std::min(pairs.size(), size_t(c1 * chunk)); i0 += size_t(chunk)) {
      const size_t n = std::min(size_t(chunk), pairs.size() - i0);
      obs.resize(Eigen::Index(n), g.D), gen.resize(Eigen::Index(n), g.D);
      for (size_t i = 0; i < n; ++i) {
        const Pair& p = pairs[i0 + i];
        obs.row(Eigen::Index(i)) = scenes[size_t(p.scene)].maps.row(p.state);
        gen.row(Eigen::Index(i)) = Eigen::Map<const models::Mat<float>>(g.mean(size_t(p.m)), 1, g.D);
      }
      u.Forward(obs, gen, 1, &ft, &logit, nullptr);
      for (size_t i = 0; i < n; ++i) out[i0 + i] = 1.f / (1.f + std::exp(-logit(Eigen::Index(i), 0)));
    }
  });
  return out;
}

// ISR figures of the pairs of one kind (1 unknown, 2 unseen).
IsrFigures KindIsr(const std::vector<Pair>& pairs, const std::vector<float>& scores, const GeneratedMaps& g, int kind,
                   double threshold) {
  std::vector<float> s;
  std::vector<uint8_t> l;
  for (size_t i = 0; i < pairs.size(); ++i)
    if (g.kinds[size_t(pairs[i].m)] == kind) s.push_back(scores[i]), l.push_back(pairs[i].label);
  return ComputeIsr(s, l, threshold);
}


// The scenes of one split, loaded.
Status LoadSplit(const std::string& dir, const data::WorldConfig& cfg, int split, int D, std::vector<SceneMaps>* out) {
  for (const auto& spec : data::ListScenes(cfg)) {
    if (spec.split != split) continue;
    auto s = LoadSceneMaps(dir, spec.name, D);
    if (!s.ok()) return s.status();
    out->push_back(std::move(s.value()));
  }
  return Status::Ok();
}

// The fingerprints of one split's features and graphs among p's inputs
// (attributes only: an up-to-date stage reads no map).
Status AddSplitInputs(const std::string& dir, const data::WorldConfig& cfg, int split, pipeline::Provenance* p) {
  WorldPaths w{dir};
  for (const auto& spec : data::ListScenes(cfg)) {
    if (spec.split != split) continue;
    auto fi = pipeline::CheckArtifact(FeaturesPath(dir, spec.name), "features", kFeaturesSchema);
    auto gi = pipeline::CheckArtifact(w.graph(spec.name), "graph", kGraphSchema);
    if (!fi.ok()) return fi.status();
    if (!gi.ok()) return gi.status();
    p->inputs["features/" + spec.name] = fi.value().fingerprint;
    p->inputs["graph/" + spec.name] = gi.value().fingerprint;
  }
  return Status::Ok();
}

// The ISR curves per epoch: AP, precision and recall on val, unknown and
// unseen classes (the paper's supplementary figure).
Status WriteIsrPlot(const std::string& png, const std::vector<std::array<double, 7>>& rows) {
  Panel p{"UOI pretraining: identified success rate per epoch (val)", "epoch", "precision / recall / AP", {}};
  const char* kinds[2] = {"unknown", "unseen"};
  const char* figs[3] = {"AP", "precision", "recall"};
  const int col[3] = {2, 0, 1};  // AP first, then precision, recall (the rows hold P, R, AP)
  for (int kind = 0; kind < 2; ++kind)
    for (int f = 0; f < 3; ++f) {
      Series s{std::string(kinds[kind]) + " " + figs[f], {}, {}, kind * 2, f};
      for (const auto& r : rows) s.x.push_back(r[0]), s.y.push_back(r[size_t(1 + 3 * kind + col[f])]);
      p.series.push_back(std::move(s));
    }
  return WritePanels(png, {p}, 760, 420);
}

models::UoiConfig ModelConfig(const UoiSettings& us, const GeneratedMaps& g, int feature) {
  return models::UoiConfig{g.channels, g.side, us.d_model, us.heads, us.ffn, us.layers, feature};
}

}  // namespace

Status RunUoiStage(const std::string& dir, const data::WorldConfig& cfg, const UoiSettings& us,
                   const StageOptions& opt, bool* skipped) {
  ZSNAV_RETURN_IF_ERROR(RefuseImported(cfg, "uoi"));
  std::string invalid;
  if (!us.Validate(&invalid)) return Status::InvalidArgument("uoi settings: " + invalid);
  auto gen = ReadGenerated(dir);
  if (!gen.ok()) return gen.status();
  const GeneratedMaps& g = gen.value();
  pipeline::Provenance p;
  p.stage = "uoi";
  p.schema_version = kUoiSchema;
  p.config_json = us.TrainJson().dump();
  p.inputs["seed"] = std::to_string(cfg.seed);
  p.inputs["tfg_images"] = g.fingerprint;
  // f_t is as wide as the detector's object features (it joins them in the object graph).
  auto det = TrainedDetectorSettings(dir, cfg);
  if (!det.ok()) return det.status();
  const int F = det.value().net.d, N = us.classes_per_sample;
  p.inputs["feature"] = std::to_string(F);
  ZSNAV_RETURN_IF_ERROR(AddSplitInputs(dir, cfg, 0, &p));
  ZSNAV_RETURN_IF_ERROR(AddSplitInputs(dir, cfg, 1, &p));
  *skipped = !opt.force && pipeline::IsUpToDate(UoiPath(dir), p);
  if (*skipped) return Status::Ok();
  std::vector<SceneMaps> train, val;
  ZSNAV_RETURN_IF_ERROR(LoadSplit(dir, cfg, 0, g.D, &train));
  ZSNAV_RETURN_IF_ERROR(LoadSplit(dir, cfg, 1, g.D, &val));

  // Strict zero-shot: training pairs are unknown classes of training scenes.
  const data::Catalog& cat = data::Catalog::Embedded();
  std::vector<Pair> pos, neg;
  std::vector<int> unknown;  // indices into g of the unknown classes
  for (size_t m = 0; m < g.classes.size(); ++m)
    if (g.kinds[m] == int(data::TargetKind::kUnknown)) unknown.push_back(int(m));
  for (size_t si = 0; si < train.size(); ++si)
    for (int c : train[si].present) {
      const int m = g.Index(c);
      if (m < 0) continue;
      if (cat.Kind(cfg.family, c) != data::TargetKind::kUnknown)
        return Status::DataError(dir + ": training scene " + train[si].name + " holds class '" + cat.cls(c).name +
                                 "', which is not unknown; the UOI trains on unknown classes only");
      for (int st = 0; st < int(train[si].visible.size()); ++st) {
        const bool seen = Visible(train[si], st, c);
        (seen ? pos : neg).push_back(Pair{int(si), st, m, uint8_t(seen)});
      }
    }
  if (pos.empty() || neg.empty())
    return Status::DataError(dir + ": the training scenes give " + std::to_string(pos.size()) + " positive and " +
                             std::to_string(neg.size()) + " negative (state, unknown class) pairs; the UOI needs both");
  pipeline::Rng init(pipeline::SplitSeed(cfg.seed, "uoi/init", 0));
  models::Uoi<float> u(ModelConfig(us, g, F), &init);
  auto params = models::CollectParams<float>(&u);
  models::GradientWorkers<models::Uoi<float>> workers(u, params, std::min(us.threads, us.batch));
  models::AdamOptions ao;
  ao.lr = us.lr, ao.eps = 1e-8, ao.amsgrad = false;
  models::Adam<float> adam(params, ao);
  const std::vector<Pair> measured = MeasuredPairs(val, g, cfg, us.val_states);
  std::vector<std::array<double, 7>> isr;
  std::vector<float> losses;
  std::vector<models::Mat<float>> kept;
  int kept_epoch = -1;
  double best = -1;
  const int steps_per_epoch = std::max(1, us.samples_per_epoch / us.batch);
  models::Mat<float> obs(us.batch, g.D), gm(int64_t(us.batch) * N, g.D), y(us.batch, 1);
  for (int epoch = 0; epoch < us.epochs; ++epoch) {
    for (int step = 0; step < steps_per_epoch; ++step) {
      pipeline::Rng rng(pipeline::SplitSeed(cfg.seed, "uoi/batch", uint64_t(epoch * steps_per_epoch + step)));
      for (int b = 0; b < us.batch; ++b) {
        const bool positive = b % 2 == 0;  // balanced
        const Pair& pr = positive ? pos[rng.Below(pos.size())] : neg[rng.Below(neg.size())];
        const SceneMaps& s = train[size_t(pr.scene)];
        obs.row(b) = s.maps.row(pr.state);
        // The pair's class first, then N − 1 other unknown classes (not visible, for a negative).
        std::vector<int> ms = {pr.m};
        for (int tries = 0; int(ms.size()) < N && tries < 100; ++tries) {
          const int m = unknown[rng.Below(unknown.size())];
          if (std::find(ms.begin(), ms.end(), m) != ms.end()) continue;
          if (!positive && Visible(s, pr.state, g.classes[size_t(m)])) continue;
          ms.push_back(m);
        }
        while (int(ms.size()) < N) ms.push_back(pr.m);
        for (int k = 0; k < N; ++k) {
          const float* src =
              us.random_map ? g.map(size_t(ms[size_t(k)]), int(rng.Below(uint64_t(g.K)))) : g.mean(size_t(ms[size_t(k)]));
          gm.row(int64_t(b) * N + k) = Eigen::Map<const models::Mat<float>>(src, 1, g.D);
        }
        y(b, 0) = positive ? 1.f : 0.f;
      }
      // Worker t: rows [t·B/T, (t+1)·B/T) of the batch, its loss and gradients weighted by its share.
      const float loss = workers.Step(us.batch, [&](models::Uoi<float>& w, long b0, long n, float share) {
        models::Uoi<float>::Cache c;
        models::Mat<float> wft, wlogit, wdlogit;
        w.Forward(obs.middleRows(b0, n), gm.middleRows(b0 * N, n * N), N, &wft, &wlogit, &c);
        // share is exactly 1 on one thread: the bytes before threads
        const float l = models::BceWithLogits(wlogit, models::Mat<float>(y.middleRows(b0, n)), &wdlogit) * share;
        wdlogit *= share;
        w.Backward(models::Mat<float>(), wdlogit, c, nullptr, nullptr);
        return l;
      });
      if (!std::isfinite(loss)) return Status::DataError("uoi: non-finite loss at epoch " + std::to_string(epoch));
      ZSNAV_RETURN_IF_ERROR(models::CheckFiniteGradients(params, epoch * steps_per_epoch + step));
      adam.Step();
      losses.push_back(loss);
      if (opt.progress) opt.progress->Update(int64_t(epoch) * steps_per_epoch + step + 1, int64_t(us.epochs) * steps_per_epoch);
    }
    const std::vector<float> scores = Score(u, val, g, measured, us.threads);
    const IsrFigures a = KindIsr(measured, scores, g, 1, us.threshold), b = KindIsr(measured, scores, g, 2, us.threshold);
    isr.push_back({double(epoch + 1), a.precision, a.recall, a.ap, b.precision, b.recall, b.ap});
    if (a.ap > best) {  // unknown classes choose the epoch; unseen ones never do
      best = a.ap, kept_epoch = epoch + 1;
      kept.clear();
      for (auto* q : params) kept.push_back(q->value);
    }
  }
  for (size_t i = 0; i < params.size(); ++i) params[i]->value = kept[i];
  std::string csv = "epoch,unknown_precision,unknown_recall,unknown_ap,unseen_precision,unseen_recall,unseen_ap\n";
  char line[256];
  for (const auto& r : isr) {
    std::snprintf(line, sizeof(line), "%d,%.4f,%.4f,%.4f,%.4f,%.4f,%.4f\n", int(r[0]), r[1], r[2], r[3], r[4], r[5],
                  r[6]);
    csv += line;
  }
  ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(dir + "/uoi_isr.csv", csv));
  ZSNAV_RETURN_IF_ERROR(WriteIsrPlot(dir + "/uoi_isr.png", isr));
  pipeline::ArtifactWriter aw;
  ZSNAV_RETURN_IF_ERROR(aw.Open(UoiPath(dir), p));
  models::CheckpointExtras ex;
  ex.counters["kept_epoch"] = kept_epoch;
  ZSNAV_RETURN_IF_ERROR(models::WriteCheckpoint(&aw.file(), params, nullptr, ex));
  std::vector<double> flat;
  for (const auto& r : isr) flat.insert(flat.end(), r.begin(), r.end());
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/isr", Dims{isr.size(), 7}, flat.data()));
  ZSNAV_RETURN_IF_ERROR(aw.file().Write("/loss", losses));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "kept_epoch", int64_t{kept_epoch}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "classes_per_sample", int64_t{N}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "threshold", us.threshold));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "feature", int64_t{F}));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "positives", int64_t(pos.size())));
  ZSNAV_RETURN_IF_ERROR(aw.file().SetAttr("/", "negatives", int64_t(neg.size())));
  return aw.Commit();
}

StatusOr<TrainedUoi> LoadUoi(const std::string& dir, const data::WorldConfig& cfg, const GeneratedMaps& g) {
  auto info = pipeline::CheckArtifact(UoiPath(dir), "uoi", kUoiSchema);
  if (!info.ok()) return info.status();
  TrainedUoi t;
  t.fingerprint = info.value().fingerprint;
  t.settings = UoiFor(cfg);
  ZSNAV_RETURN_IF_ERROR(t.settings.MergeJson(Json::parse(info.value().config_json), UoiPath(dir) + ": zsnav_config"));
  auto f = H5File::Open(UoiPath(dir));
  if (!f.ok()) return f.status();
  auto feature = f.value().GetAttrInt("/", "feature");
  auto kept = f.value().GetAttrInt("/", "kept_epoch");
  if (!feature.ok()) return feature.status();
  if (!kept.ok()) return kept.status();
  t.kept_epoch = kept.value();
  pipeline::Rng init(0);
  t.net = std::make_unique<models::Uoi<float>>(ModelConfig(t.settings, g, int(feature.value())), &init);
  models::CheckpointExtras ex;
  ZSNAV_RETURN_IF_ERROR(models::ReadCheckpoint(f.value(), models::CollectParams<float>(t.net.get()), nullptr, &ex));
  return t;
}

StatusOr<Json> EvaluateUoi(const std::string& dir, const std::string& split, const std::string& out,
                           std::string* report) {
  const int si = data::SplitIndex(split);
  if (si != 1 && si != 2) return Status::InvalidArgument("--split: expected val|test, got '" + split + "'");
  auto cfg = LoadWorld(dir);
  if (!cfg.ok()) return cfg.status();
  auto gen = ReadGenerated(dir);
  if (!gen.ok()) return gen.status();
  auto trained = LoadUoi(dir, cfg.value(), gen.value());
  if (!trained.ok()) return trained.status();
  const UoiSettings& us = trained.value().settings;
  models::Uoi<float>& u = *trained.value().net;
  const int64_t kept = trained.value().kept_epoch;
  std::vector<SceneMaps> scenes;
  ZSNAV_RETURN_IF_ERROR(LoadSplit(dir, cfg.value(), si, gen.value().D, &scenes));
  const std::vector<Pair> pairs = MeasuredPairs(scenes, gen.value(), cfg.value(), us.val_states);
  const std::vector<float> scores = Score(u, scenes, gen.value(), pairs, us.threads);
  const IsrFigures a = KindIsr(pairs, scores, gen.value(), 1, us.threshold);
  const IsrFigures b = KindIsr(pairs, scores, gen.value(), 2, us.threshold);
  auto row = [](const IsrFigures& x) {
    return Json{{"precision", x.precision}, {"recall", x.recall}, {"ap", x.ap}, {"positives", x.positives},
                {"pairs", x.pairs}};
  };
  Json j = {{"world", dir},          {"split", split},          {"kept_epoch", kept},
            {"threshold", us.threshold}, {"unknown", row(a)}, {"unseen", row(b)}};
  char line[512];
  std::snprintf(line, sizeof(line),
                "| kind | precision | recall | AP | positives | pairs |\n| --- | --- | --- | --- | --- | --- |\n"
                "| unknown | %.3f | %.3f | %.3f | %lld | %lld |\n| unseen | %.3f | %.3f | %.3f | %lld | %lld |\n"
                "(%s split, UOI of epoch %lld, threshold %.2f)\nuoi_unknown_ap: %.4f\nuoi_unseen_ap: %.4f\n",
                a.precision, a.recall, a.ap, (long long)a.positives, (long long)a.pairs, b.precision, b.recall, b.ap,
                (long long)b.positives, (long long)b.pairs, split.c_str(), (long long)kept, us.threshold, a.ap,
                b.ap);
  *report = line;
  if (!out.empty()) ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(out, j.dump(2) + "\n"));
  return j;
}

}  // namespace zsnav::stages
