// bfloat16 matrix products with float32 accumulation (mixed precision, as
// PyTorch's autocast to bf16 on CPUs and GPUs): C (M×N) = A (M×K) · V^T,
// V (N×K), both operands rounded to bf16 (round to nearest even), each
// product exact in float32 and summed in float32. On a CPU with
// AVX512_BF16 one VDPBF16PS does 16 lanes × 2 multiply-adds, twice the work
// of a float32 FMA, and the operands take half the memory.
//
// Written here because no library we can install does it: Debian 12's
// OpenBLAS (0.3.21) is built without its sbgemm (BUILD_BFLOAT16), and
// Eigen's bfloat16 products convert to float32 first. The AVX512_BF16 kernel
// is chosen at run time (Supported()); elsewhere Multiply() runs the same
// arithmetic in plain C++ (correct, tested, slow: callers ask Supported()).
// MultiplyReference() is the slow reference the kernel is tested against:
// the same bf16 values, summed in double.
//
// Layouts (words are uint32, each a pair of bf16 values, the lower k first):
//   Rows    A as M rows of k2 = ⌈K/2⌉ words: word q of row m holds
//           A(m, 2q), A(m, 2q+1) (zero beyond K).
//   Panels  V in panels of kPanel = 32 of its rows (C's columns); panel p is
//           k2 rows of 32 words, [q][c] = V(32p + c, 2q), V(32p + c, 2q+1)
//           (zero beyond N and K).
// Each is packed from a row-major float matrix or from its transpose
// (`transposed`: A(m, k) = src[k·ld + m], V(n, k) = src[k·ld + n]), so that
// x·W^T, dY·W and dY^T·X all take this one form without a float copy.
#pragma once

#include <cstdint>
#include <cstring>
#include <vector>

namespace zsnav::models::bf16 {

// This CPU runs AVX512_BF16 (and AVX512F/BW), so Multiply() is vectorised.
bool Supported();

// float → bf16, round to nearest even (NaN stays a quiet NaN); and back.
inline uint16_t FromFloat(float f) {
  uint32_t u;
  std::memcpy(&u, &f, 4);
  if ((u & 0x7FFFFFFFu) > 0x7F800000u) return uint16_t((u >> 16) | 0x0040u);
  u += 0x7FFFu + ((u >> 16) & 1u);
  return uint16_t(u >> 16);
}
inline float ToFloat(uint16_t h) {
  const uint32_t u = uint32_t(h) << 16;
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}

struct Rows {
  int m = 0, k = 0, k2 = 0;
  std::vector<uint32_t> data;
  void Pack(const float* src, int64_t ld, int m, int k, bool transposed);
  float at(int i, int j) const {
    return ToFloat(uint16_t(data[size_t(i) * size_t(k2) + size_t(j / 2)] >> (16 * (j & 1))));
  }
};

struct Panels {
  static constexpr int kPanel = 32;
  int n = 0, k = 0, k2 = 0, panels = 0;
  std::vector<uint32_t> data;
  void Pack(const float* src, int64_t ld, int n, int k, bool transposed);
  float at(int i, int j) const {
    const size_t w = (size_t(i / kPanel) * size_t(k2) + size_t(j / 2)) * kPanel + size_t(i % kPanel);
    return ToFloat(uint16_t(data[w] >> (16 * (j & 1))));
  }
};

// C (a.m × v.n, leading dimension ldc) = A · V^T, or += when `accumulate`.
void Multiply(const Rows& a, const Panels& v, float* c, int64_t ldc, bool accumulate);
// The same product of the same bf16 values, summed in double (C = or +=).
void MultiplyReference(const Rows& a, const Panels& v, float* c, int64_t ldc, bool accumulate);

}  // namespace zsnav::models::bf16
