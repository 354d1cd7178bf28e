#include "data/env/offline_env.h"

#include <algorithm>

#include "data/env/reward_shaping.h"
#include "pipeline/check.h"

namespace zsnav::data {

void OfflineEnv::Reset(const Episode& ep) {
  ZSNAV_CHECK(ep.scene >= 0 && ep.scene < static_cast<int>(scenes_->size())) << "OfflineEnv::Reset(): scene";
  ep_ = ep;
  const NavData& d = scene();
  int row = d.TargetRow(ep.target_class);
  ZSNAV_CHECK_GE(row, 0) << "OfflineEnv::Reset(): target class not in scene " << d.scene;
  ZSNAV_CHECK(ep.start >= 0 && ep.start < d.num_states()) << "OfflineEnv::Reset(): start state";
  const size_t S = static_cast<size_t>(d.num_states());
  next_ = d.next.data();
  dist_ = d.dist.data() + size_t(row) * S;
  opt_ = d.optimal_action.data() + size_t(row) * S;
  state_ = ep.start;
  steps_ = 0;
  done_ = false;
  places_.clear();
  if (keep_places_) places_.push_back(state_);
}

void OfflineEnv::Restore(const Episode& ep, int state, int steps, const std::vector<int>& places) {
  Reset(ep);
  ZSNAV_CHECK(state >= 0 && state < scene().num_states() && steps >= 0 && steps < ep.max_steps)
      << "OfflineEnv::Restore(): state " << state << ", steps " << steps;
  state_ = state;
  steps_ = steps;
  if (!keep_places_) return;
  ZSNAV_CHECK(!places.empty() && int(places.size()) <= steps + 1) << "OfflineEnv::Restore(): " << places.size()
                                                                 << " places after " << steps << " steps";
  for (int p : places) ZSNAV_CHECK(p >= 0 && p < scene().num_states()) << "OfflineEnv::Restore(): place " << p;
  places_ = places;
}

void OfflineEnv::SetShaping(const RewardShaping* shaping) {
  shaping_ = shaping;
  keep_places_ = shaping && shaping->UsesPlaces();
}

StepResult OfflineEnv::Step(int action) {
  ZSNAV_DCHECK(!done_);
  ZSNAV_DCHECK(action >= 0 && action <= 5);
  StepResult r;
  const int prev = state_;
  ++steps_;
  r.reward = kStepPenalty;
  if (action == 5) {
    r.success = dist_[state_] == 0;
    if (r.success) r.reward += kSuccessReward;
    r.done = true;
  } else {
    int n = next_[state_ * 5 + action];
    r.moved = n >= 0;
    if (r.moved) state_ = n;
    if (r.moved && keep_places_) {
      const int32_t* s = scene().states.data();
      r.new_place = std::none_of(places_.begin(), places_.end(),
                                 [&](int p) { return s[4 * p] == s[4 * n] && s[4 * p + 1] == s[4 * n + 1]; });
      if (r.new_place) places_.push_back(n);
    }
  }
  if (steps_ >= ep_.max_steps) r.done = true;
  r.state = state_;
  done_ = r.done;
  if (shaping_) r.reward = shaping_->Reward(scene(), ep_, prev, action, r);
  return r;
}

}  // namespace zsnav::data
