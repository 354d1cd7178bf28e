// Test support for navigation nets: a seeded random rollout of B slots and
// T steps (maps, targets with known and unlabeled slots, detections with
// absent classes, previous actions, UOI rows, poses, an episode that ends
// mid-rollout), running it, and the finite-difference check of every
// parameter of a NavNet through a whole rollout.
#pragma once

#include <functional>
#include <vector>

#include "models/nav/nav_net.h"
#include "tests/support/grad_check.h"

namespace zsnav::testing {

struct NavRolloutData {
  int B = 2;
  std::vector<models::Mat<float>> maps, target, det, prev, uoi, pose;
  std::vector<std::vector<uint8_t>> resets;
  models::NavObs obs(int t) const;
};

// Slot 0 seeks an unlabeled target; slot 1 known class 1 and begins a new
// episode at step min(2, T - 1).
NavRolloutData MakeNavRollout(const models::NavShape& shape, int T, uint64_t seed = 9);

// Runs `d` on a fresh state (BeginEpisode where d.resets says); logits and
// values stacked (T·B rows). `state_out` keeps the final state.
void RunNavRollout(const models::NavNet& net, const NavRolloutData& d, models::NavRollout* r,
                   models::Mat<float>* logits, models::Mat<float>* values,
                   std::unique_ptr<models::NavState>* state_out = nullptr);

// Every parameter of `net` (but those whose name starts with one of
// `frozen`: they must get no gradient at all) against finite differences
// of J = <rl, logits> + <rv, values> + extra(final state) (extra: a net's
// own outer losses, may be null). Returns the report.
GradCheckReport CheckNavRollout(models::NavNet* net, const NavRolloutData& d, const GradCheckOptions& o,
                                const std::function<double(models::NavState*)>& extra = nullptr,
                                const std::vector<std::string>& frozen = {});

}  // namespace zsnav::testing
