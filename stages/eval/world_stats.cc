#include "stages/eval/world_stats.h"

#include <algorithm>
#include <cstdio>
#include <map>
#include <set>

#include "data/env/episode_sampler.h"
#include "data/store/nav_data.h"
#include "data/world/scene.h"
#include "pipeline/h5.h"
#include "pipeline/rng.h"
#include "stages/nav/train_settings.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

using pipeline::Json;
using pipeline::Status;

namespace {

constexpr const char* kSplitNames[] = {"train", "val", "test"};

struct SceneStats {
  std::string name;
  int split = 0, rooms = 0, doors = 0, instances = 0, targets[3] = {0, 0, 0};
  double floor_m2 = 0, reachable_m2 = 0;
};

double Quantile(std::vector<int> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, size_t(q * double(v.size())))];
}

Json LstarJson(const std::vector<int>& lstar, int limit) {
  int over = 0;
  for (int l : lstar) over += l > limit;
  return {{"episodes", lstar.size()},
          {"lstar_median", Quantile(lstar, 0.5)},
          {"lstar_p90", Quantile(lstar, 0.9)},
          {"over_limit_pct", lstar.empty() ? 0.0 : 100.0 * over / double(lstar.size())}};
}

pipeline::StatusOr<SceneStats> ReadSceneStats(const WorldPaths& paths, const data::SceneSpec& spec,
                                              data::NavData* nav) {
  SceneStats s;
  s.name = spec.name, s.split = spec.split;
  auto sf = pipeline::H5File::Open(paths.scene(spec.name));
  if (!sf.ok()) return sf.status();
  auto scene = data::ReadScene(sf.value(), "/scene", data::Catalog::Embedded());
  if (!scene.ok()) return scene.status();
  s.rooms = int(scene.value().rooms.size());
  for (const auto& w : scene.value().walls) s.doors += w.kind == 1;
  for (const auto& r : scene.value().rooms) s.floor_m2 += double(r.rect.x1 - r.rect.x0) * double(r.rect.z1 - r.rect.z0);
  s.instances = int(scene.value().instances.size());
  auto gf = pipeline::H5File::Open(paths.graph(spec.name));
  if (!gf.ok()) return gf.status();
  auto d = data::ReadNavData(gf.value());
  if (!d.ok()) return d.status();
  *nav = d.take();
  std::set<std::pair<int, int>> cells;
  for (int i = 0; i < nav->num_states(); ++i)
    cells.insert({nav->states[size_t(4 * i)], nav->states[size_t(4 * i + 1)]});
  s.reachable_m2 = double(cells.size()) * nav->grid[4] * nav->grid[4];
  for (int t = 0; t < nav->num_targets(); ++t) {
    const int kind = nav->targets[size_t(2 * t + 1)];
    if (kind >= 0 && kind < 3) ++s.targets[kind];
  }
  return s;
}

struct Summary {
  double mean = 0, lo = 0, hi = 0;
};
Summary Summarise(const std::vector<double>& v) {
  Summary s;
  if (v.empty()) return s;
  s.lo = *std::min_element(v.begin(), v.end()), s.hi = *std::max_element(v.begin(), v.end());
  for (double x : v) s.mean += x / double(v.size());
  return s;
}

std::string Cell(const Summary& s) {
  char b[96];
  std::snprintf(b, sizeof b, "%.1f (%.1f–%.1f)", s.mean, s.lo, s.hi);
  return b;
}

// SR (mean over seeds) of the episodes `keep` selects; -1 when none.
template <class Keep>
std::pair<double, int> SrOf(const Json& ep, Keep keep) {
  const Json& success = ep.at("success");
  double sum = 0;
  int n = 0;
  for (size_t i = 0; i < ep.at("kind").size(); ++i) {
    if (!keep(i)) continue;
    ++n;
    for (const auto& seed : success) sum += seed.at(i).get<double>() / double(success.size());
  }
  return {n ? 100.0 * sum / n : -1.0, n};
}

}  // namespace

pipeline::StatusOr<Json> WorldStats(const StatsOptions& opt, std::string* markdown) {
  auto cfg = LoadWorld(opt.world);
  if (!cfg.ok()) return cfg.status();
  const WorldPaths paths{opt.world};
  const int limit = opt.max_steps > 0 ? opt.max_steps : cfg.value().max_steps_train;
  std::vector<SceneStats> scenes;
  std::vector<data::NavData> train;
  for (const auto& spec : data::ListScenes(cfg.value())) {
    data::NavData nav;
    auto s = ReadSceneStats(paths, spec, &nav);
    if (!s.ok()) return s.status();
    scenes.push_back(s.value());
    if (spec.split == 0) train.push_back(std::move(nav));
  }
  auto ef = pipeline::H5File::Open(paths.episodes());
  if (!ef.ok()) return ef.status();
  auto eps = data::ReadEpisodes(ef.value());
  if (!eps.ok()) return eps.status();

  Json out = {{"world", opt.world}, {"max_steps_train", limit}, {"splits", Json::array()}};
  std::string md = "## Splits (mean, min–max over scenes)\n\n| split | scenes | rooms | door-frame walls | floor m² | reachable m² | "
                   "instances | instances per m² | targets known / unknown / unseen | episodes L* median / p90 | "
                   "L* > " + std::to_string(limit) + " |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
  for (int sp = 0; sp < 3; ++sp) {
    std::vector<double> rooms, doors, floor, reach, inst, dens, tk[3];
    for (const auto& s : scenes) {
      if (s.split != sp) continue;
      rooms.push_back(s.rooms), doors.push_back(s.doors), floor.push_back(s.floor_m2);
      reach.push_back(s.reachable_m2), inst.push_back(s.instances);
      dens.push_back(s.floor_m2 > 0 ? s.instances / s.floor_m2 : 0);
      for (int k = 0; k < 3; ++k) tk[k].push_back(s.targets[k]);
    }
    std::vector<int> lstar;
    if (sp > 0)
      for (const auto& e : sp == 1 ? eps.value().val : eps.value().test) lstar.push_back(e.lstar);
    const Json ls = LstarJson(lstar, limit);
    Json j = {{"split", kSplitNames[sp]},
              {"scenes", rooms.size()},
              {"rooms", Summarise(rooms).mean},
              {"door_frame_walls", Summarise(doors).mean},
              {"floor_m2", Summarise(floor).mean},
              {"reachable_m2", Summarise(reach).mean},
              {"instances", Summarise(inst).mean},
              {"instances_per_m2", Summarise(dens).mean},
              {"targets", {Summarise(tk[0]).mean, Summarise(tk[1]).mean, Summarise(tk[2]).mean}}};
    if (sp > 0) j["episodes"] = ls;
    out["splits"].push_back(j);
    char t[128];
    std::snprintf(t, sizeof t, "%.1f / %.1f / %.1f", Summarise(tk[0]).mean, Summarise(tk[1]).mean,
                  Summarise(tk[2]).mean);
    char e[96] = "(drawn while training: below)", o[32] = "";
    if (sp > 0) {
      std::snprintf(e, sizeof e, "%.0f / %.0f (%zu)", ls["lstar_median"].get<double>(), ls["lstar_p90"].get<double>(),
                    lstar.size());
      std::snprintf(o, sizeof o, "%.1f%%", ls["over_limit_pct"].get<double>());
    }
    char dn[32];
    std::snprintf(dn, sizeof dn, "%.3f", Summarise(dens).mean);
    md += std::string("| ") + kSplitNames[sp] + " | " + std::to_string(rooms.size()) + " | " + Cell(Summarise(rooms)) +
          " | " + Cell(Summarise(doors)) + " | " + Cell(Summarise(floor)) + " | " + Cell(Summarise(reach)) + " | " +
          Cell(Summarise(inst)) + " | " + dn + " | " + t + " | " + e + " | " + o + " |\n";
  }

  // The training episodes of known targets each start rule draws.
  md += "\n## Training episodes of known targets, " + std::to_string(opt.draws) + " draws per rule (step limit " +
        std::to_string(limit) + ")\n\n| starts | L* median | L* p90 | L* > limit |\n| --- | --- | --- | --- |\n";
  out["training_starts"] = Json::object();
  for (const char* rule_name : {"reachable", "within_limit"}) {
    data::SamplerRule rule;
    rule.max_lstar = std::string(rule_name) == "within_limit" ? limit : 0;
    data::TrainingEpisodeSampler sampler(&train, {0}, limit, pipeline::SplitSeed(cfg.value().seed, "stats", 0), rule);
    if (!sampler.ok()) return Status::DataError(opt.world + ": no training scene has a reachable known target");
    std::vector<int> lstar;
    for (int i = 0; i < opt.draws; ++i) lstar.push_back(sampler.Next().lstar);
    const Json ls = LstarJson(lstar, limit);
    out["training_starts"][rule_name] = ls;
    char row[160];
    std::snprintf(row, sizeof row, "| %s | %.0f | %.0f | %.1f%% |\n", rule_name, ls["lstar_median"].get<double>(),
                  ls["lstar_p90"].get<double>(), ls["over_limit_pct"].get<double>());
    md += row;
  }

  // Evaluations: SR by L* bucket and by scene.
  std::map<std::string, const SceneStats*> by_name;
  for (const auto& s : scenes) by_name[s.name] = &s;
  out["evals"] = Json::array();
  for (const auto& path : opt.evals) {
    auto ej = pipeline::ReadJsonFile(path);
    if (!ej.ok()) return ej.status();
    const Json& j = ej.value();
    if (!j.contains("episode_results") || !j["episode_results"].contains("scene"))
      return Status::DataError(path + ": episode_results.scene: expected each episode's scene (an evaluation by "
                               "this zsnav; rerun zsnav evaluate), found none");
    const Json& ep = j["episode_results"];
    if (j.value("world", "") != opt.world)
      std::fprintf(stderr, "[stats] %s: evaluated on %s, not %s\n", path.c_str(), j.value("world", "?").c_str(),
                   opt.world.c_str());
    Json e = {{"file", path}, {"agent", j.value("agent", "")}, {"split", j.value("split", "")}};
    md += "\n## " + path + " (" + e["agent"].get<std::string>() + ", " + e["split"].get<std::string>() +
          ")\n\n| L* | episodes | SR |\n| --- | --- | --- |\n";
    const int edges[] = {1, 6, 11, 16, 21, 1 << 30};
    e["by_lstar"] = Json::array();
    for (int b = 0; b + 1 < 6; ++b) {
      auto [sr, n] = SrOf(ep, [&](size_t i) {
        const int l = ep["lstar"][i].get<int>();
        return l >= edges[b] && l < edges[b + 1];
      });
      if (n == 0) continue;
      const std::string label = b == 4 ? "21+" : std::to_string(edges[b]) + "–" + std::to_string(edges[b + 1] - 1);
      e["by_lstar"].push_back({{"lstar", label}, {"episodes", n}, {"sr", sr}});
      char row[96];
      std::snprintf(row, sizeof row, "| %s | %d | %.1f |\n", label.c_str(), n, sr);
      md += row;
    }
    md += "\n| scene | rooms | reachable m² | episodes | SR | SR known |\n| --- | --- | --- | --- | --- | --- |\n";
    std::set<std::string> names;
    for (const auto& n : ep["scene"]) names.insert(n.get<std::string>());
    e["by_scene"] = Json::array();
    for (const auto& name : names) {
      auto [sr, n] = SrOf(ep, [&](size_t i) { return ep["scene"][i] == name; });
      auto [srk, nk] = SrOf(ep, [&](size_t i) { return ep["scene"][i] == name && ep["kind"][i] == 0; });
      const SceneStats* s = by_name.count(name) ? by_name[name] : nullptr;
      e["by_scene"].push_back({{"scene", name},
                               {"rooms", s ? s->rooms : 0},
                               {"reachable_m2", s ? s->reachable_m2 : 0.0},
                               {"episodes", n},
                               {"sr", sr},
                               {"sr_known", srk}});
      char row[200];
      std::snprintf(row, sizeof row, "| %s | %d | %.1f | %d | %.1f | %.1f (%d) |\n", name.c_str(), s ? s->rooms : 0,
                    s ? s->reachable_m2 : 0.0, n, sr, srk, nk);
      md += row;
    }
    out["evals"].push_back(e);
  }
  if (markdown) *markdown = md;
  return out;
}

}  // namespace zsnav::stages
