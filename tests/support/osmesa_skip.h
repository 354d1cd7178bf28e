// GTEST_SKIP for tests that need an OSMesa context, with the reason
// (habitat's CORRADE_SKIP): they never fail for environmental reasons and
// never pass silently.
#pragma once

#include <gtest/gtest.h>

#include "tests/support/tiny_world.h"

#define ZSNAV_SKIP_WITHOUT_OSMESA()                                                                                  \
  do {                                                                                                               \
    std::string zsnav_why;                                                                                           \
    if (!::zsnav::testing::OsmesaAvailable(&zsnav_why)) GTEST_SKIP() << "OSMesa context unavailable: " << zsnav_why; \
  } while (0)
