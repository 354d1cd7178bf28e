#include "stages/nav/run_files.h"

#include <dirent.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>

#include "models/checkpoint.h"
#include "models/nav/registry.h"
#include "pipeline/artifact.h"
#include "stages/nav/hogwild.h"

namespace zsnav::stages {

using models::Mat;
using pipeline::Json;
using pipeline::Status;
using F = Mat<float>;

std::string CurvesCsv(const std::string& out) { return out + ".curves.csv"; }
std::string CurvesPng(const std::string& out) { return out + ".curves.png"; }
std::string SnapshotDir(const std::string& out) { return out + ".snapshots"; }
std::string BestPath(const std::string& out) { return out + ".best.h5"; }
std::string SnapshotPath(const std::string& out, int64_t step) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "/step_%012lld.h5", (long long)step);
  return SnapshotDir(out) + buf;
}

std::vector<std::string> ListSnapshots(const std::string& ckpt) {
  std::vector<std::string> out;
  const std::string dir = SnapshotDir(ckpt);
  DIR* d = opendir(dir.c_str());
  if (!d) return out;
  while (dirent* e = readdir(d)) {
    const std::string n = e->d_name;
    if (n.rfind("step_", 0) == 0 && n.size() > 3 && n.substr(n.size() - 3) == ".h5") out.push_back(dir + "/" + n);
  }
  closedir(d);
  std::sort(out.begin(), out.end());  // zero-padded steps sort in order
  return out;
}

namespace {

std::string Key(int w, const std::string& k) { return "worker" + std::to_string(w) + "/" + k; }

Status WriteModelAttrs(pipeline::H5File* f, const Shared& sh, const Json& run, int64_t step) {
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "zsnav_nav_checkpoint_schema", kNavCheckpointSchema));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "model", sh.net->name()));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "model_config", sh.net->ConfigJson().dump()));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "run", run.dump()));
  // Provenance only: a run may resume in the other precision.
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "gemm", sh.net->gemm()));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "world", sh.world->dir));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "backbone_fingerprint", sh.world->backbone_fingerprint));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "detector_fingerprint", sh.world->detector_fingerprint));
  if (!sh.world->uoi_fingerprint.empty())  // only a run that read the UOI buffers
    ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "uoi_fingerprint", sh.world->uoi_fingerprint));
  return f->SetAttr("/", "step", step);
}

Status SaveFile(const std::string& path, const Shared& sh, const Json& run, int64_t step,
                const models::CheckpointExtras& extras) {
  return models::SaveCheckpoint(path, sh.params, nullptr, extras,
                                [&](pipeline::H5File* f) { return WriteModelAttrs(f, sh, run, step); });
}

// Everything a run needs to continue exactly: shared parameters and Adam
// state, counters, and each worker's environments, slot states and Rngs.
models::CheckpointExtras FullState(Shared* sh, const std::vector<std::unique_ptr<Worker>>& workers) {
  models::CheckpointExtras x;
  auto& st = sh->adam->state();
  auto& counts = sh->adam->step_counts();
  for (size_t i = 0; i < sh->params.size(); ++i) {
    const std::string& n = sh->params[i]->name;
    x.buffers["adam/" + n + "/m"] = st[i].m;
    x.buffers["adam/" + n + "/v"] = st[i].v;
    x.buffers["adam/" + n + "/vmax"] = st[i].vmax;
    x.counters["adam_step/" + n] = counts[i];
  }
  x.counters["steps"] = sh->steps.load();
  x.counters["episodes"] = sh->episodes.load();
  x.counters["updates"] = sh->updates.load();
  x.counters["workers"] = int64_t(workers.size());
  for (const auto& wp : workers) {
    const Worker& w = *wp;
    w.state->Export(&x.buffers, Key(w.id, ""));
    F ret(1, Eigen::Index(w.returns.size()));
    for (size_t n = 0; n < w.returns.size(); ++n) ret(0, Eigen::Index(n)) = w.returns[n];
    x.buffers[Key(w.id, "returns")] = ret;
    const uint64_t* rw = w.rng.state();
    for (int k = 0; k < 4; ++k) x.counters[Key(w.id, "rng" + std::to_string(k))] = int64_t(rw[k]);
    if (w.sampler) {
      auto ss = w.sampler->State();
      for (size_t k = 0; k < ss.size(); ++k) x.counters[Key(w.id, "sampler" + std::to_string(k))] = int64_t(ss[k]);
    }
    x.counters[Key(w.id, "fixed_next")] = w.fixed_next;
    if (sh->places_width > 0) {  // state indices, exact in float32 below 2^24; -1 pads
      F places = F::Constant(Eigen::Index(w.envs.size()), sh->places_width, -1.0f);
      for (size_t n = 0; n < w.envs.size(); ++n)
        if (!w.envs[n].done())
          for (size_t k = 0; k < w.envs[n].places().size(); ++k)
            places(Eigen::Index(n), Eigen::Index(k)) = float(w.envs[n].places()[k]);
      x.buffers[Key(w.id, "places")] = places;
    }
    for (size_t n = 0; n < w.envs.size(); ++n) {
      const data::OfflineEnv& e = w.envs[n];
      const std::string p = "env" + std::to_string(n) + "/";
      const data::Episode& ep = e.episode();
      x.counters[Key(w.id, p + "done")] = e.done();
      x.counters[Key(w.id, p + "prev")] = w.prev[n];
      if (e.done()) continue;
      const int32_t ints[] = {ep.scene, ep.start, ep.target_class, ep.kind, ep.lstar, ep.room_type, ep.max_steps};
      for (int k = 0; k < data::kEpisodeInts; ++k) x.counters[Key(w.id, p + "episode" + std::to_string(k))] = ints[k];
      x.counters[Key(w.id, p + "state")] = e.state();
      x.counters[Key(w.id, p + "steps")] = e.steps();
    }
  }
  return x;
}

}  // namespace

Json RunJson(const Shared& sh, int workers) {
  Json run = {{"model", sh.net->name()},
              {"model_config", sh.net->ConfigJson()},
              {"envs", sh.s.envs},
              {"rollout", sh.s.rollout},
              {"targets", sh.s.targets},
              {"seed", sh.opt->seed},
              {"workers", workers}};
  // Absent at the defaults, so runs from before these settings resume.
  const Json ep = sh.s.EpisodeJson();
  if (!ep.empty()) run["episodes"] = ep;
  return run;
}

Status SaveRun(Shared* sh, const std::vector<std::unique_ptr<Worker>>& workers, const Json& run) {
  const std::string& out = sh->opt->out;
  if (out.empty()) return Status::Ok();
  const int64_t step = sh->steps.load();
  if (!pipeline::MakeDirs(SnapshotDir(out))) return Status::IoError("cannot create " + SnapshotDir(out));
  ZSNAV_RETURN_IF_ERROR(SaveFile(SnapshotPath(out, step), *sh, run, step, {}));
  return SaveFile(out, *sh, run, step, FullState(sh, workers));
}

Status CheckRunPerception(const std::string& out, const NavWorld& world, bool restart, bool quiet) {
  std::string bb, dt, uo;
  {
    auto f = pipeline::H5File::Open(out);
    if (!f.ok()) return f.status();
    auto b = f.value().GetAttrString("/", "backbone_fingerprint");
    if (!b.ok()) return b.status();
    auto d = f.value().GetAttrString("/", "detector_fingerprint");
    if (!d.ok()) return d.status();
    bb = b.value(), dt = d.value();
    if (f.value().HasAttr("/", "uoi_fingerprint")) uo = f.value().GetAttrString("/", "uoi_fingerprint").value();
  }
  const std::string what = world.PerceptionMismatch(out, bb, dt, uo);
  if (what.empty()) return Status::Ok();
  const std::string aside = out + ".stale-" + dt;
  if (!restart)
    return Status::DataError(what + ". Hint: --restart-stale moves that run's files to " + aside +
                             "/ and trains anew (or pass another --out).");
  if (!pipeline::MakeDirs(aside)) return Status::IoError("cannot create " + aside);
  for (const std::string& p : {BestPath(out), CurvesCsv(out), CurvesPng(out), SnapshotDir(out), out}) {
    if (!pipeline::FileExists(p)) continue;
    const std::string to = aside + "/" + std::filesystem::path(p).filename().string();
    std::error_code ec;
    std::filesystem::rename(p, to, ec);
    if (ec) return Status::IoError("cannot move " + p + " to " + to + ": " + ec.message());
  }
  if (!quiet) std::fprintf(stderr, "[train] %s; moved that run to %s/, training anew\n", what.c_str(), aside.c_str());
  return Status::Ok();
}

Status ResumeRun(const std::string& path, Shared* sh, std::vector<std::unique_ptr<Worker>>* workers, const Json& run,
                 bool workers_too) {
  auto f = pipeline::H5File::Open(path);
  if (!f.ok()) return f.status();
  const pipeline::H5File& h = f.value();
  auto schema = h.GetAttrInt("/", "zsnav_nav_checkpoint_schema");
  if (!schema.ok() || schema.value() != kNavCheckpointSchema)
    return Status::DataError(path + ": zsnav_nav_checkpoint_schema: expected " + std::to_string(kNavCheckpointSchema) +
                             (schema.ok() ? ", got " + std::to_string(schema.value()) : ", missing"));
  auto saved = h.GetAttrString("/", "run");
  if (!saved.ok()) return saved.status();
  if (saved.value() != run.dump())
    return Status::InvalidArgument(path + ": was trained with " + saved.value() + ", this run is " + run.dump() +
                                   ". Hint: use the same options, or another --out to start afresh.");
  models::CheckpointExtras x;
  for (size_t i = 0; i < sh->params.size(); ++i) {
    const std::string& n = sh->params[i]->name;
    for (const char* k : {"/m", "/v", "/vmax"}) x.buffers["adam/" + n + k] = sh->params[i]->value;
  }
  if (workers_too)
    for (const auto& w : *workers) {
      w->state->Export(&x.buffers, Key(w->id, ""));
      x.buffers[Key(w->id, "returns")] = F::Zero(1, Eigen::Index(w->returns.size()));
      if (sh->places_width > 0) x.buffers[Key(w->id, "places")] = F::Zero(Eigen::Index(w->envs.size()), sh->places_width);
    }
  ZSNAV_RETURN_IF_ERROR(models::ReadCheckpoint(h, sh->params, nullptr, &x));
  auto need = [&](const std::string& k) -> pipeline::StatusOr<int64_t> {
    auto it = x.counters.find(k);
    if (it == x.counters.end()) return Status::DataError(path + ": counter '" + k + "' missing");
    return it->second;
  };
#define ZSNAV_NEED(var, key)       \
  auto var##_ = need(key);         \
  if (!var##_.ok()) return var##_.status(); \
  const int64_t var = var##_.value();
  ZSNAV_NEED(nworkers, "workers");
  if (workers_too && nworkers != int64_t(workers->size()))
    return Status::InvalidArgument(path + ": saved by " + std::to_string(nworkers) + " workers, this run has " +
                                   std::to_string(workers->size()) + ". Hint: pass --workers " +
                                   std::to_string(nworkers) + ".");
  auto& st = sh->adam->state();
  auto& counts = sh->adam->step_counts();
  for (size_t i = 0; i < sh->params.size(); ++i) {
    const std::string& n = sh->params[i]->name;
    st[i].m = x.buffers["adam/" + n + "/m"];
    st[i].v = x.buffers["adam/" + n + "/v"];
    st[i].vmax = x.buffers["adam/" + n + "/vmax"];
    ZSNAV_NEED(cnt, "adam_step/" + n);
    counts[i] = cnt;
  }
  ZSNAV_NEED(steps, "steps");
  ZSNAV_NEED(episodes, "episodes");
  ZSNAV_NEED(updates, "updates");
  sh->steps = steps, sh->episodes = episodes, sh->updates = updates;
  if (!workers_too) return Status::Ok();
  for (auto& wp : *workers) {
    Worker& w = *wp;
    ZSNAV_RETURN_IF_ERROR(w.state->Import(x.buffers, Key(w.id, ""), path));
    const F& ret = x.buffers[Key(w.id, "returns")];
    for (size_t n = 0; n < w.returns.size(); ++n) w.returns[n] = ret(0, Eigen::Index(n));
    uint64_t rw[4];
    for (int k = 0; k < 4; ++k) {
      ZSNAV_NEED(v, Key(w.id, "rng" + std::to_string(k)));
      rw[k] = uint64_t(v);
    }
    w.rng = pipeline::Rng::FromState(rw);
    if (w.sampler) {
      std::vector<uint64_t> ss(5);
      for (size_t k = 0; k < 5; ++k) {
        ZSNAV_NEED(v, Key(w.id, "sampler" + std::to_string(k)));
        ss[k] = uint64_t(v);
      }
      w.sampler->Restore(ss);
    }
    ZSNAV_NEED(fixed_next, Key(w.id, "fixed_next"));
    w.fixed_next = fixed_next;
    for (size_t n = 0; n < w.envs.size(); ++n) {
      const std::string p = "env" + std::to_string(n) + "/";
      ZSNAV_NEED(done, Key(w.id, p + "done"));
      ZSNAV_NEED(prev, Key(w.id, p + "prev"));
      w.prev[n] = int(prev);
      if (done) continue;
      int32_t ints[data::kEpisodeInts];
      for (int k = 0; k < data::kEpisodeInts; ++k) {
        ZSNAV_NEED(v, Key(w.id, p + "episode" + std::to_string(k)));
        ints[k] = int32_t(v);
      }
      data::Episode ep{ints[0], ints[1], ints[2], ints[3], ints[4], ints[5], ints[6]};
      ZSNAV_NEED(state, Key(w.id, p + "state"));
      ZSNAV_NEED(esteps, Key(w.id, p + "steps"));
      if (ep.scene < 0 || ep.scene >= int(sh->world->scenes.size()) ||
          sh->world->scenes[size_t(ep.scene)].TargetRow(ep.target_class) < 0 || state < 0 ||
          state >= sh->world->scenes[size_t(ep.scene)].num_states() || esteps < 0 || esteps >= ep.max_steps)
        return Status::DataError(path + ": " + Key(w.id, p) + ": episode does not fit this world's training scenes");
      std::vector<int> places;  // kept only when the reward uses them
      if (sh->places_width > 0) {
        const F& b = x.buffers[Key(w.id, "places")];
        const int ns = sh->world->scenes[size_t(ep.scene)].num_states();
        for (Eigen::Index k = 0; k < b.cols() && b(Eigen::Index(n), k) != -1.0f; ++k) {
          const float v = b(Eigen::Index(n), k);
          if (!(v >= 0 && v < float(ns) && v == float(int(v))) || k > esteps)
            return Status::DataError(path + ": " + Key(w.id, "places") + ": row " + std::to_string(n) +
                                     ": expected at most " + std::to_string(esteps + 1) + " state indices 0.." +
                                     std::to_string(ns - 1) + ", got " + std::to_string(v) + " at " +
                                     std::to_string(k));
          places.push_back(int(v));
        }
        if (places.empty())
          return Status::DataError(path + ": " + Key(w.id, "places") + ": row " + std::to_string(n) +
                                   ": expected the episode's start, got none");
      }
      w.envs[n].Restore(ep, int(state), int(esteps), places);
    }
  }
#undef ZSNAV_NEED
  return Status::Ok();
}

pipeline::StatusOr<LoadedModel> LoadModel(const std::string& path) {
  auto f = pipeline::H5File::Open(path);
  if (!f.ok()) return f.status();
  const pipeline::H5File& h = f.value();
  auto schema = h.GetAttrInt("/", "zsnav_nav_checkpoint_schema");
  if (!schema.ok())
    return Status::DataError(path + ": not a zsnav navigation checkpoint (no zsnav_nav_checkpoint_schema)");
  if (schema.value() != kNavCheckpointSchema)
    return Status::DataError(path + ": zsnav_nav_checkpoint_schema: expected " + std::to_string(kNavCheckpointSchema) +
                             ", got " + std::to_string(schema.value()));
  LoadedModel m;
  auto model = h.GetAttrString("/", "model");
  auto config = h.GetAttrString("/", "model_config");
  auto bb = h.GetAttrString("/", "backbone_fingerprint");
  auto dt = h.GetAttrString("/", "detector_fingerprint");
  auto step = h.GetAttrInt("/", "step");
  if (!model.ok() || !config.ok() || !bb.ok() || !dt.ok() || !step.ok())
    return Status::DataError(path + ": checkpoint attributes model/model_config/fingerprints/step missing");
  m.model = model.value();
  const models::NavNetEntry* entry = models::FindNavNet(m.model);
  if (!entry)
    return Status::DataError(path + ": model: expected " + models::NavNetNames() + ", got '" + m.model + "'");
  m.config = Json::parse(config.value(), nullptr, false);
  if (m.config.is_discarded()) return Status::DataError(path + ": model_config is not JSON");
  auto run = h.GetAttrString("/", "run");
  if (run.ok()) {
    Json rj = Json::parse(run.value(), nullptr, false);
    if (rj.is_discarded() || !rj.is_object()) return Status::DataError(path + ": run is not a JSON object");
    m.targets = rj.value("targets", std::string("known"));
  }
  m.backbone_fingerprint = bb.value(), m.detector_fingerprint = dt.value(), m.step = step.value();
  if (h.HasAttr("/", "uoi_fingerprint")) m.uoi_fingerprint = h.GetAttrString("/", "uoi_fingerprint").value();
  auto net = entry->load(m.config, path + ":model_config");
  if (!net.ok()) return net.status();
  auto params = models::NavParams(net.value().get());
  ZSNAV_RETURN_IF_ERROR(models::ReadCheckpoint(h, params, nullptr, nullptr));
  m.net = std::move(net.value());
  return m;
}

std::vector<Mat<float>> LoadedModel::Params() const {
  std::vector<Mat<float>> out;
  for (auto* p : models::NavParams(net.get())) out.push_back(p->value);
  return out;
}

Status CheckModelFitsWorld(const LoadedModel& m, const std::string& ckpt, const NavWorld& w) {
  const std::string mismatch =
      w.PerceptionMismatch(ckpt, m.backbone_fingerprint, m.detector_fingerprint, m.uoi_fingerprint);
  if (!mismatch.empty()) return Status::DataError(mismatch + ". Hint: retrain the agent after retraining perception.");
  if (m.net->shape() != w.shape())
    return Status::DataError(ckpt + ": model sizes " + m.net->shape().ToJson().dump() +
                             " do not fit the world's maps and classes " + w.shape().ToJson().dump());
  return Status::Ok();
}

}  // namespace zsnav::stages
