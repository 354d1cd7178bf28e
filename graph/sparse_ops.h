// Graph kernels of MOGL: the normalised adjacency Â = D^-1/2 (A + I) D^-1/2
// of a Boost.Graph graph, block-diagonal stacks of many graphs (all steps
// of a rollout, both views of CCA-SSG), sparse x dense products on three
// backends, and the seeded augmentations of CCA-SSG.
//
// Backends (y = Â x, x and y row-major (n, d) float):
//   kSuiteSparse  CHOLMOD's cholmod_sdmult (double: CHOLMOD 3 has no single
//                 precision, so x and y are converted)
//   kGraphBlas    SuiteSparse:GraphBLAS, GrB_mxm over the (+, ×) float32
//                 semiring (no conversion; one thread: workers run in parallel)
//   kEigenSparse  Eigen's row-major sparse product
//   kDense        a dense GEMM (the oracle, and the winner for tiny graphs)
// `zsnav bench nn` measures them at 23 and ~2,000 nodes; ChooseBackend()
// encodes what was measured here (see the README).
#pragma once

#include <Eigen/Dense>
#include <Eigen/Sparse>
#include <boost/graph/adjacency_list.hpp>
#include <memory>
#include <vector>

#include "pipeline/rng.h"

namespace zsnav::graph {

using UGraph = boost::adjacency_list<boost::vecS, boost::vecS, boost::undirectedS>;
using SpMat = Eigen::SparseMatrix<float, Eigen::RowMajor>;
using DMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// Â of g with self loops added (duplicate edges count once).
SpMat NormalizedAdjacency(const UGraph& g);
// Â = D^-1/2 (A + I) D^-1/2 of a 0/1 adjacency (NormalizedAdjacency
// of the same graph, computed without one); with drop > 0 each edge is
// first kept with probability 1 - drop, one draw per edge (i < j) in order.
SpMat NormalizedFromDense(const DMat& adj, double drop = 0, pipeline::Rng* rng = nullptr);
// diag(blocks...).
SpMat BlockDiagonal(const std::vector<SpMat>& blocks);

enum class SpmmBackend { kSuiteSparse, kGraphBlas, kEigenSparse, kDense };
const char* BackendName(SpmmBackend b);

// y = A x with a fixed A, on one backend. Owns its CHOLMOD workspace (no
// global cholmod_common). Not thread-safe: one per thread.
class Spmm {
 public:
  Spmm(const SpMat& a, SpmmBackend backend);
  ~Spmm();
  Spmm(const Spmm&) = delete;
  Spmm& operator=(const Spmm&) = delete;
  void Apply(const DMat& x, DMat* y);
  SpmmBackend backend() const { return backend_; }
  int rows() const { return static_cast<int>(a_.rows()); }

 private:
  SpMat a_;
  DMat dense_;
  SpmmBackend backend_;
  struct Cholmod;
  std::unique_ptr<Cholmod> cm_;
  struct Grb;
  std::unique_ptr<Grb> grb_;
};

// The backend measured fastest here for a graph of `nodes` nodes.
SpmmBackend ChooseBackend(int nodes);
// y = a x on ChooseBackend's backend (a one-off product: no Spmm kept).
void Propagate(const SpMat& a, const DMat& x, DMat* y);

// CCA-SSG augmentations: each edge kept with probability 1 - p (self loops
// come back in NormalizedAdjacency); each feature column zeroed with
// probability p (the same columns for every node, as the reference does).
UGraph DropEdges(const UGraph& g, double p, pipeline::Rng* rng);
DMat MaskFeatures(const DMat& x, double p, pipeline::Rng* rng);

}  // namespace zsnav::graph
