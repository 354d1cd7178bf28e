// Reward shaping the environment applies during an agent's training (the
// default reward, offline_env.h, otherwise; evaluation never shapes).
//
// "gman" (sx-zhang/GMAN episodes/basic_episode.py): a move earns the step
// penalty plus 0.1 × the decrease of the straight-line distance to the
// nearest target instance (never negative); Done earns 5 × the best
// attribute similarity between the target class and a target-class object
// in view (5 on a success, where the target is in view), or a tenth of it
// on a failed Done. Similarity is GMAN's Jaccard: the fraction of attribute
// positions on which the two classes agree (both 0 counts as agreement).
// Objects considered: the scene's targets of the kinds being trained.
//
// "progress" (the distance-reduction reward of Habitat's ObjectNav): every
// action earns the default reward plus kProgressReward × the decrease of
// the geodesic distance, in actions, to the nearest success state (the
// table OfflineEnv steps on; negative when the agent moves away, 0 on a
// collision or a Done). It tells an agent in a room without the target
// which door leads on, which the sparse +5 does only after a success.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "data/env/offline_env.h"
#include "pipeline/status.h"

namespace zsnav::data {

// "progress": reward per action of geodesic progress (a 10-action path
// earns 1 beside the success's 5).
constexpr float kProgressReward = 0.1f;

class RewardShaping {
 public:
  virtual ~RewardShaping() = default;
  // The reward of the step from `prev` by `action` that gave `r` (whose
  // reward field holds the default reward).
  virtual float Reward(const NavData& scene, const Episode& ep, int prev, int action, const StepResult& r) const = 0;
  // Whether Reward reads StepResult::new_place: only then does an
  // environment keep the episode's places (a cost on every move).
  virtual bool UsesPlaces() const { return false; }
};

// The names MakeRewardShaping accepts; "sparse" is the default reward.
constexpr const char* kRewardNames = "sparse | gman | progress";
bool IsRewardName(const std::string& name);

// By name ("sparse" gives null: the default reward). `attributes[c]`: class c's
// attribute vector (empty for non-targets); `kinds`: the trained kinds.
pipeline::StatusOr<std::unique_ptr<RewardShaping>> MakeRewardShaping(const std::string& name,
                                                                     std::vector<std::vector<float>> attributes,
                                                                     std::vector<int> kinds);

// `inner`'s reward (null: the default reward) less `collision` for every
// move that fails (a collision, a look past the limit) and plus
// `new_place` for every move onto a grid cell not visited before in the
// episode. A greedy policy that walks into a wall sees the same frame
// again and repeats the move to the step limit; a cost on the failed move
// teaches it to turn. An agent that has not seen its target gives up with
// a Done after a few steps (the Done costs nothing); paying for new ground
// teaches it to search. Null when both are 0 and `inner` null.
std::unique_ptr<RewardShaping> WithStepTerms(std::unique_ptr<RewardShaping> inner, float collision, float new_place);

// GMAN's similarity of two attribute vectors (the header's rule).
double AttributeJaccard(const std::vector<float>& a, const std::vector<float>& b);

}  // namespace zsnav::data
