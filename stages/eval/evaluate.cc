#include "stages/eval/evaluate.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <set>

#include "data/env/episode_sampler.h"
#include "data/env/offline_env.h"
#include "pipeline/artifact.h"
#include "pipeline/rng.h"
#include "models/nav/registry.h"
#include "models/nn/parallel.h"
#include "stages/nav/agent.h"
#include "stages/nav/nav_world.h"
#include "stages/nav/train_settings.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

using pipeline::Json;

double EpisodeSpl(const EpisodeResult& r) {
  if (!r.success) return 0.0;
  return static_cast<double>(r.lstar) / std::max(r.length, r.lstar);
}

std::vector<MetricRow> Aggregate(const std::vector<std::vector<EpisodeResult>>& results) {
  std::vector<MetricRow> rows;
  const char* kinds[] = {"known", "unknown", "unseen", "all"};
  const char* buckets[] = {"L>=1", "L>=5"};
  for (int k = 0; k < 4; ++k)
    for (int b = 0; b < 2; ++b) {
      MetricRow row;
      row.kind = kinds[k], row.bucket = buckets[b];
      std::vector<double> srs, spls;
      for (const auto& seed : results) {
        double sr = 0, spl = 0;
        int n = 0;
        for (const auto& r : seed) {
          if ((k < 3 && r.kind != k) || (b == 1 && r.lstar < 5)) continue;
          sr += r.success, spl += EpisodeSpl(r), ++n;
        }
        row.episodes = n;
        if (n == 0) continue;
        srs.push_back(100.0 * sr / n);
        spls.push_back(100.0 * spl / n);
      }
      auto mean_std = [](const std::vector<double>& v, double* m, double* s) {
        *m = *s = 0;
        if (v.empty()) return;
        for (double x : v) *m += x;
        *m /= double(v.size());
        if (v.size() < 2) return;
        for (double x : v) *s += (x - *m) * (x - *m);
        *s = std::sqrt(*s / double(v.size() - 1));
      };
      mean_std(srs, &row.sr, &row.sr_std);
      mean_std(spls, &row.spl, &row.spl_std);
      rows.push_back(row);
    }
  return rows;
}

std::vector<EpisodeResult> RunEpisodes(const std::vector<data::NavData>& scenes,
                                       const std::vector<data::Episode>& episodes, models::Agent* agent,
                                       uint64_t seed) {
  data::OfflineEnv env(&scenes);
  std::vector<EpisodeResult> out;
  out.reserve(episodes.size());
  for (size_t i = 0; i < episodes.size(); ++i) {
    const data::Episode& ep = episodes[i];
    env.Reset(ep);
    agent->Reset(pipeline::SplitSeed(seed, "eval", i));
    EpisodeResult r;
    r.kind = ep.kind;
    r.lstar = ep.lstar;
    models::AgentInput in;
    data::StepResult sr;
    r.states.push_back(env.state());
    while (!env.done()) {
      in.step = env.steps();
      in.scene = ep.scene, in.state = env.state(), in.target_class = ep.target_class;
      in.optimal_action = agent->needs_oracle() ? env.OptimalAction() : -1;
      const int a = agent->Act(in);
      sr = env.Step(a);
      r.actions.push_back(int8_t(a)), r.states.push_back(env.state());
    }
    r.length = env.steps();
    r.success = sr.success;
    out.push_back(r);
  }
  return out;
}

std::string MarkdownTable(const std::string& agent, const std::vector<MetricRow>& rows) {
  std::string s = "| agent | kind | bucket | SR (%) | SPL (%) | episodes |\n|---|---|---|---|---|---|\n";
  char buf[256];
  for (const auto& r : rows) {
    std::snprintf(buf, sizeof(buf), "| %s | %s | %s | %.2f ± %.2f | %.2f ± %.2f | %d |\n", agent.c_str(),
                  r.kind.c_str(), r.bucket.c_str(), r.sr, r.sr_std, r.spl, r.spl_std, r.episodes);
    s += buf;
  }
  return s;
}

bool IsLearnedAgent(const std::string& agent) { return models::FindNavNet(agent) != nullptr; }

pipeline::StatusOr<Loaded> LoadForEvaluation(const std::string& dir, const data::WorldConfig& cfg,
                                             const std::string& split, bool perceive, const std::string& obs,
                                             UoiSource uoi) {
  if (!perceive) uoi = UoiSource::kNone;
  auto store = ParseObsStore(obs);
  if (!store.ok()) return store.status();
  Loaded l;
  if (split == "train") {
    auto w = LoadNavSplit(dir, 0, perceive, store.value(), uoi);
    if (!w.ok()) return w.status();
    l.world = w.take();
    data::TrainingEpisodeSampler sampler(&l.world.scenes, {0, 1}, cfg.max_steps_eval,
                                         pipeline::SplitSeed(cfg.seed, "train-eval", 0), data::SamplerRule{2, 0, 0});
    if (!sampler.ok()) return pipeline::Status::DataError(dir + ": no reachable target in the training scenes");
    std::set<int> types;
    for (const auto& d : l.world.scenes) types.insert(d.room_type);
    const size_t per_type = size_t(std::max(cfg.episodes_per_room_type, 50));
    for (size_t i = 0; i < per_type * types.size(); ++i) {
      data::Episode e = sampler.Next();
      if (l.world.scenes[size_t(e.scene)].large) e.max_steps = cfg.max_steps_eval_large;
      l.list.push_back(e);
    }
    return l;
  }
  if (split != "val" && split != "test")
    return pipeline::Status::InvalidArgument("Evaluate(): --split: expected train|val|test, got '" + split + "'");
  WorldPaths paths{dir};
  auto info = pipeline::CheckArtifact(paths.episodes(), "episodes", kEpisodesSchema);
  if (!info.ok()) return info.status();
  auto f = pipeline::H5File::Open(paths.episodes());
  if (!f.ok()) return f.status();
  auto eps = data::ReadEpisodes(f.value());
  if (!eps.ok()) return eps.status();
  l.list = split == "val" ? eps.value().val : eps.value().test;
  std::vector<bool> used(eps.value().scenes.size(), false);
  for (size_t i = 0; i < l.list.size(); ++i) {
    if (l.list[i].scene < 0 || l.list[i].scene >= int(used.size()))
      return pipeline::Status::DataError(paths.episodes() + ":/" + split + "[" + std::to_string(i) +
                                         "]: scene index out of range");
    used[size_t(l.list[i].scene)] = perceive;
  }
  auto w = LoadNavWorld(dir, eps.value().scenes, used, store.value(), uoi);
  if (!w.ok()) return w.status();
  l.world = w.take();
  for (size_t i = 0; i < l.list.size(); ++i) {
    const auto& e = l.list[i];
    const auto& d = l.world.scenes[size_t(e.scene)];
    if (e.start < 0 || e.start >= d.num_states() || d.TargetRow(e.target_class) < 0)
      return pipeline::Status::DataError(paths.episodes() + ":/" + split + "[" + std::to_string(i) +
                                         "]: start state or target not in scene " + d.scene);
  }
  return l;
}

Json ResultJson(const EvalOptions& opt, const data::WorldConfig& cfg, const std::vector<MetricRow>& rows,
               const std::vector<std::vector<EpisodeResult>>& results, const Loaded& l) {
  Json j;
  j["agent"] = opt.agent;
  j["split"] = opt.split;
  j["seeds"] = opt.seeds;
  j["world"] = opt.world;
  j["family"] = cfg.family;
  j["profile"] = cfg.profile;
  if (!opt.checkpoint.empty()) j["checkpoint"] = opt.checkpoint;
  if (opt.uoi_cls != "uoi") j["uoi_cls"] = opt.uoi_cls;
  j["rows"] = Json::array();
  for (const auto& r : rows)
    j["rows"].push_back({{"kind", r.kind},
                         {"bucket", r.bucket},
                         {"sr", r.sr},
                         {"spl", r.spl},
                         {"sr_std", r.sr_std},
                         {"spl_std", r.spl_std},
                         {"episodes", r.episodes}});
  // Every episode's outcome, for intervals over episodes (zsnav table) and
  // SR by scene (zsnav stats): kind, L* and scene per episode, length and
  // success per seed and episode.
  Json ep = {{"kind", Json::array()},
             {"lstar", Json::array()},
             {"scene", Json::array()},
             {"length", Json::array()},
             {"success", Json::array()}};
  if (!results.empty())
    for (size_t i = 0; i < results[0].size(); ++i) {
      ep["kind"].push_back(results[0][i].kind), ep["lstar"].push_back(results[0][i].lstar);
      ep["scene"].push_back(l.world.names[size_t(l.list[i].scene)]);
    }
  for (const auto& seed : results) {
    Json len = Json::array(), ok = Json::array();
    for (const EpisodeResult& e : seed) len.push_back(e.length), ok.push_back(e.success ? 1 : 0);
    ep["length"].push_back(len), ep["success"].push_back(ok);
  }
  j["episode_results"] = ep;
  return j;
}

namespace {

pipeline::StatusOr<std::unique_ptr<models::Agent>> MakeAgent(const EvalOptions& opt, const NavWorld& w) {
  if (IsLearnedAgent(opt.agent)) {
    if (opt.checkpoint.empty())
      return pipeline::Status::InvalidArgument("Evaluate(): --agent " + opt.agent + " needs --checkpoint CKPT");
    auto m = LoadModel(opt.checkpoint);
    if (!m.ok()) return m.status();
    if (m.value().model != opt.agent)
      return pipeline::Status::InvalidArgument("Evaluate(): --agent " + opt.agent + ": " + opt.checkpoint +
                                               " holds a " + m.value().model + " network");
    ZSNAV_RETURN_IF_ERROR(CheckModelFitsWorld(m.value(), opt.checkpoint, w));
    return std::unique_ptr<models::Agent>(new NetAgent(&w, m.value()));
  }
  auto agent = models::MakeSimpleAgent(opt.agent);
  if (!agent)
    return pipeline::Status::InvalidArgument("Evaluate(): --agent: expected random | oracle | " +
                                             models::NavNetNames() + ", got '" + opt.agent + "'");
  return agent;
}

pipeline::StatusOr<std::vector<std::vector<EpisodeResult>>> EvaluateLoaded(const Loaded& l, const EvalOptions& opt) {
  if (opt.seeds < 1) return pipeline::Status::InvalidArgument("Evaluate(): --seeds: expected >= 1");
  auto agent = MakeAgent(opt, l.world);
  if (!agent.ok()) return agent.status();
  return EvaluateAgent(l, agent.value().get(), opt.seeds);
}
}  // namespace

std::vector<std::vector<EpisodeResult>> EvaluateAgent(const Loaded& l, models::Agent* agent, int seeds) {
  std::vector<std::vector<EpisodeResult>> results;
  for (int s = 0; s < seeds; ++s) results.push_back(RunEpisodes(l.world.scenes, l.list, agent, uint64_t(s)));
  return results;
}

pipeline::StatusOr<Json> Evaluate(const EvalOptions& opt, std::string* markdown) {
  auto cfg = LoadWorld(opt.world);
  if (!cfg.ok()) return cfg.status();
  const models::NavNetEntry* entry = models::FindNavNet(opt.agent);
  auto source = ParseUoiCls(opt.uoi_cls);
  if (!source.ok()) return source.status();
  auto l = LoadForEvaluation(opt.world, cfg.value(), opt.split, IsLearnedAgent(opt.agent), opt.obs,
                             entry && entry->needs.uoi ? source.value() : UoiSource::kNone);
  if (!l.ok()) return l.status();
  auto results = EvaluateLoaded(l.value(), opt);
  if (!results.ok()) return results.status();
  const std::vector<MetricRow> rows = Aggregate(results.value());
  Json j = ResultJson(opt, cfg.value(), rows, results.value(), l.value());
  if (!opt.out.empty()) ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(opt.out, j.dump(2) + "\n"));
  if (!opt.trajectories.empty()) {
    Json t = {{"world", opt.world}, {"agent", opt.agent}, {"split", opt.split}, {"episodes", Json::array()}};
    if (!opt.checkpoint.empty()) t["checkpoint"] = opt.checkpoint;
    const Loaded& L = l.value();
    for (size_t i = 0; i < L.list.size(); ++i) {
      const data::Episode& e = L.list[i];
      Json runs = Json::array();
      for (const auto& seed : results.value())
        runs.push_back({{"states", seed[i].states}, {"actions", seed[i].actions}, {"success", seed[i].success}});
      t["episodes"].push_back({{"index", i},
                               {"scene", L.world.names[size_t(e.scene)]},
                               {"target_class", e.target_class},
                               {"kind", kKindNames[e.kind]},
                               {"start", e.start},
                               {"lstar", e.lstar},
                               {"seeds", runs}});
    }
    ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(opt.trajectories, t.dump() + "\n"));
  }
  if (markdown) *markdown = MarkdownTable(opt.agent, rows);
  return j;
}

pipeline::StatusOr<Json> SelectCheckpoint(const std::string& world, const std::string& ckpt, std::string* markdown,
                                          const std::string& obs, int threads) {
  auto cfg = LoadWorld(world);
  if (!cfg.ok()) return cfg.status();
  const std::vector<std::string> snaps = ListSnapshots(ckpt);
  if (snaps.empty())
    return pipeline::Status::NotFound(ckpt + ": no snapshots in " + ckpt +
                                      ".snapshots/. Hint: zsnav train --out " + ckpt + " writes them.");
  auto first = LoadModel(snaps.front());
  if (!first.ok()) return first.status();
  // Strict zero-shot: only val episodes of the kinds the run trained on
  // rank its snapshots; unseen targets never choose a checkpoint.
  const std::vector<int> kinds = KindsOf(first.value().targets);
  auto l = LoadForEvaluation(world, cfg.value(), "val", true, obs,
                             first.value().net->needs().uoi ? UoiSource::kUoi : UoiSource::kNone);
  if (!l.ok()) return l.status();
  std::vector<data::Episode>& list = l.value().list;
  list.erase(std::remove_if(list.begin(), list.end(),
                            [&](const data::Episode& e) {
                              return std::find(kinds.begin(), kinds.end(), e.kind) == kinds.end();
                            }),
             list.end());
  if (list.empty())
    return pipeline::Status::DataError(world + ": no val episodes of the kinds " + first.value().targets);
  Json j;
  j["world"] = world, j["checkpoints"] = Json::array(), j["ranked_by_kinds"] = Json::array();
  for (int k : kinds) j["ranked_by_kinds"].push_back(kKindNames[k]);
  std::string md = "| checkpoint | step | val SR (%) | val SPL (%) |\n|---|---|---|---|\n";
  double best_sr = -1, best_spl = -1;
  std::string best;
  char line[512];
  // Snapshots are independent: `threads` of them at a time, each with its own
  // agent over the shared read-only world; ranked below in the snapshots' order.
  // Lane t takes snapshots t, t + T, ...: early snapshots fail more episodes,
  // which run to the step limit, so contiguous chunks would not balance.
  using Results = pipeline::StatusOr<std::vector<std::vector<EpisodeResult>>>;
  std::vector<std::optional<Results>> evaluated(snaps.size());
  const long T = std::max(1L, std::min<long>(threads, long(snaps.size())));
  models::ParallelChunks(T, int(T), [&](int t, long, long) {
    for (size_t i = size_t(t); i < snaps.size(); i += size_t(T)) {
      EvalOptions o;
      o.world = world, o.agent = first.value().model, o.split = "val", o.seeds = 1, o.checkpoint = snaps[i];
      evaluated[i].emplace(EvaluateLoaded(l.value(), o));
    }
  });
  for (size_t i = 0; i < snaps.size(); ++i) {
    const std::string& path = snaps[i];
    const Results& results = *evaluated[i];
    if (!results.ok()) return results.status();
    const std::vector<MetricRow> rows = Aggregate(results.value());
    const MetricRow* all = nullptr;
    for (const auto& r : rows)
      if (r.kind == "all" && r.bucket == "L>=1") all = &r;
    if (!all) return pipeline::Status::DataError(world + ": no val episodes");
    auto m = LoadModel(path);
    if (!m.ok()) return m.status();
    j["checkpoints"].push_back({{"path", path}, {"step", m.value().step}, {"sr", all->sr}, {"spl", all->spl}});
    std::snprintf(line, sizeof(line), "| %s | %lld | %.2f | %.2f |\n", path.c_str(), (long long)m.value().step,
                  all->sr, all->spl);
    md += line;
    // The SAVN protocol: the best on val (SR, then SPL; the earliest on ties).
    if (all->sr > best_sr || (all->sr == best_sr && all->spl > best_spl))
      best_sr = all->sr, best_spl = all->spl, best = path;
  }
  // A copy of the choice beside the run, for `evaluate --checkpoint CKPT.best.h5`.
  const std::string best_copy = BestPath(ckpt), partial = best_copy + ".partial";
  std::error_code ec;
  std::filesystem::copy_file(best, partial, std::filesystem::copy_options::overwrite_existing, ec);
  if (ec || std::rename(partial.c_str(), best_copy.c_str()) != 0)
    return pipeline::Status::IoError("cannot copy " + best + " to " + best_copy + ": " + ec.message());
  j["best"] = best, j["best_copy"] = best_copy, j["best_sr"] = best_sr, j["best_spl"] = best_spl;
  std::snprintf(line, sizeof(line), "\nbest: %s (val SR %.2f, SPL %.2f over %zu %s episodes), copied to %s\n",
                best.c_str(), best_sr, best_spl, list.size(), first.value().targets.c_str(), best_copy.c_str());
  md += line;
  if (markdown) *markdown = md;
  return j;
}

}  // namespace zsnav::stages
