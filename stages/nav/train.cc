#include "stages/nav/train.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <thread>

#include "models/nav/registry.h"
#include "pipeline/artifact.h"
#include "pipeline/ranks.h"
#include "pipeline/settings_check.h"
#include "stages/nav/hogwild.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

using models::Mat;
using pipeline::Json;
using pipeline::Status;
using F = Mat<float>;

int64_t PeakRssKb() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::atoll(line.c_str() + 6);
  return 0;
}

// Averages the shared parameters over the ranks (local SGD; each rank keeps
// its own Adam moments) and sets the run's exact steps and episodes from
// every rank's; returns how many ranks are done. Workers are parked.
int SyncRanks(Shared* sh, const std::vector<std::unique_ptr<Worker>>& workers, bool done) {
  for (auto* p : sh->params) {
    pipeline::SumAll(p->value.data(), size_t(p->value.size()));
    p->value *= 1.0f / float(sh->ranks);
  }
  int64_t local = 0;
  for (const auto& w : workers) local += w->steps;
  int64_t c[3] = {local, sh->local_episodes, done ? 1 : 0};
  pipeline::SumAll(c, 3);
  sh->steps = sh->start_step + c[0], sh->episodes = sh->start_episodes + c[1];
  return int(c[2]);
}

pipeline::StatusOr<TrainSettings> ResolveTrainSettings(const data::WorldConfig& cfg, const TrainOptions& opt) {
  auto s = TrainSettings::ForProfile(cfg.profile, opt.model, cfg.family);
  if (!s.ok()) return s.status();
  TrainSettings t = s.value();
  ZSNAV_RETURN_IF_ERROR(pipeline::MergeJsonFile(&t, opt.config));
  if (opt.steps) t.steps = *opt.steps;
  if (opt.envs) t.envs = *opt.envs;
  if (opt.rollout) t.rollout = *opt.rollout;
  if (opt.lr) t.lr = *opt.lr;
  if (opt.clip) t.clip = *opt.clip;
  if (opt.targets) t.targets = *opt.targets;
  if (opt.gemm) t.gemm = *opt.gemm;
  std::string err;
  if (!t.Validate(&err)) return Status::InvalidArgument("train settings: " + err);
  return t;
}

Status TrainOn(const NavWorld& world, const TrainSettings& s, const TrainOptions& opt, TrainReport* report) {
  if (world.scenes.empty()) return Status::InvalidArgument("Train(): no training scene");
  if (opt.workers < 1) return Status::InvalidArgument("--workers: expected >= 1, got " + std::to_string(opt.workers));
  std::string err;
  if (!s.Validate(&err)) return Status::InvalidArgument("train settings: " + err);
  const std::vector<int> kinds = s.kinds();
  for (size_t i = 0; i < opt.episodes.size(); ++i) {
    const data::Episode& e = opt.episodes[i];
    if (e.scene < 0 || e.scene >= int(world.scenes.size()) ||
        world.scenes[size_t(e.scene)].TargetRow(e.target_class) < 0 ||
        std::find(kinds.begin(), kinds.end(), e.kind) == kinds.end())
      return Status::InvalidArgument("Train(): episode " + std::to_string(i) +
                                     ": scene, target or kind not allowed in training");
  }
  const models::NavNetEntry* entry = models::FindNavNet(s.model);
  const int rank = pipeline::Rank(), ranks = pipeline::RankCount();
  // A run of other perception is refused or moved aside (then not resumed);
  // rank 0 moves it, the others wait for that before they look.
  if (rank == 0 && !opt.out.empty() && pipeline::FileExists(opt.out))
    ZSNAV_RETURN_IF_ERROR(CheckRunPerception(opt.out, world, opt.restart_stale, opt.quiet));
  int64_t barrier = 0;
  pipeline::SumAll(&barrier, 1);
  const bool resume = !opt.out.empty() && pipeline::FileExists(opt.out);
  Shared sh;
  sh.world = &world;
  sh.s = s;
  sh.opt = &opt;
  pipeline::Rng init(pipeline::SplitSeed(opt.seed, s.model + "-init", 0));
  auto net = MakeNavNet(*entry, s.net, world, &init, "train settings: net");
  if (!net.ok()) return net.status();
  sh.net = std::move(net.value());
  ZSNAV_RETURN_IF_ERROR(sh.net->SetGemm(s.gemm));
  if (entry->pretrain && !resume) {  // a resumed run reads what it pretrained from its checkpoint
    const double t0 = NowSeconds();
    std::string log;
    ZSNAV_RETURN_IF_ERROR(entry->pretrain(sh.net.get(), KnownClassFrames(world),
                                          pipeline::SplitSeed(opt.seed, s.model + "-pretrain", 0), &log));
    if (!opt.quiet) std::fprintf(stderr, "[train] %s (%.1f s)\n", log.c_str(), NowSeconds() - t0);
  }
  auto shaping = data::MakeRewardShaping(s.reward, world.AllAttributes(), kinds);
  if (!shaping.ok()) return shaping.status();
  sh.shaping = data::WithStepTerms(std::move(shaping.value()), float(s.collision_penalty),
                                   float(s.new_place_bonus));
  sh.params = models::NavParams(sh.net.get());
  models::AdamOptions ao;
  ao.lr = s.lr;
  sh.adam = std::make_unique<models::SharedAdam<float>>(sh.params, ao);
  const int limit = s.max_steps > 0 ? s.max_steps : world.max_steps_train;
  if (sh.shaping && sh.shaping->UsesPlaces()) {
    sh.places_width = limit + 1;
    for (const data::Episode& e : opt.episodes) sh.places_width = std::max(sh.places_width, e.max_steps + 1);
  }
  data::SamplerRule rule;
  rule.max_lstar = s.starts == "within_limit" ? limit : 0;
  rule.scenes_per_type = s.scenes_per_room_type;
  // A worker's action and episode draws. Rank 0's draw as a run alone
  // does; rank r's from its own ids, and after a resume (`resumed_at`) from
  // fresh ones, since only rank 0's draws are in the checkpoint.
  const auto seed_draws = [&](Worker* w, int64_t resumed_at) {
    uint64_t root = opt.seed;
    if (resumed_at > 0) root = pipeline::SplitSeed(root, "train-resumed-rank", uint64_t(resumed_at));
    const uint64_t wid = uint64_t(w->id) | (uint64_t(rank) << 32);
    w->rng = pipeline::Rng(pipeline::SplitSeed(root, "train-actions", wid));
    if (opt.episodes.empty())
      w->sampler = std::make_unique<data::TrainingEpisodeSampler>(
          &world.scenes, kinds, limit, pipeline::SplitSeed(root, "train-episodes", wid), rule);
  };
  std::vector<std::unique_ptr<Worker>> workers;
  for (int k = 0; k < opt.workers; ++k) {
    auto w = std::make_unique<Worker>();
    w->id = k;
    w->net = sh.net->Clone();
    w->params = models::NavParams(w->net.get());
    for (int n = 0; n < s.envs; ++n) {
      w->envs.emplace_back(&world.scenes);
      w->envs.back().SetShaping(sh.shaping.get());
    }
    w->reader = std::make_unique<NavReader>(&world);
    w->prev.assign(size_t(s.envs), -1);
    w->returns.assign(size_t(s.envs), 0.0f);
    w->state = w->net->NewState(s.envs);
    w->rollout = w->net->NewRollout(), w->boot = w->net->NewRollout();
    seed_draws(w.get(), 0);
    if (w->sampler) {
      if (!w->sampler->ok())
        return Status::DataError(world.dir + ": no training scene has a reachable target of kinds '" + s.targets + "'");
    }
    workers.push_back(std::move(w));
  }
  const Json run = RunJson(sh, opt.workers);
  std::vector<CurveRow> curve;
  report->start_step = 0;
  sh.ranks = ranks, sh.rank = rank;
  if (resume) {
    // Every rank resumes the parameters and Adam; rank 0 also its workers
    // (a run saved by R ranks resumes with any number).
    ZSNAV_RETURN_IF_ERROR(ResumeRun(opt.out, &sh, &workers, run, /*workers_too=*/rank == 0));
    if (rank > 0)
      for (auto& w : workers) seed_draws(w.get(), sh.steps.load());
    report->start_step = sh.steps.load();
    auto rows = ReadCurves(CurvesCsv(opt.out));
    if (rows.ok())
      for (const auto& r : rows.value())
        if (r.step <= report->start_step) curve.push_back(r);
    if (!opt.quiet)
      std::fprintf(stderr, "[train] resuming %s at step %lld\n", opt.out.c_str(), (long long)report->start_step);
  }
  sh.log_every = std::max<int64_t>(1, opt.log_every.value_or(s.log_every()));
  sh.ckpt_every = std::max<int64_t>(1, opt.checkpoint_every.value_or(s.checkpoint_every()));
  sh.checkpoints = !opt.out.empty() && rank == 0;  // rank 0 writes every file
  sh.start_episodes = sh.episodes.load();
  sh.sync_every = s.sync_every > 0 ? s.sync_every : 8 * int64_t(s.rollout) * s.envs * opt.workers * ranks;
  sh.next_sync = (sh.steps.load() / sh.sync_every + 1) * sh.sync_every;
  sh.t0 = NowSeconds();
  sh.prior_seconds = curve.empty() ? 0.0 : curve.back().seconds;
  sh.start_step = report->start_step;
  sh.curve = std::move(curve);
  sh.next_log = (sh.steps.load() / sh.log_every + 1) * sh.log_every;
  sh.next_ckpt = (sh.steps.load() / sh.ckpt_every + 1) * sh.ckpt_every;
  Eigen::setNbThreads(1);
  std::vector<std::thread> threads;
  for (auto& w : workers) threads.emplace_back(RunWorker, &sh, w.get());
  Status st;
  auto curve_now = [&] {
    std::lock_guard<std::mutex> g(sh.stats_mu);
    return sh.curve;
  };
  // Checkpoints, when a worker asks for one and every worker is parked.
  while (true) {
    std::unique_lock<std::mutex> l(sh.pause_mu);
    const auto all_parked = [&] { return sh.pause_requested && sh.parked + sh.finished == opt.workers; };
    sh.pause_cv.wait(l, [&] { return sh.finished == opt.workers || all_parked(); });
    if (!all_parked()) break;  // every worker finished
    l.unlock();
    if (ranks > 1) {
      if (!sh.error.ok()) pipeline::AbortAll(sh.error.ToString());  // the other ranks would wait forever
      SyncRanks(&sh, workers, false);
    }
    if (sh.checkpoints && sh.steps.load() >= sh.next_ckpt) {
      st = SaveRun(&sh, workers, run);
      if (st.ok()) st = WriteCurves(CurvesCsv(opt.out), CurvesPng(opt.out), curve_now());
      if (!st.ok()) sh.stop = true;
    }
    l.lock();
    sh.next_ckpt = (sh.steps.load() / sh.ckpt_every + 1) * sh.ckpt_every;
    sh.next_sync = (sh.steps.load() / sh.sync_every + 1) * sh.sync_every;
    sh.pause_requested = false;
    l.unlock();
    sh.pause_cv.notify_all();
  }
  for (auto& t : threads) t.join();
  if (ranks > 1) {
    if (!sh.error.ok() || !st.ok()) pipeline::AbortAll((sh.error.ok() ? st : sh.error).ToString());
    // A rank done keeps matching the others' syncs until every rank is.
    while (SyncRanks(&sh, workers, true) < ranks) {
    }
  }
  if (!sh.error.ok()) return sh.error;
  if (!st.ok()) return st;
  if (sh.steps.load() > report->start_step) CutCurveRow(&sh, sh.steps.load());
  if (sh.checkpoints) {
    ZSNAV_RETURN_IF_ERROR(SaveRun(&sh, workers, run));
    ZSNAV_RETURN_IF_ERROR(WriteCurves(CurvesCsv(opt.out), CurvesPng(opt.out), sh.curve));
  }
  report->seconds = NowSeconds() - sh.t0;
  report->steps = sh.steps.load();
  report->episodes = sh.episodes.load();
  report->updates = sh.updates.load();
  report->worker_steps.clear(), report->worker_updates.clear(), report->tensor_updates.clear();
  for (const auto& w : workers) report->worker_steps.push_back(w->steps), report->worker_updates.push_back(w->updates);
  for (size_t i = 0; i < sh.params.size(); ++i) report->tensor_updates.push_back(sh.adam->steps(i));
  report->steps_per_s = double(report->steps - report->start_step) / std::max(1e-9, report->seconds);
  report->peak_rss_kb = PeakRssKb();
  report->curve = sh.curve;
  report->kinds_trained = sh.kinds;
  report->lengths = sh.lengths;
  report->gemm = sh.net->gemm();
  return Status::Ok();
}

Status Train(const TrainOptions& opt, TrainReport* report) {
  auto cfg = LoadWorld(opt.world);
  if (!cfg.ok()) return cfg.status();
  auto s = ResolveTrainSettings(cfg.value(), opt);
  if (!s.ok()) return s.status();
  // Strict zero-shot: only training scenes (which hold no unseen class).
  auto store = ParseObsStore(opt.obs);
  if (!store.ok()) return store.status();
  const models::NavNetEntry* entry = models::FindNavNet(s.value().model);
  auto world = LoadNavSplit(opt.world, 0, true, store.value(),
                            entry && entry->needs.uoi ? UoiSource::kUoi : UoiSource::kNone);
  if (!world.ok()) return world.status();
  return TrainOn(world.value(), s.value(), opt, report);
}

}  // namespace zsnav::stages
