// Matrix products by Eigen's own kernels, whatever EIGEN_USE_BLAS says.
//
// Every Eigen product of the build goes to OpenBLAS (EIGEN_USE_BLAS, one
// definition for all translation units). Where OpenBLAS runs AVX2 kernels
// on an AVX-512 machine (the machines here set OPENBLAS_CORETYPE=Haswell,
// because older OpenBLAS builds fail on their processors), Eigen's own
// AVX-512 kernels are faster at the shapes of perception: measured
// 2026-12-18, one core, 512³ 156–159 GFLOP/s against 96 (`zsnav bench nn`'s
// gemm_gflops, a trial build without EIGEN_USE_BLAS against this one;
// README, "Dense products"). Eigen keeps its
// kernels (gebp_kernel, gemm_pack_lhs / gemm_pack_rhs) for every scalar
// type; only its driver for float and double is replaced by the BLAS call.
// Gemm() drives those kernels itself, sequentially, as Eigen's own
// general_matrix_matrix_product does without threads: cache blocks of
// op(A) and op(B) packed, then the panel kernel.
//
// Row-major operands (the library's Mat); the product runs as its
// transpose, C^T = op(B)^T op(A)^T, in Eigen's column-major form.
#pragma once

#include <Eigen/Core>
#include <algorithm>

namespace zsnav::models {

namespace gemm_detail {

// res (column-major rows × cols, stride res_stride) += lhs · rhs.
template <typename S, int LhsOrder, int RhsOrder>
void ColMajorProduct(Eigen::Index rows, Eigen::Index cols, Eigen::Index depth, const S* lhs_data,
                     Eigen::Index lhs_stride, const S* rhs_data, Eigen::Index rhs_stride, S* res_data,
                     Eigen::Index res_stride) {
  namespace ei = Eigen::internal;
  using Index = Eigen::Index;
  using Traits = ei::gebp_traits<S, S>;
  using LhsMapper = ei::const_blas_data_mapper<S, Index, LhsOrder>;
  using RhsMapper = ei::const_blas_data_mapper<S, Index, RhsOrder>;
  using ResMapper = ei::blas_data_mapper<S, Index, Eigen::ColMajor, Eigen::Unaligned, 1>;
  LhsMapper lhs(lhs_data, lhs_stride);
  RhsMapper rhs(rhs_data, rhs_stride);
  ResMapper res(res_data, res_stride);
  ei::gemm_blocking_space<Eigen::ColMajor, S, S, Eigen::Dynamic, Eigen::Dynamic, Eigen::Dynamic, 1, false> blocking(
      rows, cols, depth, 1, true);
  blocking.allocateAll();
  const Index kc = blocking.kc(), mc = std::min(rows, blocking.mc()), nc = std::min(cols, blocking.nc());
  ei::gemm_pack_lhs<S, Index, LhsMapper, Traits::mr, Traits::LhsProgress, typename Traits::LhsPacket4Packing, LhsOrder>
      pack_lhs;
  ei::gemm_pack_rhs<S, Index, RhsMapper, Traits::nr, RhsOrder> pack_rhs;
  ei::gebp_kernel<S, S, Index, ResMapper, Traits::mr, Traits::nr, false, false> gebp;
  S* block_a = blocking.blockA();
  S* block_b = blocking.blockB();
  // op(B)'s one block serves every block of rows when it holds all of it.
  const bool pack_rhs_once = mc != rows && kc == depth && nc == cols;
  for (Index i2 = 0; i2 < rows; i2 += mc) {
    const Index m = std::min(i2 + mc, rows) - i2;
    for (Index k2 = 0; k2 < depth; k2 += kc) {
      const Index k = std::min(k2 + kc, depth) - k2;
      pack_lhs(block_a, lhs.getSubMapper(i2, k2), k, m);
      for (Index j2 = 0; j2 < cols; j2 += nc) {
        const Index n = std::min(j2 + nc, cols) - j2;
        if (!pack_rhs_once || i2 == 0) pack_rhs(block_b, rhs.getSubMapper(k2, j2), k, n);
        gebp(res.getSubMapper(i2, j2), block_a, block_b, m, k, n, S(1));
      }
    }
  }
}

}  // namespace gemm_detail

// Products of fewer multiply-adds than this stay Eigen expressions (so
// OpenBLAS): the driver allocates its blocks per call.
constexpr Eigen::Index kOwnGemmMinMacs = Eigen::Index(1) << 18;

// C (M × N, row-major, leading dimension ldc) = op(A) · op(B), or += with
// `accumulate`. op(A) is M × K: A row-major M × K (lda), or with a_trans A
// is K × M and op(A) = A^T; op(B) is K × N likewise (b_trans: B is N × K).
// GemmReference() is the same product as Eigen expressions.
template <typename S>
void GemmReference(Eigen::Index M, Eigen::Index N, Eigen::Index K, const S* A, Eigen::Index lda, bool a_trans,
                   const S* B, Eigen::Index ldb, bool b_trans, S* C, Eigen::Index ldc, bool accumulate) {
  using RM = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using CMap = Eigen::Map<const RM, 0, Eigen::OuterStride<>>;
  Eigen::Map<RM, 0, Eigen::OuterStride<>> c(C, M, N, Eigen::OuterStride<>(ldc));
  const CMap a(A, a_trans ? K : M, a_trans ? M : K, Eigen::OuterStride<>(lda));
  const CMap b(B, b_trans ? N : K, b_trans ? K : N, Eigen::OuterStride<>(ldb));
  if (!accumulate) c.setZero();
  if (a_trans && b_trans)
    c.noalias() += a.transpose() * b.transpose();
  else if (a_trans)
    c.noalias() += a.transpose() * b;
  else if (b_trans)
    c.noalias() += a * b.transpose();
  else
    c.noalias() += a * b;
}

template <typename S>
void Gemm(Eigen::Index M, Eigen::Index N, Eigen::Index K, const S* A, Eigen::Index lda, bool a_trans, const S* B,
          Eigen::Index ldb, bool b_trans, S* C, Eigen::Index ldc, bool accumulate) {
  if (M * N * K < kOwnGemmMinMacs) return GemmReference(M, N, K, A, lda, a_trans, B, ldb, b_trans, C, ldc, accumulate);
  if (!accumulate)  // (an empty product is below the cutoff)
    for (Eigen::Index i = 0; i < M; ++i) std::fill(C + i * ldc, C + i * ldc + N, S(0));
  // C^T (N × M, column-major, stride ldc) += op(B)^T (N × K) · op(A)^T (K × M).
  // op(B)^T(n, k) is B[k·ldb + n] (column-major) or, with b_trans, B[n·ldb + k]
  // (row-major); op(A)^T(k, m) is A[m·lda + k] (column-major) or A[k·lda + m].
  using namespace gemm_detail;
  constexpr int kCol = Eigen::ColMajor, kRow = Eigen::RowMajor;
  if (!b_trans && !a_trans) ColMajorProduct<S, kCol, kCol>(N, M, K, B, ldb, A, lda, C, ldc);
  if (!b_trans && a_trans) ColMajorProduct<S, kCol, kRow>(N, M, K, B, ldb, A, lda, C, ldc);
  if (b_trans && !a_trans) ColMajorProduct<S, kRow, kCol>(N, M, K, B, ldb, A, lda, C, ldc);
  if (b_trans && a_trans) ColMajorProduct<S, kRow, kRow>(N, M, K, B, ldb, A, lda, C, ldc);
}

}  // namespace zsnav::models
