#include "graph/sparse_ops.h"

extern "C" {  // GraphBLAS.h declares C functions without a guard of its own
#include <GraphBLAS.h>
}
#include <cholmod.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <mutex>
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

SpMat NormalizedFromDense(const DMat& adj, double drop, pipeline::Rng* rng) {
  // NormalizedAdjacency of the same graph (tested equal), without
  // building a Boost graph per step: this runs for every slot and step.
  // The drop draws one Bernoulli per edge in (i < j) order, as DropEdges.
  const int n = int(adj.rows());
  DMat a = DMat::Identity(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j)
      if (adj(i, j) != 0 && !(drop > 0 && rng->Bernoulli(drop))) a(i, j) = a(j, i) = 1;
  const Eigen::Matrix<float, 1, Eigen::Dynamic> dinv = a.colwise().sum().cwiseSqrt().cwiseInverse();
  std::vector<Eigen::Triplet<float>> t;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      if (a(i, j) != 0) t.emplace_back(i, j, dinv(i) * dinv(j));
  SpMat out(n, n);
  out.setFromTriplets(t.begin(), t.end());
  return out;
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
    case SpmmBackend::kGraphBlas:
      return "graphblas";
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

namespace {
void GrbCheck(GrB_Info info, const char* what) { ZSNAV_CHECK(info == GrB_SUCCESS) << what << ": GrB_Info " << int(info); }
void GrbInit() {
  static std::once_flag once;
  std::call_once(once, [] {
    GrbCheck(GrB_init(GrB_NONBLOCKING), "GrB_init");
    GrbCheck(GxB_Global_Option_set_INT32(GxB_GLOBAL_NTHREADS, 1), "GxB_NTHREADS");
  });
}
}  // namespace

struct Spmm::Grb {
  GrB_Matrix a = nullptr;
  ~Grb() {
    if (a) GrB_Matrix_free(&a);
  }
};

Spmm::Spmm(const SpMat& a, SpmmBackend backend) : a_(a), backend_(backend) {
  if (backend == SpmmBackend::kGraphBlas) {
    GrbInit();
    grb_ = std::make_unique<Grb>();
    std::vector<GrB_Index> I, J;
    std::vector<float> X;
    for (Eigen::Index r = 0; r < a_.outerSize(); ++r)
      for (SpMat::InnerIterator it(a_, r); it; ++it)
        I.push_back(GrB_Index(it.row())), J.push_back(GrB_Index(it.col())), X.push_back(it.value());
    GrbCheck(GrB_Matrix_new(&grb_->a, GrB_FP32, GrB_Index(a_.rows()), GrB_Index(a_.cols())), "GrB_Matrix_new");
    GrbCheck(GrB_Matrix_build_FP32(grb_->a, I.data(), J.data(), X.data(), GrB_Index(X.size()), GrB_PLUS_FP32),
             "GrB_Matrix_build");
    GrbCheck(GrB_Matrix_wait(grb_->a, GrB_MATERIALIZE), "GrB_Matrix_wait");
  }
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
    case SpmmBackend::kGraphBlas: {
      // X packed as a full row-major matrix (GraphBLAS owns the buffer it
      // is given, so a malloc'd copy), C = A X, C unpacked the same way.
      const GrB_Index n = GrB_Index(a_.rows()), k = GrB_Index(x.rows()), d = GrB_Index(x.cols());
      GrB_Matrix X = nullptr, C = nullptr;
      GrbCheck(GrB_Matrix_new(&X, GrB_FP32, k, d), "GrB_Matrix_new");
      void* xb = std::malloc(std::max<size_t>(1, size_t(k * d) * sizeof(float)));
      ZSNAV_CHECK(xb) << "Spmm: out of memory";
      std::memcpy(xb, x.data(), size_t(k * d) * sizeof(float));
      GrbCheck(GxB_Matrix_pack_FullR(X, &xb, k * d * sizeof(float), false, nullptr), "GxB_Matrix_pack_FullR");
      GrbCheck(GrB_Matrix_new(&C, GrB_FP32, n, d), "GrB_Matrix_new");
      GrbCheck(GrB_mxm(C, nullptr, nullptr, GrB_PLUS_TIMES_SEMIRING_FP32, grb_->a, X, nullptr), "GrB_mxm");
      GrB_Index nvals = 0;
      GrbCheck(GrB_Matrix_nvals(&nvals, C), "GrB_Matrix_nvals");
      y->resize(a_.rows(), x.cols());
      if (nvals == n * d) {
        void* cb = nullptr;
        GrB_Index cb_size = 0;
        bool iso = false;
        GrbCheck(GxB_Matrix_unpack_FullR(C, &cb, &cb_size, &iso, nullptr), "GxB_Matrix_unpack_FullR");
        if (iso) {
          y->setConstant(*static_cast<const float*>(cb));
        } else {
          std::memcpy(y->data(), cb, size_t(n * d) * sizeof(float));
        }
        std::free(cb);
      } else {  // a row of A without entries: C has holes, read entry by entry
        y->setZero();
        std::vector<GrB_Index> I(nvals), J(nvals);
        std::vector<float> V(nvals);
        GrbCheck(GrB_Matrix_extractTuples_FP32(I.data(), J.data(), V.data(), &nvals, C), "extractTuples");
        for (GrB_Index q = 0; q < nvals; ++q) (*y)(Eigen::Index(I[q]), Eigen::Index(J[q])) = V[q];
      }
      GrB_Matrix_free(&X), GrB_Matrix_free(&C);
      return;
    }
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
  // Measured with `zsnav bench nn` at LWMCM's shapes (docs/benchmarks.md):
  // Eigen's sparse product wins from one 21-node graph (0.2 us; CHOLMOD
  // 0.7, GraphBLAS 7.1, dense 0.3) to 1,280 stacked 23-node graphs (0.95 ms;
  // CHOLMOD 17.8, GraphBLAS 6.0). CHOLMOD 3 has no single precision;
  // GraphBLAS's per-call matrix objects cost more than these products. The
  // rule stays here so that a new measurement changes one line.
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

void Propagate(const SpMat& a, const DMat& x, DMat* y) {
  const SpmmBackend b = ChooseBackend(int(a.rows()));
  if (b == SpmmBackend::kEigenSparse) {
    y->noalias() = a * x;
    return;
  }
  Spmm s(a, b);
  s.Apply(x, y);
}

}  // namespace zsnav::graph
