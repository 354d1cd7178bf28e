#include "stages/nav/train.h"

#include <dirent.h>
#include <sys/stat.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <condition_variable>
#include <sstream>
#include <thread>

#include "data/env/episode_sampler.h"
#include "data/env/offline_env.h"
#include "models/checkpoint.h"
#include "models/nn/losses.h"
#include "models/nn/optim.h"
#include "pipeline/artifact.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

using models::Mat;
using pipeline::Json;
using pipeline::Status;
using F = Mat<float>;
using Net = models::BaselineNet<float>;

namespace {
constexpr int64_t kNavCheckpointSchema = 1;

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// One worker: its local copy of the network, its environments and draws.
struct Worker {
  int id = 0;
  Net net;
  std::vector<models::Param<float>*> params;
  std::vector<data::OfflineEnv> envs;
  std::vector<int> prev;       // previous action per environment (-1: none)
  std::vector<float> returns;  // reward so far of the current episode
  F h, c;
  std::unique_ptr<data::TrainingEpisodeSampler> sampler;
  std::unique_ptr<NavReader> reader;
  pipeline::Rng rng{0};
  int64_t fixed_next = 0;
  int64_t steps = 0, updates = 0;  // this run
};

struct Window {
  int64_t episodes = 0;
  double reward = 0, success = 0, length = 0;
};

struct Shared {
  const NavWorld* world = nullptr;
  TrainSettings s;
  const TrainOptions* opt = nullptr;
  Net net;
  std::vector<models::Param<float>*> params;
  std::unique_ptr<models::SharedAdam<float>> adam;
  std::atomic<int64_t> steps{0}, episodes{0}, updates{0};
  int64_t budget = 0;
  // Checkpoints pause the workers between rollouts: the main thread sets
  // pause_requested and waits until every worker is parked or finished.
  std::mutex pause_mu;
  std::condition_variable pause_cv;
  bool pause_requested = false;
  int parked = 0;
  std::mutex stats_mu;
  Window window;
  std::vector<int> kinds;
  std::atomic<bool> stop{false};
  std::mutex err_mu;
  Status error;
  int finished = 0;  // under pause_mu
};

void SetError(Shared* sh, Status s) {
  std::lock_guard<std::mutex> g(sh->err_mu);
  if (sh->error.ok()) sh->error = std::move(s);
  sh->stop = true;
}

data::Episode NextEpisode(Shared* sh, Worker* w) {
  if (!sh->opt->episodes.empty()) {
    const auto& list = sh->opt->episodes;
    return list[size_t(w->fixed_next++ % int64_t(list.size()))];
  }
  return w->sampler->Next();
}

int Sample(const float* logits, pipeline::Rng* rng) {
  float m = logits[0];
  for (int k = 1; k < models::kNumActions; ++k) m = std::max(m, logits[k]);
  double p[models::kNumActions], z = 0;
  for (int k = 0; k < models::kNumActions; ++k) z += p[k] = std::exp(double(logits[k] - m));
  double u = rng->Uniform() * z;
  for (int k = 0; k < models::kNumActions - 1; ++k) {
    if (u < p[k]) return k;
    u -= p[k];
  }
  return models::kNumActions - 1;
}

// One rollout of one worker: steps, loss, gradient, Hogwild apply.
void Rollout(Shared* sh, Worker* w, Net::Rollout* r, Net::Rollout* boot) {
  const NavWorld& world = *sh->world;
  const int E = sh->s.envs, T = sh->s.rollout;
  const models::BaselineConfig& cfg = w->net.config();
  F maps(E, cfg.map_dim()), tgt(E, cfg.target_dim()), det(E, cfg.det_input()), prev(E, models::kNumActions);
  F logits, values, all_logits(T * E, models::kNumActions), all_values(T * E, 1);
  std::vector<std::vector<uint8_t>> resets(size_t(T), std::vector<uint8_t>(size_t(E), 0));
  std::vector<float> rewards(size_t(T * E));
  std::vector<uint8_t> dones(size_t(T * E));
  std::vector<int> actions(size_t(T * E));
  auto fill = [&](int n) {
    const data::OfflineEnv& env = w->envs[size_t(n)];
    const int scene = env.episode().scene, state = env.state();
    Status st = w->reader->FillMap(scene, state, maps.row(n).data());
    if (st.ok()) st = w->reader->FillDetections(scene, state, det.row(n).data());
    if (!st.ok()) return SetError(sh, st), false;
    const auto& t = world.Target(env.episode().target_class);
    std::memcpy(tgt.row(n).data(), t.data(), sizeof(float) * t.size());
    prev.row(n).setZero();
    if (w->prev[size_t(n)] >= 0) prev(n, w->prev[size_t(n)]) = 1.0f;
    return true;
  };
  sh->adam->Pull(w->params);
  w->net.Begin(E, T, r);
  std::vector<int> started;
  for (int t = 0; t < T; ++t) {
    for (int n = 0; n < E; ++n) {
      data::OfflineEnv& env = w->envs[size_t(n)];
      if (env.done()) {
        const data::Episode ep = NextEpisode(sh, w);
        env.Reset(ep);
        started.push_back(ep.kind);
        w->h.row(n).setZero(), w->c.row(n).setZero();
        w->prev[size_t(n)] = -1, w->returns[size_t(n)] = 0;
        resets[size_t(t)][size_t(n)] = 1;
      }
      if (!fill(n)) return;
    }
    w->net.Step({&maps, &tgt, &det, &prev}, &w->h, &w->c, &logits, &values, r);
    all_logits.middleRows(t * E, E) = logits;
    all_values.middleRows(t * E, E) = values;
    for (int n = 0; n < E; ++n) {
      const int a = Sample(logits.row(n).data(), &w->rng);
      const data::StepResult res = w->envs[size_t(n)].Step(a);
      const size_t q = size_t(t * E + n);
      actions[q] = a, rewards[q] = res.reward, dones[q] = res.done;
      w->prev[size_t(n)] = a;
      w->returns[size_t(n)] += res.reward;
      if (res.done) {
        std::lock_guard<std::mutex> g(sh->stats_mu);
        sh->window.episodes += 1;
        sh->window.reward += w->returns[size_t(n)];
        sh->window.success += res.success;
        sh->window.length += w->envs[size_t(n)].steps();
        sh->episodes += 1;
      }
    }
  }
  // Bootstrap values of the environments still inside an episode.
  std::vector<float> bootstrap(size_t(E), 0.0f);
  bool any = false;
  for (int n = 0; n < E; ++n) any = any || !w->envs[size_t(n)].done();
  if (any) {
    for (int n = 0; n < E; ++n)
      if (!w->envs[size_t(n)].done() && !fill(n)) return;
    F hb = w->h, cb = w->c;
    w->net.Begin(E, 1, boot, r);
    w->net.Step({&maps, &tgt, &det, &prev}, &hb, &cb, &logits, &values, boot);
    for (int n = 0; n < E; ++n)
      if (!w->envs[size_t(n)].done()) bootstrap[size_t(n)] = values(n, 0);
  }
  // The A3C loss per environment and episode segment, averaged over environments.
  F dlogits = F::Zero(T * E, models::kNumActions), dvalues = F::Zero(T * E, 1);
  models::A3cOptions ao;
  double total = 0;
  for (int n = 0; n < E; ++n) {
    int t0 = 0;
    for (int t = 0; t < T; ++t) {
      const bool end = dones[size_t(t * E + n)];
      if (!end && t < T - 1) continue;
      const int len = t - t0 + 1;
      F lo(len, models::kNumActions), va(len, 1), dl, dv;
      std::vector<int> acts(static_cast<size_t>(len));
      std::vector<float> rews(static_cast<size_t>(len));
      for (int k = 0; k < len; ++k) {
        const int q = (t0 + k) * E + n;
        lo.row(k) = all_logits.row(q), va(k, 0) = all_values(q, 0);
        acts[size_t(k)] = actions[size_t(q)], rews[size_t(k)] = rewards[size_t(q)];
      }
      total += models::A3cLoss(lo, va, acts, rews, end ? 0.0f : bootstrap[size_t(n)], ao, &dl, &dv).total;
      for (int k = 0; k < len; ++k) {
        const int q = (t0 + k) * E + n;
        dlogits.row(q) = dl.row(k) / float(E), dvalues(q, 0) = dv(k, 0) / float(E);
      }
      t0 = t + 1;
    }
  }
  const int64_t step = sh->steps.load();
  if (!std::isfinite(total)) {
    SetError(sh, Status::DataError("step " + std::to_string(step) + ": non-finite A3C loss (worker " +
                                   std::to_string(w->id) + "). Hint: lower the learning rate."));
    return;
  }
  models::ZeroGrad<float>(&w->net);
  w->net.Backward(*r, dlogits, dvalues, resets);
  // The norm is non-finite exactly when a gradient is; only then look for it.
  if (!std::isfinite(models::ClipGradNorm(w->params, sh->s.clip))) {
    Status fin = models::CheckFiniteGradients(w->params, step);
    SetError(sh, fin.ok() ? Status::DataError("step " + std::to_string(step) + ": non-finite gradient norm") : fin);
    return;
  }
  sh->adam->Push(w->params);
  w->steps += int64_t(T) * E, w->updates += 1;
  sh->steps += int64_t(T) * E;
  sh->updates += 1;
  if (!started.empty()) {
    std::lock_guard<std::mutex> g(sh->stats_mu);
    sh->kinds.insert(sh->kinds.end(), started.begin(), started.end());
  }
}

void RunWorker(Shared* sh, Worker* w) {
  Net::Rollout r, boot;
  while (!sh->stop) {
    {
      std::unique_lock<std::mutex> l(sh->pause_mu);
      if (sh->pause_requested) {
        ++sh->parked;
        sh->pause_cv.notify_all();
        sh->pause_cv.wait(l, [&] { return !sh->pause_requested; });
        --sh->parked;
      }
    }
    if (sh->steps.load() >= sh->budget) break;
    Rollout(sh, w, &r, &boot);
  }
  std::lock_guard<std::mutex> l(sh->pause_mu);
  ++sh->finished;
  sh->pause_cv.notify_all();
}

// Runs `f` while every worker is parked between rollouts.
template <typename Fn>
void WithWorkersPaused(Shared* sh, int workers, Fn f) {
  {
    std::unique_lock<std::mutex> l(sh->pause_mu);
    sh->pause_requested = true;
    sh->pause_cv.wait(l, [&] { return sh->parked + sh->finished == workers; });
  }
  f();
  {
    std::lock_guard<std::mutex> l(sh->pause_mu);
    sh->pause_requested = false;
  }
  sh->pause_cv.notify_all();
}

// --- Checkpoints ----------------------------------------------------------

std::string Key(int w, const std::string& k) { return "worker" + std::to_string(w) + "/" + k; }

const char* GemmName(const Net& net) { return net.lstm.bf16_gemm ? "bf16" : "fp32"; }

Json RunJson(const Shared& sh) {
  return {{"model", "baseline"},
          {"model_config", models::BaselineConfigToJson(sh.net.config())},
          {"envs", sh.s.envs},
          {"rollout", sh.s.rollout},
          {"targets", sh.opt->targets},
          {"seed", sh.opt->seed}};
}

Status WriteModelAttrs(pipeline::H5File* f, const Shared& sh, const Json& run, int64_t step) {
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "zsnav_nav_checkpoint_schema", kNavCheckpointSchema));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "model", std::string("baseline")));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "model_config", models::BaselineConfigToJson(sh.net.config()).dump()));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "run", run.dump()));
  // Provenance only: a run may resume in the other precision.
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "gemm", std::string(GemmName(sh.net))));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "world", sh.world->dir));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "backbone_fingerprint", sh.world->backbone_fingerprint));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "detector_fingerprint", sh.world->detector_fingerprint));
  return f->SetAttr("/", "step", step);
}

Status SaveFile(const std::string& path, const Shared& sh, const Json& run, int64_t step,
                const models::CheckpointExtras& extras) {
  return models::SaveCheckpoint(path, sh.params, nullptr, extras,
                                [&](pipeline::H5File* f) { return WriteModelAttrs(f, sh, run, step); });
}

// Everything a run needs to continue exactly: shared parameters and Adam
// state, counters, and each worker's environments, LSTM states and Rngs.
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
    x.buffers[Key(w.id, "h")] = w.h;
    x.buffers[Key(w.id, "c")] = w.c;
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

std::string CurvesCsv(const std::string& out) { return out + ".curves.csv"; }
std::string CurvesPng(const std::string& out) { return out + ".curves.png"; }
std::string SnapshotDir(const std::string& out) { return out + ".snapshots"; }
std::string SnapshotPath(const std::string& out, int64_t step) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "/step_%012lld.h5", (long long)step);
  return SnapshotDir(out) + buf;
}

Status Checkpoint(Shared* sh, const std::vector<std::unique_ptr<Worker>>& workers, const Json& run) {
  const std::string& out = sh->opt->out;
  if (out.empty()) return Status::Ok();
  const int64_t step = sh->steps.load();
  if (!pipeline::MakeDirs(SnapshotDir(out))) return Status::IoError("cannot create " + SnapshotDir(out));
  ZSNAV_RETURN_IF_ERROR(SaveFile(SnapshotPath(out, step), *sh, run, step, {}));
  return SaveFile(out, *sh, run, step, FullState(sh, workers));
}

// Ok when `out` was trained on the world's perception; else refused or,
// with `restart`, the run's files moved aside (see train.h).
Status CheckRunPerception(const std::string& out, const NavWorld& world, bool restart, bool quiet) {
  std::string bb, dt;
  {
    auto f = pipeline::H5File::Open(out);
    if (!f.ok()) return f.status();
    auto b = f.value().GetAttrString("/", "backbone_fingerprint");
    if (!b.ok()) return b.status();
    auto d = f.value().GetAttrString("/", "detector_fingerprint");
    if (!d.ok()) return d.status();
    bb = b.value(), dt = d.value();
  }
  const std::string what = world.PerceptionMismatch(out, bb, dt);
  if (what.empty()) return Status::Ok();
  const std::string aside = out + ".stale-" + dt;
  if (!restart)
    return Status::DataError(what + ". Hint: --restart-stale moves that run's files to " + aside +
                             "/ and trains anew (or pass another --out).");
  if (!pipeline::MakeDirs(aside)) return Status::IoError("cannot create " + aside);
  for (const std::string& p : {out + ".best.h5", CurvesCsv(out), CurvesPng(out), SnapshotDir(out), out}) {
    if (!pipeline::FileExists(p)) continue;
    const std::string to = aside + "/" + std::filesystem::path(p).filename().string();
    std::error_code ec;
    std::filesystem::rename(p, to, ec);
    if (ec) return Status::IoError("cannot move " + p + " to " + to + ": " + ec.message());
  }
  if (!quiet) std::fprintf(stderr, "[train] %s; moved that run to %s/, training anew\n", what.c_str(), aside.c_str());
  return Status::Ok();
}

Status Resume(const std::string& path, Shared* sh, std::vector<std::unique_ptr<Worker>>* workers, const Json& run) {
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
  for (const auto& w : *workers) {
    x.buffers[Key(w->id, "h")] = w->h;
    x.buffers[Key(w->id, "c")] = w->c;
    x.buffers[Key(w->id, "returns")] = F::Zero(1, Eigen::Index(w->returns.size()));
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
  if (nworkers != int64_t(workers->size()))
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
  for (auto& wp : *workers) {
    Worker& w = *wp;
    w.h = x.buffers[Key(w.id, "h")];
    w.c = x.buffers[Key(w.id, "c")];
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
      w.envs[n].Restore(ep, int(state), int(esteps));
    }
  }
#undef ZSNAV_NEED
  return Status::Ok();
}

void Plot(cv::Mat* img, cv::Rect box, const std::vector<CurveRow>& rows, double CurveRow::*field, const char* name,
          cv::Scalar color) {
  cv::rectangle(*img, box, cv::Scalar(180, 180, 180), 1);
  double lo = 1e300, hi = -1e300;
  for (const auto& r : rows) lo = std::min(lo, r.*field), hi = std::max(hi, r.*field);
  if (rows.empty()) lo = 0, hi = 1;
  if (hi - lo < 1e-9) hi = lo + 1;
  const double x0 = rows.empty() ? 0 : double(rows.front().step), x1 = rows.empty() ? 1 : double(rows.back().step);
  std::vector<cv::Point> pts;
  for (const auto& r : rows) {
    const double fx = x1 > x0 ? (double(r.step) - x0) / (x1 - x0) : 0.5;
    const double fy = (r.*field - lo) / (hi - lo);
    pts.emplace_back(box.x + 6 + int(fx * (box.width - 12)), box.y + box.height - 6 - int(fy * (box.height - 24)));
  }
  if (pts.size() > 1) cv::polylines(*img, pts, false, color, 2, cv::LINE_AA);
  if (pts.size() == 1) cv::circle(*img, pts[0], 3, color, -1);
  char label[160];
  std::snprintf(label, sizeof(label), "%s  [%.3g, %.3g]   steps %.3g .. %.3g", name, lo, hi, x0, x1);
  cv::putText(*img, label, {box.x + 8, box.y + 16}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(40, 40, 40), 1,
              cv::LINE_AA);
}

}  // namespace

// --- Public -----------------------------------------------------------------

TrainSettings TrainFor(const data::WorldConfig& cfg) {
  TrainSettings s;
  models::BaselineConfig& m = s.sizes;
  if (cfg.profile == "tiny") {
    m.img_emb = 16, m.tgt_emb = 16, m.det_emb = 16, m.act_emb = 6, m.mix = 8, m.hidden = 64;
    s.steps = 300000, s.envs = 8, s.rollout = 10, s.lr = 3e-3;
  } else if (cfg.profile == "default") {
    m.img_emb = 32, m.tgt_emb = 32, m.det_emb = 32, m.act_emb = 10, m.mix = 16, m.hidden = 256;
    s.steps = 2000000, s.envs = 8, s.rollout = 20, s.lr = 3e-4;
  } else {  // paper: SAVN's sizes and lr
    s.steps = 120000000, s.envs = 64, s.rollout = 20, s.lr = 1e-4;
  }
  return s;
}

int64_t PeakRssKb() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::atoll(line.c_str() + 6);
  return 0;
}

Status WriteCurves(const std::string& csv, const std::string& png, const std::vector<CurveRow>& rows) {
  std::string text = "step,episodes,reward,success_rate,episode_length,seconds\n";
  char line[256];
  for (const auto& r : rows) {
    std::snprintf(line, sizeof(line), "%lld,%lld,%.6f,%.4f,%.4f,%.2f\n", (long long)r.step, (long long)r.episodes,
                  r.reward, r.success, r.length, r.seconds);
    text += line;
  }
  ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(csv, text));
  cv::Mat img(720, 960, CV_8UC3, cv::Scalar(255, 255, 255));
  Plot(&img, {20, 10, 920, 225}, rows, &CurveRow::reward, "mean episode reward", cv::Scalar(200, 80, 20));
  Plot(&img, {20, 245, 920, 225}, rows, &CurveRow::success, "success rate (%)", cv::Scalar(30, 150, 30));
  Plot(&img, {20, 480, 920, 225}, rows, &CurveRow::length, "episode length", cv::Scalar(30, 30, 200));
  const std::string partial = png + ".partial.png";
  if (!cv::imwrite(partial, img)) return Status::IoError("cannot write " + partial);
  if (std::rename(partial.c_str(), png.c_str()) != 0) return Status::IoError("cannot rename to " + png);
  return Status::Ok();
}

pipeline::StatusOr<std::vector<CurveRow>> ReadCurves(const std::string& csv) {
  std::ifstream in(csv);
  if (!in) return Status::NotFound(csv + ": cannot open");
  std::string line;
  std::getline(in, line);
  if (line.rfind("step,episodes,reward,success_rate,episode_length", 0) != 0)
    return Status::DataError(csv + ": header: expected step,episodes,reward,..., got '" + line + "'");
  std::vector<CurveRow> rows;
  int n = 1;
  while (std::getline(in, line)) {
    ++n;
    CurveRow r;
    long long st = 0, ep = 0;
    if (std::sscanf(line.c_str(), "%lld,%lld,%lf,%lf,%lf,%lf", &st, &ep, &r.reward, &r.success, &r.length,
                    &r.seconds) != 6)
      return Status::DataError(csv + ":" + std::to_string(n) + ": expected 6 numbers, got '" + line + "'");
    r.step = st, r.episodes = ep;
    rows.push_back(r);
  }
  return rows;
}

Status TrainOn(const NavWorld& world, const TrainSettings& s, const TrainOptions& opt, TrainReport* report) {
  if (world.scenes.empty()) return Status::InvalidArgument("Train(): no training scene");
  if (opt.workers < 1) return Status::InvalidArgument("--workers: expected >= 1, got " + std::to_string(opt.workers));
  if (s.envs < 1 || s.rollout < 1) return Status::InvalidArgument("--envs and --rollout: expected >= 1");
  bool bf16_gemm = false;
  if (opt.gemm == "bf16") {
    if (!models::bf16::Supported())
      return Status::InvalidArgument("--gemm bf16: this CPU has no AVX512_BF16 (use fp32)");
    bf16_gemm = true;
  } else if (opt.gemm != "fp32") {
    return Status::InvalidArgument("--gemm: expected fp32 | bf16, got '" + opt.gemm + "'");
  }
  std::vector<int> kinds;
  if (opt.targets == "known")
    kinds = {int(data::TargetKind::kKnown)};
  else if (opt.targets == "known+unknown")
    kinds = {int(data::TargetKind::kKnown), int(data::TargetKind::kUnknown)};
  else
    return Status::InvalidArgument("--targets: expected known | known+unknown, got '" + opt.targets + "'");
  for (size_t i = 0; i < opt.episodes.size(); ++i) {
    const data::Episode& e = opt.episodes[i];
    if (e.scene < 0 || e.scene >= int(world.scenes.size()) ||
        world.scenes[size_t(e.scene)].TargetRow(e.target_class) < 0 ||
        std::find(kinds.begin(), kinds.end(), e.kind) == kinds.end())
      return Status::InvalidArgument("Train(): episode " + std::to_string(i) +
                                     ": scene, target or kind not allowed in training");
  }
  Shared sh;
  sh.world = &world;
  sh.s = s;
  sh.opt = &opt;
  pipeline::Rng init(pipeline::SplitSeed(opt.seed, "baseline-init", 0));
  sh.net = Net(world.Fit(s.sizes), &init);
  sh.net.lstm.bf16_gemm = bf16_gemm;
  sh.params = models::CollectParams<float>(&sh.net);
  models::AdamOptions ao;
  ao.lr = s.lr;
  sh.adam = std::make_unique<models::SharedAdam<float>>(sh.params, ao);
  sh.budget = opt.steps;
  std::vector<std::unique_ptr<Worker>> workers;
  for (int k = 0; k < opt.workers; ++k) {
    auto w = std::make_unique<Worker>();
    w->id = k;
    w->net = sh.net;
    w->params = models::CollectParams<float>(&w->net);
    for (int n = 0; n < s.envs; ++n) w->envs.emplace_back(&world.scenes);
    w->reader = std::make_unique<NavReader>(&world);
    w->prev.assign(size_t(s.envs), -1);
    w->returns.assign(size_t(s.envs), 0.0f);
    w->h = F::Zero(s.envs, sh.net.config().hidden), w->c = w->h;
    w->rng = pipeline::Rng(pipeline::SplitSeed(opt.seed, "train-actions", uint64_t(k)));
    if (opt.episodes.empty()) {
      w->sampler = std::make_unique<data::TrainingEpisodeSampler>(
          &world.scenes, kinds, /*max_steps=*/30, pipeline::SplitSeed(opt.seed, "train-episodes", uint64_t(k)));
      if (!w->sampler->ok())
        return Status::DataError(world.dir + ": no training scene has a reachable target of kinds '" + opt.targets + "'");
    }
    workers.push_back(std::move(w));
  }
  Json run = RunJson(sh);
  run["workers"] = opt.workers;
  std::vector<CurveRow> curve;
  report->start_step = 0;
  // A run of other perception is refused or moved aside (then not resumed).
  if (!opt.out.empty() && pipeline::FileExists(opt.out))
    ZSNAV_RETURN_IF_ERROR(CheckRunPerception(opt.out, world, opt.restart_stale, opt.quiet));
  if (!opt.out.empty() && pipeline::FileExists(opt.out)) {
    ZSNAV_RETURN_IF_ERROR(Resume(opt.out, &sh, &workers, run));
    report->start_step = sh.steps.load();
    auto rows = ReadCurves(CurvesCsv(opt.out));
    if (rows.ok())
      for (const auto& r : rows.value())
        if (r.step <= report->start_step) curve.push_back(r);
    if (!opt.quiet)
      std::fprintf(stderr, "[train] resuming %s at step %lld\n", opt.out.c_str(), (long long)report->start_step);
  }
  const int64_t log_every = opt.log_every > 0 ? opt.log_every : std::max<int64_t>(1, opt.steps / 100);
  const int64_t ckpt_every = opt.checkpoint_every > 0 ? opt.checkpoint_every : std::max<int64_t>(1, opt.steps / 10);
  const double t0 = Now();
  const double prior_seconds = curve.empty() ? 0.0 : curve.back().seconds;
  int64_t next_log = (sh.steps.load() / log_every + 1) * log_every;
  int64_t next_ckpt = (sh.steps.load() / ckpt_every + 1) * ckpt_every;
  auto log_row = [&](int64_t step) {
    Window win;
    {
      std::lock_guard<std::mutex> g(sh.stats_mu);
      win = sh.window;
      sh.window = Window{};
    }
    if (win.episodes == 0) return;
    CurveRow r;
    r.step = step, r.episodes = sh.episodes.load();
    r.reward = win.reward / double(win.episodes), r.success = 100.0 * win.success / double(win.episodes);
    r.length = win.length / double(win.episodes), r.seconds = prior_seconds + Now() - t0;
    curve.push_back(r);
    if (!opt.quiet)
      std::fprintf(stderr, "[train] step %lld/%lld  episodes %lld  reward %.3f  SR %.1f%%  length %.1f  %.0f steps/s\n",
                   (long long)r.step, (long long)opt.steps, (long long)r.episodes, r.reward, r.success, r.length,
                   double(step - report->start_step) / std::max(1e-9, Now() - t0));
  };
  Eigen::setNbThreads(1);
  std::vector<std::thread> threads;
  for (auto& w : workers) threads.emplace_back(RunWorker, &sh, w.get());
  Status st;
  auto all_finished = [&] {
    std::lock_guard<std::mutex> l(sh.pause_mu);
    return sh.finished == opt.workers;
  };
  while (!all_finished()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    const int64_t step = sh.steps.load();
    if (step >= next_log && step < sh.budget) {
      log_row(step);
      next_log = (step / log_every + 1) * log_every;
    }
    if (step >= next_ckpt && step < sh.budget && !opt.out.empty()) {
      WithWorkersPaused(&sh, opt.workers, [&] {
        st = Checkpoint(&sh, workers, run);
        if (st.ok()) st = WriteCurves(CurvesCsv(opt.out), CurvesPng(opt.out), curve);
      });
      if (!st.ok()) sh.stop = true;
      next_ckpt = (sh.steps.load() / ckpt_every + 1) * ckpt_every;
    }
  }
  for (auto& t : threads) t.join();
  if (!sh.error.ok()) return sh.error;
  if (!st.ok()) return st;
  if (sh.steps.load() > report->start_step) log_row(sh.steps.load());
  if (!opt.out.empty()) {
    ZSNAV_RETURN_IF_ERROR(Checkpoint(&sh, workers, run));
    ZSNAV_RETURN_IF_ERROR(WriteCurves(CurvesCsv(opt.out), CurvesPng(opt.out), curve));
  }
  report->seconds = Now() - t0;
  report->steps = sh.steps.load();
  report->episodes = sh.episodes.load();
  report->updates = sh.updates.load();
  report->worker_steps.clear(), report->worker_updates.clear(), report->tensor_updates.clear();
  for (const auto& w : workers) report->worker_steps.push_back(w->steps), report->worker_updates.push_back(w->updates);
  for (size_t i = 0; i < sh.params.size(); ++i) report->tensor_updates.push_back(sh.adam->steps(i));
  report->steps_per_s = double(report->steps - report->start_step) / std::max(1e-9, report->seconds);
  report->peak_rss_kb = PeakRssKb();
  report->curve = curve;
  report->kinds_trained = sh.kinds;
  report->gemm = GemmName(sh.net);
  return Status::Ok();
}

Status Train(const TrainOptions& o, TrainReport* report) {
  if (o.model != "baseline")
    return Status::InvalidArgument("--model: expected baseline (LWMCM, SP, SAVN, GMAN join later), got '" + o.model + "'");
  auto cfg = LoadWorld(o.world);
  if (!cfg.ok()) return cfg.status();
  TrainSettings s = TrainFor(cfg.value());
  TrainOptions opt = o;
  if (opt.steps <= 0) opt.steps = s.steps;
  if (opt.envs > 0) s.envs = opt.envs;
  if (opt.rollout > 0) s.rollout = opt.rollout;
  if (opt.lr > 0) s.lr = opt.lr;
  if (opt.clip > 0) s.clip = opt.clip;
  // Strict zero-shot: only training scenes (which hold no unseen class).
  auto store = ParseObsStore(o.obs);
  if (!store.ok()) return store.status();
  auto world = LoadNavSplit(o.world, 0, true, store.value());
  if (!world.ok()) return world.status();
  return TrainOn(world.value(), s, opt, report);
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
  if (m.model != "baseline")
    return Status::DataError(path + ": model: expected baseline, got '" + m.model + "'");
  Json cj = Json::parse(config.value(), nullptr, false);
  if (cj.is_discarded()) return Status::DataError(path + ": model_config is not JSON");
  auto c = models::BaselineConfigFromJson(cj, path + ":model_config");
  if (!c.ok()) return c.status();
  m.config = c.value();
  m.backbone_fingerprint = bb.value(), m.detector_fingerprint = dt.value(), m.step = step.value();
  pipeline::Rng rng(0);
  Net net(m.config, &rng);
  auto params = models::CollectParams<float>(&net);
  ZSNAV_RETURN_IF_ERROR(models::ReadCheckpoint(h, params, nullptr, nullptr));
  for (auto* p : params) m.params.push_back(p->value);
  return m;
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

}  // namespace zsnav::stages
