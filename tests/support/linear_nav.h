// A test-only navigation network: a linear policy and critic over
// [maps, target, detections, previous action, the slot's step in its
// episode / 30]. Its per-slot state (the step counter) exercises the
// episode hooks and checkpointed slot state; it proves that a model joins
// the trainer, select and evaluate through models/nav/registry.h alone.
#pragma once

#include "models/nav/registry.h"

namespace zsnav::testing {

// Registers "linear-test" (idempotent). Settings: {"scale": initial weight
// scale}.
void RegisterLinearNav();

// Counts of the hook calls of every LinearNav net since the last reset
// (tests of the trainer's and evaluator's calls).
struct LinearNavHooks {
  int begin = 0, end = 0;
};
LinearNavHooks& LinearNavHookCounts();

}  // namespace zsnav::testing
