#include <map>

#include "data/store/nav_data.h"
#include "pipeline/artifact.h"
#include "pipeline/log.h"
#include "pipeline/rng.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

namespace {

struct Candidate {
  int scene;   // index into the episode set's scenes
  int target;  // class
  int kind;
  int row;  // target row in the scene's NavData
};

}  // namespace

// Fixed val and test lists. Per room type (thor) or per split (robothor,
// 4x the per-type count), target kinds take turns (known, unknown, unseen)
// so that every kind is measured; then a scene of that kind, a target of
// it, and a start state (horizon 0, any heading) from which the target is
// reachable and not already visible (L* >= 2).
Status RunEpisodesStage(const std::string& dir, const data::WorldConfig& cfg, const StageOptions& opt, bool* skipped) {
  WorldPaths paths{dir};
  pipeline::Provenance p;
  p.stage = "episodes";
  p.schema_version = kEpisodesSchema;
  p.config_json = EpisodesConfigJson(cfg);
  std::vector<data::SceneSpec> specs;
  for (const auto& s : data::ListScenes(cfg))
    if (s.split > 0) specs.push_back(s);
  for (const auto& s : specs) {
    auto info = pipeline::CheckArtifact(paths.graph(s.name), "graph", kGraphSchema);
    if (!info.ok()) return info.status();
    p.inputs[s.name] = info.value().fingerprint;
  }
  *skipped = !opt.force && pipeline::IsUpToDate(paths.episodes(), p);
  if (*skipped) return Status::Ok();

  data::EpisodeSet set;
  std::vector<data::NavData> nav;
  for (const auto& s : specs) {
    auto f = pipeline::H5File::Open(paths.graph(s.name));
    if (!f.ok()) return f.status();
    auto d = data::ReadNavData(f.value());
    if (!d.ok()) return d.status();
    set.scenes.push_back(s.name);
    nav.push_back(d.take());
  }
  const bool thor = cfg.family == "thor";
  for (int split = 1; split <= 2; ++split) {
    auto& out = split == 1 ? set.val : set.test;
    const int groups = thor ? 4 : 1;
    for (int gi = 0; gi < groups; ++gi) {
      const int room_type = thor ? gi : -1;
      std::vector<Candidate> by_kind[3];
      for (size_t si = 0; si < nav.size(); ++si) {
        const data::NavData& d = nav[si];
        if (d.split != split || (thor && d.room_type != room_type)) continue;
        for (int t = 0; t < d.num_targets(); ++t) {
          const int32_t* dist = &d.dist[size_t(t) * size_t(d.num_states())];
          bool reachable = false;
          for (int s = 0; s < d.num_states() && !reachable; ++s) reachable = dist[s] >= 1 && d.Horizon(s) == 0;
          if (reachable)
            by_kind[d.targets[size_t(2 * t + 1)]].push_back(
                {int(si), d.targets[size_t(2 * t)], d.targets[size_t(2 * t + 1)], t});
        }
      }
      std::vector<int> kinds;
      for (int k = 0; k < 3; ++k)
        if (!by_kind[k].empty()) kinds.push_back(k);
      if (kinds.empty()) {
        ZSNAV_LOG_WARNING("episodes") << data::kSplits[split] << " room type " << room_type
                                      << ": no reachable target, no episodes";
        continue;
      }
      pipeline::Rng rng(pipeline::SplitSeed(cfg.seed, std::string("episodes/") + data::kSplits[split],
                                            static_cast<uint64_t>(room_type + 1)));
      const int n = cfg.episodes_per_room_type * (thor ? 1 : 4);
      for (int e = 0; e < n; ++e) {
        const auto& cands = by_kind[kinds[size_t(e) % kinds.size()]];
        const Candidate& c = cands[rng.Below(cands.size())];
        const data::NavData& d = nav[size_t(c.scene)];
        const int32_t* dist = &d.dist[size_t(c.row) * size_t(d.num_states())];
        std::vector<int> starts;
        for (int s = 0; s < d.num_states(); ++s)
          if (dist[s] >= 1 && d.Horizon(s) == 0) starts.push_back(s);
        const int start = starts[rng.Below(starts.size())];
        data::Episode ep;
        ep.scene = c.scene;
        ep.start = start;
        ep.target_class = c.target;
        ep.kind = c.kind;
        ep.lstar = dist[start] + 1;  // path nodes: the moves and the final Done
        ep.room_type = d.room_type;
        ep.max_steps = d.large ? cfg.max_steps_eval_large : cfg.max_steps_eval;
        out.push_back(ep);
      }
    }
  }
  pipeline::ArtifactWriter w;
  ZSNAV_RETURN_IF_ERROR(w.Open(paths.episodes(), p));
  ZSNAV_RETURN_IF_ERROR(data::WriteEpisodes(&w.file(), set));
  if (opt.progress) opt.progress->Update(1, 1);
  return w.Commit();
}

}  // namespace zsnav::stages
