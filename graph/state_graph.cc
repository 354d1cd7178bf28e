#include "graph/state_graph.h"

#include <boost/graph/breadth_first_search.hpp>
#include <boost/graph/reverse_graph.hpp>
#include <cmath>
#include <cstdio>
#include <queue>

namespace zsnav::graph {

const char* ActionName(int a) {
  static const char* names[] = {"MoveAhead", "RotateLeft", "RotateRight", "LookUp", "LookDown", "Done"};
  return a >= 0 && a < kNumActions ? names[a] : "?";
}

std::string StateKey(double x, double z, int rotation_deg, int horizon_deg) {
  char buf[64];
  // Round to 2 decimals first, then drop a negative zero.
  double rx = std::round(x * 100.0) / 100.0, rz = std::round(z * 100.0) / 100.0;
  if (rx == 0) rx = 0.0;
  if (rz == 0) rz = 0.0;
  std::snprintf(buf, sizeof(buf), "%.2f|%.2f|%d|%d", rx + 0.0, rz + 0.0, rotation_deg, horizon_deg);
  return buf;
}

namespace {
// MoveAhead displacement per heading: 0 -> +z, 90 -> +x, 180 -> -z, 270 -> -x.
constexpr int kDi[8] = {0, 1, 1, 1, 0, -1, -1, -1};
constexpr int kDj[8] = {1, 1, 0, -1, -1, -1, 0, 1};
}  // namespace

int StateGraph::Find(int i, int j, int rotation, int horizon) const {
  if (i < 0 || j < 0 || i >= grid_.nx || j >= grid_.nz) return -1;
  int base = cell_index_[size_t(j * grid_.nx + i)];
  return base < 0 ? -1 : base + rotation * kHorizons + horizon;
}

std::string StateGraph::Key(int s) const {
  const State& st = states_[size_t(s)];
  return StateKey(X(st), Z(st), st.rotation * 45, kHorizonDeg[st.horizon]);
}

StateGraph StateGraph::Build(const GridMap& grid) {
  StateGraph g;
  g.grid_ = grid;
  const int nx = grid.nx, nz = grid.nz;
  auto can_move = [&](int i, int j, int r) {
    int ti = i + kDi[r], tj = j + kDj[r];
    if (!grid.Free(ti, tj)) return false;
    if (kDi[r] != 0 && kDj[r] != 0) return grid.Free(i + kDi[r], j) && grid.Free(i, j + kDj[r]);
    return true;
  };
  // Largest connected component of free cells under MoveAhead (BFS).
  std::vector<int> comp(size_t(nx * nz), -1);
  int best = -1, best_size = 0, ncomp = 0;
  for (int j = 0; j < nz; ++j)
    for (int i = 0; i < nx; ++i) {
      if (!grid.Free(i, j) || comp[size_t(j * nx + i)] >= 0) continue;
      int size = 0;
      std::queue<std::pair<int, int>> q;
      q.push({i, j});
      comp[size_t(j * nx + i)] = ncomp;
      while (!q.empty()) {
        auto [ci, cj] = q.front();
        q.pop();
        ++size;
        for (int r = 0; r < 8; ++r) {
          if (!can_move(ci, cj, r)) continue;
          int ti = ci + kDi[r], tj = cj + kDj[r];
          if (comp[size_t(tj * nx + ti)] < 0) comp[size_t(tj * nx + ti)] = ncomp, q.push({ti, tj});
        }
      }
      if (size > best_size) best_size = size, best = ncomp;
      ++ncomp;
    }
  g.cell_index_.assign(size_t(nx * nz), -1);
  for (int j = 0; j < nz; ++j)
    for (int i = 0; i < nx; ++i) {
      if (comp[size_t(j * nx + i)] != best || best < 0) continue;
      g.cell_index_[size_t(j * nx + i)] = static_cast<int32_t>(g.states_.size());
      for (int r = 0; r < kRotations; ++r)
        for (int h = 0; h < kHorizons; ++h) g.states_.push_back({i, j, r, h});
    }
  g.next_.resize(g.states_.size());
  for (size_t s = 0; s < g.states_.size(); ++s) {
    const State& st = g.states_[s];
    auto& nx5 = g.next_[s];
    nx5[kMoveAhead] = can_move(st.i, st.j, st.rotation)
                          ? g.Find(st.i + kDi[st.rotation], st.j + kDj[st.rotation], st.rotation, st.horizon)
                          : -1;
    nx5[kRotateLeft] = g.Find(st.i, st.j, (st.rotation + 7) % 8, st.horizon);
    nx5[kRotateRight] = g.Find(st.i, st.j, (st.rotation + 1) % 8, st.horizon);
    nx5[kLookUp] = st.horizon == 1 ? g.Find(st.i, st.j, st.rotation, 0) : -1;
    nx5[kLookDown] = st.horizon == 0 ? g.Find(st.i, st.j, st.rotation, 1) : -1;
  }
  g.BuildBoost();
  return g;
}

StateGraph StateGraph::FromTables(const GridMap& grid, std::vector<State> states,
                                  std::vector<std::array<int32_t, kNumMoves>> next) {
  StateGraph g;
  g.grid_ = grid;
  g.states_ = std::move(states);
  g.next_ = std::move(next);
  g.cell_index_.assign(size_t(grid.nx * grid.nz), -1);
  for (size_t s = 0; s < g.states_.size(); ++s) {
    const State& st = g.states_[s];
    if (st.rotation == 0 && st.horizon == 0 && st.i >= 0 && st.j >= 0 && st.i < grid.nx && st.j < grid.nz)
      g.cell_index_[size_t(st.j * grid.nx + st.i)] = static_cast<int32_t>(s);
  }
  g.BuildBoost();
  return g;
}

void StateGraph::BuildBoost() {
  g_ = BoostGraph(states_.size());
  for (size_t s = 0; s < states_.size(); ++s)
    for (int a = 0; a < kNumMoves; ++a)
      if (next_[s][size_t(a)] >= 0) boost::add_edge(s, size_t(next_[s][size_t(a)]), g_);
}

namespace {
// Records BFS depth: dist[target] = dist[source] + 1 on tree edges.
struct DepthRecorder : boost::default_bfs_visitor {
  std::vector<int32_t>* dist;
  template <typename Edge, typename G>
  void tree_edge(Edge e, const G& g) const {
    (*dist)[boost::target(e, g)] = (*dist)[boost::source(e, g)] + 1;
  }
};
}  // namespace

std::vector<int32_t> StateGraph::DistancesTo(const std::vector<int>& goals) const {
  std::vector<int32_t> dist(states_.size(), -1);
  if (goals.empty() || states_.empty()) return dist;
  for (int s : goals) dist[size_t(s)] = 0;
  auto rg = boost::make_reverse_graph(g_);
  std::vector<boost::default_color_type> color(states_.size(), boost::white_color);
  boost::queue<size_t> buffer;
  DepthRecorder vis;
  vis.dist = &dist;
  std::vector<size_t> sources(goals.begin(), goals.end());
  boost::breadth_first_search(rg, sources.begin(), sources.end(), buffer, vis,
                              boost::make_iterator_property_map(color.begin(), boost::get(boost::vertex_index, rg)));
  return dist;
}

std::vector<int8_t> StateGraph::OptimalActions(const std::vector<int32_t>& dist) const {
  std::vector<int8_t> out(states_.size(), -1);
  for (size_t s = 0; s < states_.size(); ++s) {
    if (dist[s] < 0) continue;
    if (dist[s] == 0) {
      out[s] = kDone;
      continue;
    }
    for (int a = 0; a < kNumMoves; ++a) {
      int t = next_[s][size_t(a)];
      if (t >= 0 && dist[size_t(t)] == dist[s] - 1) {
        out[s] = static_cast<int8_t>(a);
        break;
      }
    }
  }
  return out;
}

}  // namespace zsnav::graph
