// The offline navigation environment: a table lookup over the state graph,
// as the SAVN line's offline controller. Reward -0.01 per step (a failed
// Done included), +5 for a successful Done; Done always ends the episode
// (strict_done); success = Done while an instance of the target class is
// visible. The episode also ends at its step limit.
#pragma once

#include <memory>
#include <vector>

#include "data/store/nav_data.h"

namespace zsnav::data {

constexpr float kStepPenalty = -0.01f;
constexpr float kSuccessReward = 5.0f;

struct StepResult {
  int state = 0;
  float reward = 0;
  bool done = false;
  bool success = false;
  bool moved = false;  // false: the action failed (collision, impossible look)
  bool new_place = false;  // moved onto a grid cell not visited before in this episode
};

class RewardShaping;  // reward_shaping.h

class OfflineEnv {
 public:
  // Borrows the scenes: they must outlive the environment.
  explicit OfflineEnv(const std::vector<NavData>* scenes) : scenes_(scenes) {}

  // Starts an episode; the scene and target must exist (checked).
  void Reset(const Episode& ep);
  // Resumes an episode at `state` after `steps` actions, having visited
  // `places` (checkpoints; as places() gave them; ignored when the reward
  // uses none).
  void Restore(const Episode& ep, int state, int steps, const std::vector<int>& places);
  StepResult Step(int action);
  // Training's reward shaping (borrowed; null: the default reward). Set it
  // before Reset: it decides whether the episode's places are kept.
  void SetShaping(const RewardShaping* shaping);

  int state() const { return state_; }
  int steps() const { return steps_; }
  bool done() const { return done_; }
  const NavData& scene() const { return (*scenes_)[size_t(ep_.scene)]; }
  const Episode& episode() const { return ep_; }
  // Moves from the current state to the nearest success state (-1: none).
  int DistanceToGoal() const { return dist_[size_t(state_)]; }
  // The shortest-path action from the current state.
  int OptimalAction() const { return opt_[size_t(state_)]; }
  // The grid cells visited in this episode, each by the state that first
  // reached it, the start first; empty, and StepResult::new_place always
  // false, when the reward does not use them (RewardShaping::UsesPlaces).
  const std::vector<int>& places() const { return places_; }

 private:
  const std::vector<NavData>* scenes_;
  const RewardShaping* shaping_ = nullptr;
  Episode ep_;
  const int32_t* next_ = nullptr;
  const int32_t* dist_ = nullptr;
  const int8_t* opt_ = nullptr;
  int state_ = 0, steps_ = 0;
  bool done_ = true;
  bool keep_places_ = false;
  std::vector<int> places_;  // at most max_steps + 1: a linear search is cheapest
};

}  // namespace zsnav::data
