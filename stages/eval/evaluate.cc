#include "stages/eval/evaluate.h"

#include <cmath>
#include <cstdio>

#include "data/env/offline_env.h"
#include "pipeline/artifact.h"
#include "pipeline/rng.h"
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
    while (!env.done()) {
      in.step = env.steps();
      in.optimal_action = agent->needs_oracle() ? env.OptimalAction() : -1;
      sr = env.Step(agent->Act(in));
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

pipeline::StatusOr<Json> Evaluate(const EvalOptions& opt, std::string* markdown) {
  auto cfg = LoadWorld(opt.world);
  if (!cfg.ok()) return cfg.status();
  if (opt.split != "val" && opt.split != "test")
    return pipeline::Status::InvalidArgument("Evaluate(): --split: expected val|test (fixed episode lists), got '" +
                                             opt.split + "'");
  if (opt.seeds < 1) return pipeline::Status::InvalidArgument("Evaluate(): --seeds: expected >= 1");
  auto agent = models::MakeSimpleAgent(opt.agent);
  if (!agent)
    return pipeline::Status::InvalidArgument("Evaluate(): --agent: expected random|oracle, got '" + opt.agent +
                                             "' (learned agents join with --checkpoint in later versions)");
  WorldPaths paths{opt.world};
  auto info = pipeline::CheckArtifact(paths.episodes(), "episodes", kEpisodesSchema);
  if (!info.ok()) return info.status();
  auto f = pipeline::H5File::Open(paths.episodes());
  if (!f.ok()) return f.status();
  auto eps = data::ReadEpisodes(f.value());
  if (!eps.ok()) return eps.status();
  std::vector<data::NavData> scenes;
  for (const auto& name : eps.value().scenes) {
    auto gi = pipeline::CheckArtifact(paths.graph(name), "graph", kGraphSchema);
    if (!gi.ok()) return gi.status();
    auto gf = pipeline::H5File::Open(paths.graph(name));
    if (!gf.ok()) return gf.status();
    auto d = data::ReadNavData(gf.value());
    if (!d.ok()) return d.status();
    scenes.push_back(d.take());
  }
  const auto& list = opt.split == "val" ? eps.value().val : eps.value().test;
  for (size_t i = 0; i < list.size(); ++i) {
    const auto& e = list[i];
    const auto& d = scenes[size_t(e.scene)];
    if (e.start < 0 || e.start >= d.num_states() || d.TargetRow(e.target_class) < 0)
      return pipeline::Status::DataError(paths.episodes() + ":/" + opt.split + "[" + std::to_string(i) +
                                         "]: start state or target not in scene " + d.scene);
  }
  std::vector<std::vector<EpisodeResult>> results;
  for (int s = 0; s < opt.seeds; ++s) results.push_back(RunEpisodes(scenes, list, agent.get(), uint64_t(s)));
  std::vector<MetricRow> rows = Aggregate(results);
  Json j;
  j["agent"] = opt.agent;
  j["split"] = opt.split;
  j["seeds"] = opt.seeds;
  j["world"] = opt.world;
  j["family"] = cfg.value().family;
  j["profile"] = cfg.value().profile;
  j["rows"] = Json::array();
  for (const auto& r : rows)
    j["rows"].push_back({{"kind", r.kind},
                         {"bucket", r.bucket},
                         {"sr", r.sr},
                         {"spl", r.spl},
                         {"sr_std", r.sr_std},
                         {"spl_std", r.spl_std},
                         {"episodes", r.episodes}});
  if (!opt.out.empty()) ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(opt.out, j.dump(2) + "\n"));
  if (markdown) *markdown = MarkdownTable(opt.agent, rows);
  return j;
}

}  // namespace zsnav::stages
