// The state graph: key format, action semantics, BFS against a plain
// reference BFS, and the invariants of the issue.
#include "graph/state_graph.h"

#include <gtest/gtest.h>

#include <deque>

#include "pipeline/rng.h"

namespace zsnav::graph {
namespace {

TEST(StateKey, FormatsLikePython) {
  EXPECT_EQ(StateKey(0.25, -1.5, 45, 30), "0.25|-1.50|45|30");
  EXPECT_EQ(StateKey(-1.25, 2.75, 315, 0), "-1.25|2.75|315|0");
  EXPECT_EQ(StateKey(-0.0, -0.001, 0, 0), "0.00|0.00|0|0");  // never -0.00
  EXPECT_EQ(StateKey(-0.004, 1e-9, 90, 0), "0.00|0.00|90|0");
  EXPECT_EQ(StateKey(1.005 + 1e-9, 2.0, 180, 30), "1.01|2.00|180|30");
}

GridMap RandomGrid(uint64_t seed, int nx, int nz, double p_free) {
  pipeline::Rng r(seed);
  GridMap g;
  g.nx = nx, g.nz = nz, g.x0 = -1.0, g.z0 = -0.5;
  g.free.resize(size_t(nx * nz));
  for (auto& f : g.free) f = r.Bernoulli(p_free);
  return g;
}

TEST(StateGraph, RotationsAndLooksAreReversible) {
  for (uint64_t seed = 0; seed < 5; ++seed) {
    StateGraph g = StateGraph::Build(RandomGrid(seed, 12, 9, 0.8));
    ASSERT_GT(g.num_states(), 0);
    for (int s = 0; s < g.num_states(); ++s) {
      EXPECT_EQ(g.Next(g.Next(s, kRotateLeft), kRotateRight), s);
      EXPECT_EQ(g.Next(g.Next(s, kRotateRight), kRotateLeft), s);
      const State& st = g.states()[size_t(s)];
      if (st.horizon == 0) {
        EXPECT_EQ(g.Next(s, kLookUp), -1);
        EXPECT_EQ(g.Next(g.Next(s, kLookDown), kLookUp), s);
      } else {
        EXPECT_EQ(g.Next(s, kLookDown), -1);
      }
      int m = g.Next(s, kMoveAhead);
      if (m >= 0) {
        const State& t = g.states()[size_t(m)];
        EXPECT_EQ(t.rotation, st.rotation);
        EXPECT_EQ(t.horizon, st.horizon);
        EXPECT_EQ(std::max(std::abs(t.i - st.i), std::abs(t.j - st.j)), 1);
        // Turning around and moving comes back.
        int back =
            g.Next(g.Next(g.Next(g.Next(g.Next(m, kRotateLeft), kRotateLeft), kRotateLeft), kRotateLeft), kMoveAhead);
        ASSERT_GE(back, 0);
        EXPECT_EQ(g.states()[size_t(back)].i, st.i);
        EXPECT_EQ(g.states()[size_t(back)].j, st.j);
      }
    }
  }
}

TEST(StateGraph, HeadingConventionOfTheOfflineFormat) {
  GridMap g;
  g.nx = g.nz = 3;
  g.free.assign(9, 1);
  StateGraph sg = StateGraph::Build(g);
  int s = sg.Find(1, 1, 0, 0);
  EXPECT_EQ(sg.states()[size_t(sg.Next(s, kMoveAhead))].j, 2);  // 0 deg: +z
  s = sg.Find(1, 1, 2, 0);
  EXPECT_EQ(sg.states()[size_t(sg.Next(s, kMoveAhead))].i, 2);  // 90 deg: +x
  s = sg.Find(1, 1, 1, 0);
  const State& d = sg.states()[size_t(sg.Next(s, kMoveAhead))];
  EXPECT_EQ(d.i, 2);  // 45 deg: +x +z
  EXPECT_EQ(d.j, 2);
  EXPECT_EQ(sg.Next(sg.Find(1, 1, 1, 0), kRotateRight), sg.Find(1, 1, 2, 0));  // right = +45
}

// Plain BFS over the successor table (the reference).
std::vector<int32_t> ReferenceDistances(const StateGraph& g, const std::vector<int>& goals) {
  std::vector<int32_t> best(size_t(g.num_states()), -1);
  for (int s = 0; s < g.num_states(); ++s) {
    // forward BFS from s until any goal
    std::vector<int32_t> d(size_t(g.num_states()), -1);
    std::deque<int> q{s};
    d[size_t(s)] = 0;
    while (!q.empty()) {
      int u = q.front();
      q.pop_front();
      if (std::find(goals.begin(), goals.end(), u) != goals.end()) {
        best[size_t(s)] = d[size_t(u)];
        break;
      }
      for (int a = 0; a < kNumMoves; ++a) {
        int v = g.Next(u, a);
        if (v >= 0 && d[size_t(v)] < 0) d[size_t(v)] = d[size_t(u)] + 1, q.push_back(v);
      }
    }
  }
  return best;
}

TEST(StateGraph, BoostBfsMatchesReferenceAndInvariants) {
  for (uint64_t seed = 10; seed < 14; ++seed) {
    StateGraph g = StateGraph::Build(RandomGrid(seed, 6, 5, 0.75));
    pipeline::Rng r(seed);
    std::vector<int> goals;
    for (int k = 0; k < 3; ++k) goals.push_back(static_cast<int>(r.Below(uint64_t(g.num_states()))));
    auto d = g.DistancesTo(goals);
    EXPECT_EQ(d, ReferenceDistances(g, goals));
    // Multi-goal distance = minimum of single-goal distances.
    std::vector<std::vector<int32_t>> single;
    for (int gl : goals) single.push_back(g.DistancesTo({gl}));
    for (int s = 0; s < g.num_states(); ++s) {
      int32_t m = -1;
      for (const auto& v : single)
        if (v[size_t(s)] >= 0 && (m < 0 || v[size_t(s)] < m)) m = v[size_t(s)];
      EXPECT_EQ(d[size_t(s)], m);
      // Lower bound: moves >= grid (Chebyshev) distance to the nearest goal.
      if (d[size_t(s)] >= 0) {
        int lb = 1 << 30;
        for (int gl : goals) {
          const State &a = g.states()[size_t(s)], &b = g.states()[size_t(gl)];
          lb = std::min(lb, std::max(std::abs(a.i - b.i), std::abs(a.j - b.j)));
        }
        EXPECT_GE(d[size_t(s)], lb);
      }
    }
    // Following the optimal actions reaches a goal in exactly d moves.
    auto act = g.OptimalActions(d);
    for (int s = 0; s < g.num_states(); ++s) {
      if (d[size_t(s)] < 0) continue;
      int cur = s, steps = 0;
      while (act[size_t(cur)] != kDone) {
        cur = g.Next(cur, act[size_t(cur)]);
        ASSERT_GE(cur, 0);
        ++steps;
      }
      EXPECT_EQ(steps, d[size_t(s)]);
      EXPECT_NE(std::find(goals.begin(), goals.end(), cur), goals.end());
    }
  }
}

TEST(StateGraph, DegenerateGrids) {
  GridMap empty;
  empty.nx = empty.nz = 4;
  empty.free.assign(16, 0);
  EXPECT_EQ(StateGraph::Build(empty).num_states(), 0);
  GridMap one = empty;
  one.free[5] = 1;
  StateGraph g = StateGraph::Build(one);
  EXPECT_EQ(g.num_states(), 16);
  for (int s = 0; s < 16; ++s) EXPECT_EQ(g.Next(s, kMoveAhead), -1);
  EXPECT_EQ(g.DistancesTo({}), std::vector<int32_t>(16, -1));
}

}  // namespace
}  // namespace zsnav::graph
