// The navigation state graph of the AI2-THOR offline format: agent states
// (grid cell, one of 8 headings, horizon 0 or 30) and the five motion
// actions (MoveAhead 8-connected, RotateLeft/Right by 45 degrees,
// LookUp/LookDown), stored in a Boost.Graph adjacency list and searched with
// Boost's multi-source breadth-first search.
//
// It knows nothing of scenes: it is built from a free-space grid.
#pragma once

#include <array>
#include <boost/graph/adjacency_list.hpp>
#include <cstdint>
#include <string>
#include <vector>

namespace zsnav::graph {

// Actions, indices as in every repo of the SAVN line.
enum Action : int { kMoveAhead = 0, kRotateLeft = 1, kRotateRight = 2, kLookUp = 3, kLookDown = 4, kDone = 5 };
constexpr int kNumActions = 6;
constexpr int kNumMoves = 5;  // actions that change the state
constexpr int kRotations = 8, kHorizons = 2;
constexpr int kHorizonDeg[kHorizons] = {0, 30};
const char* ActionName(int a);

// Free space on a regular grid: cell (i, j) is at x = x0 + i*step, z = z0 + j*step.
struct GridMap {
  int nx = 0, nz = 0;
  double x0 = 0, z0 = 0, step = 0.25;
  std::vector<uint8_t> free;  // nx*nz, 1 where the agent fits
  bool Free(int i, int j) const { return i >= 0 && j >= 0 && i < nx && j < nz && free[size_t(j * nx + i)]; }
};

struct State {
  int32_t i = 0, j = 0, rotation = 0, horizon = 0;  // rotation 0..7 (x45 deg), horizon 0..1
};

// "%.2f|%.2f|%d|%d" of x, z, rotation degrees, horizon degrees, as in the
// offline format; never "-0.00".
std::string StateKey(double x, double z, int rotation_deg, int horizon_deg);

class StateGraph {
 public:
  using BoostGraph = boost::adjacency_list<boost::vecS, boost::vecS, boost::bidirectionalS>;

  // States of every cell in the largest 8-connected free component, 16 per
  // cell, ordered by cell (row-major over j then i), rotation, horizon.
  // A diagonal move needs both orthogonal neighbours free (no corner cutting).
  static StateGraph Build(const GridMap& grid);

  int num_states() const { return static_cast<int>(states_.size()); }
  int num_positions() const { return num_states() / (kRotations * kHorizons); }
  const std::vector<State>& states() const { return states_; }
  const GridMap& grid() const { return grid_; }
  double X(const State& s) const { return grid_.x0 + s.i * grid_.step; }
  double Z(const State& s) const { return grid_.z0 + s.j * grid_.step; }
  std::string Key(int s) const;
  // Successor of `s` under move action a (0..4); -1 when the action fails.
  int Next(int s, int a) const { return next_[size_t(s)][size_t(a)]; }
  const std::vector<std::array<int32_t, kNumMoves>>& next_table() const { return next_; }
  const BoostGraph& boost_graph() const { return g_; }
  // Index of a state, -1 if absent.
  int Find(int i, int j, int rotation, int horizon) const;

  // Multi-source BFS on the reversed graph: for every state, the number of
  // moves to the nearest of `goals` (-1: unreachable).
  std::vector<int32_t> DistancesTo(const std::vector<int>& goals) const;
  // The first action (in index order) that lowers `dist`; kDone at 0; -1
  // where unreachable.
  std::vector<int8_t> OptimalActions(const std::vector<int32_t>& dist) const;

  // Rebuilds a graph from stored states and successor table (readers).
  static StateGraph FromTables(const GridMap& grid, std::vector<State> states,
                               std::vector<std::array<int32_t, kNumMoves>> next);

 private:
  void BuildBoost();
  GridMap grid_;
  std::vector<State> states_;
  std::vector<int32_t> cell_index_;  // nx*nz -> first state of the cell, -1
  std::vector<std::array<int32_t, kNumMoves>> next_;
  BoostGraph g_;
};

}  // namespace zsnav::graph
