#include "data/env/episode_sampler.h"

#include <algorithm>
#include <limits>
#include <map>

#include "pipeline/check.h"

namespace zsnav::data {

TrainingEpisodeSampler::TrainingEpisodeSampler(const std::vector<NavData>* scenes, std::vector<int> kinds,
                                               int max_steps, uint64_t seed, const SamplerRule& rule)
    : scenes_(scenes),
      max_steps_(max_steps),
      min_dist_(std::max(0, rule.min_lstar - 1)),
      max_dist_(rule.max_lstar > 0 ? rule.max_lstar - 1 : std::numeric_limits<int32_t>::max()),
      rng_(seed) {
  std::map<int, std::vector<Option>> by_type;
  std::map<int, int> scenes_of_type;
  for (size_t s = 0; s < scenes->size(); ++s) {
    const NavData& d = (*scenes)[s];
    if (rule.scenes_per_type > 0 && ++scenes_of_type[d.room_type] > rule.scenes_per_type) continue;
    for (int t = 0; t < d.num_targets(); ++t) {
      if (std::find(kinds.begin(), kinds.end(), d.targets[size_t(2 * t + 1)]) == kinds.end()) continue;
      const int32_t* dist = &d.dist[size_t(t) * size_t(d.num_states())];
      bool reachable = false;
      for (int i = 0; i < d.num_states() && !reachable; ++i) reachable = Allowed(dist[i]) && d.Horizon(i) == 0;
      if (reachable) by_type[d.room_type].push_back({static_cast<int>(s), t});
    }
  }
  for (auto& [type, opts] : by_type) groups_.push_back(std::move(opts));
  // Each worker starts the room-type cycle at its own place.
  if (!groups_.empty()) turn_ = rng_.Below(groups_.size());
}

std::vector<uint64_t> TrainingEpisodeSampler::State() const {
  const uint64_t* w = rng_.state();
  return {w[0], w[1], w[2], w[3], uint64_t(turn_)};
}

void TrainingEpisodeSampler::Restore(const std::vector<uint64_t>& state) {
  ZSNAV_CHECK_EQ(state.size(), 5u) << "TrainingEpisodeSampler::Restore(): state words";
  rng_ = pipeline::Rng::FromState(state.data());
  turn_ = size_t(state[4]);
}

Episode TrainingEpisodeSampler::Next() {
  ZSNAV_CHECK(ok()) << "TrainingEpisodeSampler::Next(): no training target";
  const auto& group = groups_[turn_++ % groups_.size()];
  const Option& o = group[rng_.Below(group.size())];
  const NavData& d = (*scenes_)[size_t(o.scene)];
  const int32_t* dist = &d.dist[size_t(o.row) * size_t(d.num_states())];
  // A uniformly drawn horizon-0 state from which the target is reachable
  // within the rule's L* bounds (rejection: under the default rule such
  // states are most of the graph; at least one exists, by construction).
  int start = 0;
  do {
    start = static_cast<int>(rng_.Below(static_cast<uint64_t>(d.num_states())));
  } while (!Allowed(dist[start]) || d.Horizon(start) != 0);
  Episode ep;
  ep.scene = o.scene;
  ep.start = start;
  ep.target_class = d.targets[size_t(2 * o.row)];
  ep.kind = d.targets[size_t(2 * o.row + 1)];
  ep.lstar = dist[start] + 1;
  ep.room_type = d.room_type;
  ep.max_steps = max_steps_;
  return ep;
}

}  // namespace zsnav::data
