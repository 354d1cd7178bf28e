#include "models/nn/bf16_gemm.h"

#include <algorithm>

#include "pipeline/check.h"

#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace zsnav::models::bf16 {

namespace {

inline uint32_t Pair(float lo, float hi) { return uint32_t(FromFloat(lo)) | (uint32_t(FromFloat(hi)) << 16); }

// Blocking: kQBlock words (2·kQBlock of k) of a panel (16 KB) stay in L1
// while kRowGroup rows of A (72 KB) stay in L2; kRows rows × 32 columns of
// C are 24 accumulator registers.
constexpr int kQBlock = 128, kRowGroup = 144, kRows = 12;

#if defined(__x86_64__)
#define ZSNAV_BF16_TARGET __attribute__((target("avx512f,avx512bw,avx512vl,avx512bf16")))

// R rows of C (nc ≤ 32 columns) += R rows of A (qb words) · a panel's qb
// rows; prefetches `next` (the same rows of the next panel) unless null.
template <int R>
ZSNAV_BF16_TARGET void Block(const uint32_t* a, int64_t lda, int qb, const uint32_t* bp, float* c, int64_t ldc, int nc,
                             const uint32_t* next) {
  __m512 lo[R], hi[R];
#pragma GCC unroll 16
  for (int r = 0; r < R; ++r) lo[r] = _mm512_setzero_ps(), hi[r] = _mm512_setzero_ps();
  for (int q = 0; q < qb; ++q) {
    const uint32_t* b = bp + size_t(q) * Panels::kPanel;
    if (next) {
      _mm_prefetch(reinterpret_cast<const char*>(next + size_t(q) * Panels::kPanel), _MM_HINT_T1);
      _mm_prefetch(reinterpret_cast<const char*>(next + size_t(q) * Panels::kPanel + 16), _MM_HINT_T1);
    }
    const __m512bh b0 = (__m512bh)_mm512_loadu_si512(b), b1 = (__m512bh)_mm512_loadu_si512(b + 16);
#pragma GCC unroll 16
    for (int r = 0; r < R; ++r) {
      const __m512bh av = (__m512bh)_mm512_set1_epi32(int(a[r * lda + q]));
      lo[r] = _mm512_dpbf16_ps(lo[r], av, b0);
      hi[r] = _mm512_dpbf16_ps(hi[r], av, b1);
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
}

// The rows left over (r < kRows), each count its own kernel.
template <int R>
ZSNAV_BF16_TARGET void Tail(int r, const uint32_t* a, int64_t lda, int qb, const uint32_t* bp, float* c, int64_t ldc,
                            int nc, const uint32_t* next) {
  if constexpr (R > 0) {
    if (r == R) return Block<R>(a, lda, qb, bp, c, ldc, nc, next);
    Tail<R - 1>(r, a, lda, qb, bp, c, ldc, nc, next);
  }
}

ZSNAV_BF16_TARGET void MultiplyAvx512(const Rows& a, const Panels& v, float* c, int64_t ldc) {
  const int64_t lda = a.k2;
  for (int q0 = 0; q0 < a.k2; q0 += kQBlock) {
    const int qb = std::min(kQBlock, a.k2 - q0);
    for (int i0 = 0; i0 < a.m; i0 += kRowGroup) {
      const int mg = std::min(kRowGroup, a.m - i0);
      for (int p = 0; p < v.panels; ++p) {
        const uint32_t* bp = v.data.data() + (size_t(p) * size_t(v.k2) + size_t(q0)) * Panels::kPanel;
        const int j0 = p * Panels::kPanel, nc = std::min(Panels::kPanel, v.n - j0);
        // The first row block prefetches the next panel's block into L2.
        const uint32_t* next = p + 1 < v.panels ? bp + size_t(v.k2) * Panels::kPanel : nullptr;
        const uint32_t* ai = a.data.data() + size_t(i0) * size_t(lda) + size_t(q0);
        float* ci = c + i0 * ldc + j0;
        int i = 0;
        for (; i + kRows <= mg; i += kRows, next = nullptr)
          Block<kRows>(ai + i * lda, lda, qb, bp, ci + i * ldc, ldc, nc, next);
        if (i < mg) Tail<kRows - 1>(mg - i, ai + i * lda, lda, qb, bp, ci + i * ldc, ldc, nc, next);
      }
    }
  }
}
#endif

// The kernel's arithmetic in plain C++: exact products, float sums.
void MultiplyPortable(const Rows& a, const Panels& v, float* c, int64_t ldc) {
  for (int i = 0; i < a.m; ++i)
    for (int j = 0; j < v.n; ++j) {
      float s = 0;
      for (int q = 0; q < a.k; ++q) s += a.at(i, q) * v.at(j, q);
      c[i * ldc + j] += s;
    }
}

}  // namespace

bool Supported() {
#if defined(__x86_64__)
  static const bool ok = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
                         __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bf16");
  return ok;
#else
  return false;
#endif
}

void Rows::Pack(const float* src, int64_t ld, int rows, int cols, bool transposed) {
  m = rows, k = cols, k2 = (cols + 1) / 2;
  data.resize(size_t(m) * size_t(k2));
  if (!transposed) {
    for (int i = 0; i < m; ++i) {
      const float* s = src + i * ld;
      uint32_t* d = data.data() + size_t(i) * size_t(k2);
      for (int q = 0; q < k / 2; ++q) d[q] = Pair(s[2 * q], s[2 * q + 1]);
      if (k & 1) d[k2 - 1] = Pair(s[k - 1], 0.0f);
    }
    return;
  }
  // A(i, j) = src[j·ld + i]: tiles of 64 rows of A, so that the writes
  // (stride k2) stay in cache while the reads run along src's rows.
  for (int i0 = 0; i0 < m; i0 += 64) {
    const int ib = std::min(64, m - i0);
    for (int q = 0; q < k2; ++q) {
      const float* s0 = src + int64_t(2 * q) * ld + i0;
      const float* s1 = 2 * q + 1 < k ? s0 + ld : nullptr;
      for (int i = 0; i < ib; ++i) data[size_t(i0 + i) * size_t(k2) + size_t(q)] = Pair(s0[i], s1 ? s1[i] : 0.0f);
    }
  }
}

void Panels::Pack(const float* src, int64_t ld, int rows, int cols, bool transposed) {
  n = rows, k = cols, k2 = (cols + 1) / 2, panels = (rows + kPanel - 1) / kPanel;
  data.assign(size_t(panels) * size_t(k2) * kPanel, 0u);
  for (int p = 0; p < panels; ++p) {
    uint32_t* d = data.data() + size_t(p) * size_t(k2) * kPanel;
    const int nc = std::min(kPanel, n - p * kPanel);
    if (!transposed) {  // V(i, j) = src[i·ld + j]: along each row of V
      for (int c = 0; c < nc; ++c) {
        const float* s = src + int64_t(p * kPanel + c) * ld;
        for (int q = 0; q < k / 2; ++q) d[size_t(q) * kPanel + size_t(c)] = Pair(s[2 * q], s[2 * q + 1]);
        if (k & 1) d[size_t(k2 - 1) * kPanel + size_t(c)] = Pair(s[k - 1], 0.0f);
      }
    } else {  // V(i, j) = src[j·ld + i]: along src's rows
      for (int q = 0; q < k2; ++q) {
        const float* s0 = src + int64_t(2 * q) * ld + p * kPanel;
        const float* s1 = 2 * q + 1 < k ? s0 + ld : nullptr;
        for (int c = 0; c < nc; ++c) d[size_t(q) * kPanel + size_t(c)] = Pair(s0[c], s1 ? s1[c] : 0.0f);
      }
    }
  }
}

void Multiply(const Rows& a, const Panels& v, float* c, int64_t ldc, bool accumulate) {
  ZSNAV_CHECK_EQ(a.k, v.k) << "bf16::Multiply(): inner widths";
  if (!accumulate)
    for (int i = 0; i < a.m; ++i) std::fill(c + i * ldc, c + i * ldc + v.n, 0.0f);
#if defined(__x86_64__)
  if (Supported()) return MultiplyAvx512(a, v, c, ldc);
#endif
  MultiplyPortable(a, v, c, ldc);
}

void MultiplyReference(const Rows& a, const Panels& v, float* c, int64_t ldc, bool accumulate) {
  ZSNAV_CHECK_EQ(a.k, v.k) << "bf16::MultiplyReference(): inner widths";
  for (int i = 0; i < a.m; ++i)
    for (int j = 0; j < v.n; ++j) {
      double s = 0;
      for (int q = 0; q < a.k; ++q) s += double(a.at(i, q)) * double(v.at(j, q));
      c[i * ldc + j] = accumulate ? float(double(c[i * ldc + j]) + s) : float(s);
    }
}

}  // namespace zsnav::models::bf16
