#include "graph/sparse_ops.h"

#include <cholmod.h>

#include <cmath>
#include <set>

#include "pipeline/check.h"

namespace zsnav::graph {

SpMat NormalizedAdjacency(const UGraph& g) {
  const int n = static_cast<int>(boost::num_vertices(g));
  std::vector<std::set<int>> nb(static_cast<size_t>(n));
  for (int v = 0; v < n; ++v) nb[size_t(v)].insert(v);
  for (auto [e, end] = boost::edges(g); e != end; ++e) {
    int a = int(boost::source(*e, g)), b = int(boost::target(*e, g));
    nb[size_t(a)].insert(b);
    nb[size_t(b)].insert(a);
  }
  std::vector<float> dinv(static_cast<size_t>(n));
  for (int v = 0; v < n; ++v) dinv[size_t(v)] = 1.f / std::sqrt(float(nb[size_t(v)].size()));
  std::vector<Eigen::Triplet<float>> t;
  for (int v = 0; v < n; ++v)
    for (int u : nb[size_t(v)]) t.emplace_back(v, u, dinv[size_t(v)] * dinv[size_t(u)]);
  SpMat a(n, n);
  a.setFromTriplets(t.begin(), t.end());
  return a;
}

SpMat BlockDiagonal(const std::vector<SpMat>& blocks) {
  Eigen::Index n = 0;
  size_t nnz = 0;
  for (const auto& b : blocks) n += b.rows(), nnz += size_t(b.nonZeros());
  std::vector<Eigen::Triplet<float>> t;
  t.reserve(nnz);
  Eigen::Index off = 0;
  for (const auto& b : blocks) {
    for (Eigen::Index r = 0; r < b.outerSize(); ++r)
      for (SpMat::InnerIterator it(b, r); it; ++it) t.emplace_back(off + it.row(), off + it.col(), it.value());
    off += b.rows();
  }
  SpMat out(n, n);
  out.setFromTriplets(t.begin(), t.end());
  return out;
}

const char* BackendName(SpmmBackend b) {
  switch (b) {
    case SpmmBackend::kSuiteSparse:
      return "suitesparse";
    case SpmmBackend::kEigenSparse:
      return "eigen_sparse";
    case SpmmBackend::kDense:
      return "dense";
  }
  return "?";
}

struct Spmm::Cholmod {
  cholmod_common c;
  cholmod_sparse* a = nullptr;
  cholmod_dense *x = nullptr, *y = nullptr;
  Cholmod() { cholmod_start(&c); }
  ~Cholmod() {
    if (a) cholmod_free_sparse(&a, &c);
    if (x) cholmod_free_dense(&x, &c);
    if (y) cholmod_free_dense(&y, &c);
    cholmod_finish(&c);
  }
};

Spmm::Spmm(const SpMat& a, SpmmBackend backend) : a_(a), backend_(backend) {
  if (backend == SpmmBackend::kDense) dense_ = DMat(a_);
  if (backend == SpmmBackend::kSuiteSparse) {
    cm_ = std::make_unique<Cholmod>();
    // CHOLMOD stores compressed columns: our row-major rows are its columns
    // of Aᵀ; build Aᵀ's CSC = A's CSR, and ask sdmult for the transpose.
    const Eigen::Index n = a_.rows(), m = a_.cols();
    SpMat c = a_;
    c.makeCompressed();
    cm_->a = cholmod_allocate_sparse(size_t(m), size_t(n), size_t(c.nonZeros()), 1, 1, 0, CHOLMOD_REAL, &cm_->c);
    ZSNAV_CHECK(cm_->a) << "Spmm: cholmod_allocate_sparse failed";
    int* ap = static_cast<int*>(cm_->a->p);
    int* ai = static_cast<int*>(cm_->a->i);
    double* ax = static_cast<double*>(cm_->a->x);
    for (Eigen::Index r = 0; r <= n; ++r) ap[r] = c.outerIndexPtr()[r];
    for (Eigen::Index k = 0; k < c.nonZeros(); ++k) ai[k] = c.innerIndexPtr()[k], ax[k] = c.valuePtr()[k];
  }
}

Spmm::~Spmm() = default;

void Spmm::Apply(const DMat& x, DMat* y) {
  ZSNAV_CHECK_EQ(x.rows(), a_.cols()) << "Spmm::Apply(): rows";
  switch (backend_) {
    case SpmmBackend::kDense:
      y->resize(a_.rows(), x.cols());
      y->noalias() = dense_ * x;
      return;
    case SpmmBackend::kEigenSparse:
      y->resize(a_.rows(), x.cols());
      y->noalias() = a_ * x;
      return;
    case SpmmBackend::kSuiteSparse: {
      const size_t n = size_t(a_.rows()), d = size_t(x.cols());
      Cholmod& m = *cm_;
      if (!m.x || m.x->ncol != d) {
        if (m.x) cholmod_free_dense(&m.x, &m.c), cholmod_free_dense(&m.y, &m.c);
        m.x = cholmod_allocate_dense(size_t(a_.cols()), d, size_t(a_.cols()), CHOLMOD_REAL, &m.c);
        m.y = cholmod_allocate_dense(n, d, n, CHOLMOD_REAL, &m.c);
      }
      // Column-major double copies (CHOLMOD's dense layout).
      double* xd = static_cast<double*>(m.x->x);
      for (Eigen::Index r = 0; r < x.rows(); ++r)
        for (size_t k = 0; k < d; ++k) xd[k * size_t(x.rows()) + size_t(r)] = x(r, Eigen::Index(k));
      double alpha[2] = {1, 0}, beta[2] = {0, 0};
      cholmod_sdmult(m.a, /*transpose=*/1, alpha, beta, m.x, m.y, &m.c);
      y->resize(a_.rows(), x.cols());
      const double* yd = static_cast<const double*>(m.y->x);
      for (size_t r = 0; r < n; ++r)
        for (size_t k = 0; k < d; ++k) (*y)(Eigen::Index(r), Eigen::Index(k)) = static_cast<float>(yd[k * n + r]);
      return;
    }
  }
}

SpmmBackend ChooseBackend(int nodes) {
  // Measured with `zsnav bench nn` (README), 256 float features: Eigen's
  // sparse product wins at 23 nodes (1.6 us; dense 3.2, CHOLMOD 13) and at
  // 2,024 block-diagonal nodes (0.16 ms; CHOLMOD 1.25, dense 20). CHOLMOD 3
  // has no single precision, and the float <-> double copies cost more
  // than the product. Both sizes choose Eigen; the rule stays here so that
  // a new measurement changes one line.
  (void)nodes;
  return SpmmBackend::kEigenSparse;
}

UGraph DropEdges(const UGraph& g, double p, pipeline::Rng* rng) {
  UGraph out(boost::num_vertices(g));
  for (auto [e, end] = boost::edges(g); e != end; ++e)
    if (!rng->Bernoulli(p)) boost::add_edge(boost::source(*e, g), boost::target(*e, g), out);
  return out;
}

DMat MaskFeatures(const DMat& x, double p, pipeline::Rng* rng) {
  DMat out = x;
  for (Eigen::Index c = 0; c < x.cols(); ++c)
    if (rng->Bernoulli(p)) out.col(c).setZero();
  return out;
}

}  // namespace zsnav::graph
