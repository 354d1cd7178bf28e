// The bfloat16 products (models/nn/bf16_gemm.h) against their slow
// reference, and the LSTM's bf16 path against its float32 path.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "models/nn/bf16_gemm.h"
#include "models/nn/lstm.h"

namespace zsnav::models {
namespace {

Mat<float> Random(int rows, int cols, uint64_t seed) {
  pipeline::Rng rng(seed);
  Mat<float> m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = float(rng.Uniform(-1, 1));
  return m;
}

float Rounded(float f) { return bf16::ToFloat(bf16::FromFloat(f)); }

TEST(Bf16, RoundsToNearestEven) {
  EXPECT_EQ(bf16::FromFloat(1.0f), 0x3F80);
  EXPECT_EQ(bf16::FromFloat(-2.0f), 0xC000);
  EXPECT_EQ(bf16::FromFloat(0.0f), 0x0000);
  // bf16 keeps 7 mantissa bits: the spacing at 1 is 2^-7.
  EXPECT_EQ(bf16::FromFloat(1.0f + std::ldexp(1.0f, -8)), 0x3F80);                          // half way, to even (down)
  EXPECT_EQ(bf16::FromFloat(1.0f + 3 * std::ldexp(1.0f, -8)), 0x3F82);                      // half way, to even (up)
  EXPECT_EQ(bf16::FromFloat(1.0f + std::ldexp(1.0f, -8) + std::ldexp(1.0f, -20)), 0x3F81);  // above half
  EXPECT_EQ(bf16::FromFloat(std::numeric_limits<float>::infinity()), 0x7F80);
  EXPECT_EQ(bf16::FromFloat(std::numeric_limits<float>::max()), 0x7F80);  // rounds up to infinity
  const uint16_t nan = bf16::FromFloat(std::numeric_limits<float>::quiet_NaN());
  EXPECT_TRUE(std::isnan(bf16::ToFloat(nan)));
  // A NaN whose payload is only in the low bits stays a NaN.
  const uint32_t low = 0x7F800001u;
  float f;
  std::memcpy(&f, &low, 4);
  EXPECT_TRUE(std::isnan(bf16::ToFloat(bf16::FromFloat(f))));
  EXPECT_EQ(bf16::ToFloat(0x3F80), 1.0f);
  for (float v : {0.3f, -17.25f, 1e-3f, 6.5e4f}) EXPECT_LE(std::abs(Rounded(v) - v), std::abs(v) * 0.0040f) << v;
}

// Both packings hold the rounded values, from the matrix and from its
// transpose, with zeros beyond K (odd K) and beyond N (the last panel).
TEST(Bf16, PackingsHoldTheRoundedValuesAndZeroPadding) {
  for (auto [rows, cols] : {std::pair{5, 7}, std::pair{33, 64}, std::pair{70, 9}}) {
    const Mat<float> s = Random(rows, cols + 3, 1);  // ld = cols + 3
    const Mat<float> t = Random(cols, rows + 2, 2);  // its transpose's source, ld = rows + 2
    bf16::Rows a, at;
    a.Pack(s.data(), s.cols(), rows, cols, false);
    at.Pack(t.data(), t.cols(), rows, cols, true);
    bf16::Panels v, vt;
    v.Pack(s.data(), s.cols(), rows, cols, false);
    vt.Pack(t.data(), t.cols(), rows, cols, true);
    EXPECT_EQ(a.k2, (cols + 1) / 2);
    EXPECT_EQ(v.panels, (rows + 31) / 32);
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < cols; ++j) {
        ASSERT_EQ(a.at(i, j), Rounded(s(i, j)));
        ASSERT_EQ(v.at(i, j), Rounded(s(i, j)));
        ASSERT_EQ(at.at(i, j), Rounded(t(j, i)));
        ASSERT_EQ(vt.at(i, j), Rounded(t(j, i)));
      }
    if (cols & 1)
      for (int i = 0; i < rows; ++i) {
        EXPECT_EQ(a.at(i, cols), 0.0f);
        EXPECT_EQ(v.at(i, cols), 0.0f);
      }
    for (int i = rows; i < v.panels * 32; ++i)
      for (int j = 0; j < cols; ++j) {
        ASSERT_EQ(v.at(i, j), 0.0f);
        ASSERT_EQ(vt.at(i, j), 0.0f);
      }
  }
}

// The product against the double-sum reference of the same bf16 values:
// every tail of rows below the 12-row kernel and the 144-row groups,
// widths off the 32-column panels, depths off the 256-deep blocks, odd K,
// = and +=, and a leading dimension wider than N (nothing written there).
TEST(Bf16, ProductMatchesTheReferenceAtEveryTail) {
  std::printf("bf16 kernel: %s\n", bf16::Supported() ? "AVX512_BF16" : "portable C++");
  for (auto [n, k] : {std::pair{70, 600}, std::pair{32, 256}, std::pair{5, 33}, std::pair{40, 1}, std::pair{96, 257}}) {
    const Mat<float> w = Random(n, k, 11);
    bf16::Panels v;
    v.Pack(w.data(), w.cols(), n, k, false);
    for (int m : {1, 4, 11, 12, 13, 25, 150, 300}) {
      const Mat<float> x = Random(m, k, 12);
      bf16::Rows a;
      a.Pack(x.data(), x.cols(), m, k, false);
      for (bool acc : {false, true}) {
        Mat<float> got = Random(m, n + 5, 13), want = got;
        const Mat<float> before = got;
        bf16::Multiply(a, v, got.data(), got.cols(), acc);
        bf16::MultiplyReference(a, v, want.data(), want.cols(), acc);
        for (int i = 0; i < m; ++i)
          for (int j = 0; j < n + 5; ++j) {
            if (j >= n) {
              ASSERT_EQ(got(i, j), before(i, j)) << "wrote beyond the output width";
              continue;
            }
            double scale = acc ? std::abs(before(i, j)) : 0.0;
            for (int q = 0; q < k; ++q) scale += std::abs(double(a.at(i, q)) * double(v.at(j, q)));
            ASSERT_LE(std::abs(double(got(i, j)) - double(want(i, j))), 1e-5 * (scale + 1))
                << "n " << n << " k " << k << " m " << m << " acc " << acc << " at " << i << "," << j;
          }
      }
    }
  }
}

// The LSTM's bf16 path (forward, dW_ih, dX) stays within bf16's precision
// of the float32 path, and differs from it (so it ran), when the CPU has
// AVX512_BF16; W_hh's gradient is float32 in both.
TEST(Bf16, LstmBf16PathIsCloseToFloat32) {
  pipeline::Rng rng(5);
  LSTMCell<float> cell(300, 40, &rng);
  const int B = 6, T = 4;
  std::vector<Mat<float>> xs, dh_out;
  for (int t = 0; t < T; ++t) xs.push_back(Random(B, 300, 10 + t)), dh_out.push_back(Random(B, 40, 20 + t));
  struct Out {
    Mat<float> h, gih, ghh, dx0;
  };
  auto run = [&](bool half) {
    LSTMCell<float> l = cell;
    l.bf16_gemm = half;
    l.w_ih.grad.setZero(), l.w_hh.grad.setZero(), l.b_ih.grad.setZero(), l.b_hh.grad.setZero();
    LSTMCell<float>::Packed wt;
    l.Pack(&wt);
    EXPECT_EQ(wt.bf16_gemm, half);
    Mat<float> h = Mat<float>::Zero(B, 40), c = h, hn, cn;
    std::vector<LSTMCell<float>::Cache> caches(T);
    for (int t = 0; t < T; ++t) {
      l.Forward(xs[size_t(t)], h, c, &hn, &cn, &caches[size_t(t)], &wt);
      h = hn, c = cn;
    }
    std::vector<Mat<float>> dxs;
    Mat<float> dh0, dc0, zero = Mat<float>::Zero(B, 40);
    l.BackwardSequence(caches, dh_out, zero, zero, &dxs, &dh0, &dc0, nullptr, &wt);
    return Out{h, l.w_ih.grad, l.w_hh.grad, dxs[0]};
  };
  const Out f = run(false), b = run(true);
  auto rel = [](const Mat<float>& x, const Mat<float>& y) {
    return double((x - y).cwiseAbs().maxCoeff()) / std::max(1e-12, double(y.cwiseAbs().maxCoeff()));
  };
  EXPECT_LT(rel(b.h, f.h), 2e-2);
  EXPECT_LT(rel(b.gih, f.gih), 2e-2);
  EXPECT_LT(rel(b.ghh, f.ghh), 2e-2);
  EXPECT_LT(rel(b.dx0, f.dx0), 2e-2);
  EXPECT_GT(rel(b.gih, f.gih), 0.0) << "the bf16 path did not run";
  EXPECT_GT(rel(b.h, f.h), 0.0) << "the bf16 forward did not run";
}

}  // namespace
}  // namespace zsnav::models
