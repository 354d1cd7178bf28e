// C = A · W^T for a weight W that stays fixed over many products of few
// rows: the A3C forward multiplies 64 environments' LSTM inputs by the same
// 3136×2048 W_ih at each of a rollout's 20 steps. A BLAS call repacks W at
// every call (measured: OpenBLAS's packing copy was 15% of the trainer's
// time, its kernel 55%), and no BLAS we can install takes a pre-packed
// operand (MKL's sgemm_pack is not in Debian's OpenBLAS), so this packs W
// once per weight version and runs a register-blocked AVX-512 kernel over
// the packed panels. Without AVX-512 the same loops run in plain C++
// (correct, and tested, but slower than a BLAS: users check kVectorized).
//
// Packed layout: W (N×K, row-major, as PyTorch's Linear and LSTMCell hold
// it) in panels of kPanel = 32 output columns; panel p is K rows of 32
// floats, [k][c] = W(32p + c, k), zero beyond N. Products are over k in
// blocks of kKBlock, so a panel's block and A's rows stay in L2.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <vector>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include "models/nn/tensor.h"

namespace zsnav::models {

class PackedWeight {
 public:
  static constexpr int kPanel = 32, kKBlock = 512, kRows = 12;
#if defined(__AVX512F__)
  static constexpr bool kVectorized = true;
#else
  static constexpr bool kVectorized = false;
#endif

  PackedWeight() = default;
  // Packs W (N×K row-major).
  explicit PackedWeight(const Mat<float>& w) { Pack(w); }
  void Pack(const Mat<float>& w) {
    n_ = int(w.rows()), k_ = int(w.cols());
    panels_ = (n_ + kPanel - 1) / kPanel;
    data_.assign(size_t(panels_) * size_t(k_) * kPanel, 0.0f);
    // 32×32 tiles: a tile of W transposed is 32 consecutive panel rows.
    for (int p = 0; p < panels_; ++p) {
      float* dst = data_.data() + size_t(p) * size_t(k_) * kPanel;
      const int nc = std::min(kPanel, n_ - p * kPanel);
      for (int k0 = 0; k0 < k_; k0 += kPanel) {
        const int kb = std::min(kPanel, k_ - k0);
        Eigen::Map<Mat<float>> tile(dst + size_t(k0) * kPanel, kb, kPanel);
        tile.leftCols(nc) = w.block(p * kPanel, k0, nc, kb).transpose();
      }
    }
  }
  int rows() const { return n_; }  // N, W's output width
  int cols() const { return k_; }  // K

  // C (M×N, leading dimension ldc) = A (M×K, leading dimension lda) · W^T,
  // or += when `accumulate`.
  void Multiply(const float* a, int64_t lda, int m, float* c, int64_t ldc, bool accumulate) const {
    if (!accumulate)
      for (int i = 0; i < m; ++i) std::memset(c + i * ldc, 0, sizeof(float) * size_t(n_));
    for (int k0 = 0; k0 < k_; k0 += kKBlock) {
      const int kb = std::min(kKBlock, k_ - k0);
      for (int p = 0; p < panels_; ++p) {
        const float* bp = data_.data() + (size_t(p) * size_t(k_) + size_t(k0)) * kPanel;
        const int j0 = p * kPanel, nc = std::min(kPanel, n_ - j0);
        int i = 0;
        // The first row block also prefetches the next panel's block into L2
        // (two workers' weights do not fit in L3 together, so it comes
        // from memory).
        const float* next = p + 1 < panels_ ? bp + size_t(k_) * kPanel : nullptr;
        for (; i + kRows <= m; i += kRows, next = nullptr)
          Block<kRows>(a + i * lda + k0, lda, kb, bp, c + i * ldc + j0, ldc, nc, next);
        if (i < m) Tail<kRows - 1>(m - i, a + i * lda + k0, lda, kb, bp, c + i * ldc + j0, ldc, nc, next);
      }
    }
  }
  // Eigen front: y (resized to x.rows() × N) = x W^T, or += (y sized).
  void Multiply(const Mat<float>& x, Mat<float>* y, bool accumulate) const {
    ZSNAV_CHECK_EQ(x.cols(), k_) << "PackedWeight::Multiply(): input width";
    if (!accumulate) y->resize(x.rows(), n_);
    ZSNAV_CHECK(y->rows() == x.rows() && y->cols() == n_) << "PackedWeight::Multiply(): output shape";
    Multiply(x.data(), x.cols(), int(x.rows()), y->data(), y->cols(), accumulate);
  }

 private:
  // The rows left over (r < kRows), each count its own kernel.
  template <int R>
  static void Tail(int r, const float* a, int64_t lda, int kb, const float* bp, float* c, int64_t ldc, int nc,
                   const float* next) {
    if constexpr (R > 0) {
      if (r == R) return Block<R>(a, lda, kb, bp, c, ldc, nc, next);
      Tail<R - 1>(r, a, lda, kb, bp, c, ldc, nc, next);
    }
  }
  // R rows of C (nc ≤ 32 of its columns) += R rows of A (kb of k) · the
  // panel's kb rows; prefetches `next` (the same rows of the next panel)
  // when it is not null.
  template <int R>
  static void Block(const float* a, int64_t lda, int kb, const float* bp, float* c, int64_t ldc, int nc,
                    const float* next) {
#if defined(__AVX512F__)
    __m512 lo[R], hi[R];
#pragma GCC unroll 16
    for (int r = 0; r < R; ++r) lo[r] = _mm512_setzero_ps(), hi[r] = _mm512_setzero_ps();
    for (int k = 0; k < kb; ++k) {
      if (next) {
        _mm_prefetch(reinterpret_cast<const char*>(next + size_t(k) * kPanel), _MM_HINT_T1);
        _mm_prefetch(reinterpret_cast<const char*>(next + size_t(k) * kPanel + 16), _MM_HINT_T1);
      }
      const __m512 b0 = _mm512_loadu_ps(bp + size_t(k) * kPanel), b1 = _mm512_loadu_ps(bp + size_t(k) * kPanel + 16);
#pragma GCC unroll 16
      for (int r = 0; r < R; ++r) {
        const __m512 av = _mm512_set1_ps(a[r * lda + k]);
        lo[r] = _mm512_fmadd_ps(av, b0, lo[r]);
        hi[r] = _mm512_fmadd_ps(av, b1, hi[r]);
      }
    }
    const __mmask16 mlo = nc >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << nc) - 1u);
    const __mmask16 mhi = nc >= 32 ? __mmask16(0xFFFF) : nc <= 16 ? __mmask16(0) : __mmask16((1u << (nc - 16)) - 1u);
#pragma GCC unroll 16
    for (int r = 0; r < R; ++r) {
      float* cr = c + r * ldc;
      _mm512_mask_storeu_ps(cr, mlo, _mm512_add_ps(_mm512_maskz_loadu_ps(mlo, cr), lo[r]));
      _mm512_mask_storeu_ps(cr + 16, mhi, _mm512_add_ps(_mm512_maskz_loadu_ps(mhi, cr + 16), hi[r]));
    }
#else
    float acc[R][kPanel] = {};
    for (int k = 0; k < kb; ++k) {
      const float* b = bp + size_t(k) * kPanel;
      for (int r = 0; r < R; ++r) {
        const float av = a[r * lda + k];
        for (int q = 0; q < kPanel; ++q) acc[r][q] += av * b[q];
      }
    }
    for (int r = 0; r < R; ++r)
      for (int q = 0; q < nc; ++q) c[r * ldc + q] += acc[r][q];
#endif
  }

  int n_ = 0, k_ = 0, panels_ = 0;
  std::vector<float> data_;
};

}  // namespace zsnav::models
