// Gradient checks of every module and loss of the NN core (label
// gradcheck), the checker's own failure on a wrong backward, fast paths
// against slow references, optimizers, fast weights, checkpoints.
#include <gtest/gtest.h>

#include <array>

#include "models/checkpoint.h"
#include "models/nn/conv.h"
#include "models/nn/gcn.h"
#include "models/nn/layers.h"
#include "models/nn/losses.h"
#include "models/nn/lstm.h"
#include "models/nn/optim.h"
#include "models/nn/packed_gemm.h"
#include "tests/support/grad_check.h"
#include "tests/support/tiny_world.h"

namespace zsnav::models {
namespace {

using testing::GradCheck;
using testing::GradCheckEntry;
using testing::GradCheckOptions;
using testing::RandomMat;
using M = Mat<double>;

double Dot(const M& a, const M& b) { return (a.array() * b.array()).sum(); }

// Checks a module with one input: L = <r, f(x)>.
template <typename Module>
void CheckModule(Module* m, M x, const char* what, GradCheckOptions o = {}) {
  M y;
  m->Forward(x, &y, nullptr);
  const M r = RandomMat(int(y.rows()), int(y.cols()), 99);
  M dx;
  std::vector<GradCheckEntry> entries{{"x", &x, &dx}};
  for (auto* p : CollectParams<double>(m)) entries.push_back({p->name, &p->value, &p->grad});
  auto loss = [&] {
    M out;
    m->Forward(x, &out, nullptr);
    return Dot(out, r);
  };
  auto grads = [&] {
    ZeroGrad<double>(m);
    typename Module::Cache c;
    M out;
    m->Forward(x, &out, &c);
    // Forward with and without a cache gives the same output.
    M out2;
    m->Forward(x, &out2, nullptr);
    EXPECT_EQ(out, out2);
    m->Backward(r, c, &dx);
  };
  auto rep = GradCheck(o).Check(entries, loss, grads);
  EXPECT_TRUE(rep.ok) << what << "\n" << rep.table;
  EXPECT_GT(rep.checked, 10) << what;
  std::printf("%-14s checked %4d entries, %d kinks skipped, mean asymmetry %.2e, max abs err %.2e\n", what, rep.checked,
              rep.kinks, rep.mean_asymmetry, rep.max_abs_err);
}

extern "C" int openblas_get_num_threads();

// Every Eigen product runs through OpenBLAS (EIGEN_USE_BLAS) on the calling
// thread (models/nn/blas.cc); the shapes and layouts zsnav uses (row-major,
// row blocks, either operand transposed, +=, products with a vector) match
// a plain loop in double.
template <typename S>
void CheckProductsAgainstALoop() {
  using MS = Mat<S>;
  auto loop = [](const MS& a, const MS& b) {
    Eigen::MatrixXd c = Eigen::MatrixXd::Zero(a.rows(), b.cols());
    for (Eigen::Index i = 0; i < a.rows(); ++i)
      for (Eigen::Index k = 0; k < a.cols(); ++k)
        for (Eigen::Index j = 0; j < b.cols(); ++j) c(i, j) += double(a(i, k)) * double(b(k, j));
    return c;
  };
  const double tol = sizeof(S) == 4 ? 1e-4 : 1e-12;
  auto close = [&](const MS& got, const Eigen::MatrixXd& want, const char* what) {
    ASSERT_EQ(got.rows(), want.rows()) << what;
    ASSERT_EQ(got.cols(), want.cols()) << what;
    const double err = (got.template cast<double>() - want).cwiseAbs().maxCoeff();
    EXPECT_LT(err, tol * std::max(1.0, want.cwiseAbs().maxCoeff())) << what;
  };
  const MS x = RandomMat(70, 300, 1).cast<S>(), w = RandomMat(200, 300, 2).cast<S>();
  const MS g = RandomMat(70, 200, 3).cast<S>(), h = RandomMat(200, 40, 4).cast<S>();
  MS y(70, 200);
  y.noalias() = x * w.transpose();  // the forward: x W^T
  close(y, loop(x, w.transpose()), "x W^T");
  MS dw = MS::Ones(200, 300);
  dw.noalias() += g.transpose() * x;  // the weight gradient: += dy^T x
  close(dw, loop(g.transpose(), x) + Eigen::MatrixXd::Ones(200, 300), "+= dy^T x");
  MS dx = g * w;  // the input gradient: dy W
  close(dx, loop(g, w), "dy W");
  MS rows(30, 40);
  rows.noalias() = g.middleRows(20, 30) * h;  // a row block of a row-major matrix
  close(rows, loop(g.middleRows(20, 30), h), "block x B");
  MS v = x.row(5) * w.transpose();  // a row vector times a matrix (gemv)
  close(v, loop(x.row(5), w.transpose()), "row vector");
}

// Gemm (Eigen's own kernels under zsnav's driver; Conv2d and Linear) and
// its reference (Eigen expressions, so OpenBLAS) against a loop in double:
// every transposition, = and +=, leading dimensions wider than the
// operands, sizes on both sides of kOwnGemmMinMacs and blocks that do not
// divide the kernels' panels.
template <typename S>
void CheckGemmAgainstALoop() {
  const double tol = sizeof(S) == 4 ? 2e-5 : 1e-13;
  int own = 0;
  for (const auto& mnk : {std::array<int, 3>{3, 5, 7}, std::array<int, 3>{70, 130, 33},
                          std::array<int, 3>{17, 300, 129}, std::array<int, 3>{129, 40, 100}})
    for (int at = 0; at < 2; ++at)
      for (int bt = 0; bt < 2; ++bt)
        for (int acc = 0; acc < 2; ++acc)
          for (int ref = 0; ref < 2; ++ref) {
            const int M = mnk[0], N = mnk[1], K = mnk[2], pad = 3;
            const Mat<S> a = RandomMat(at ? K : M, (at ? M : K) + pad, 70 + at).template cast<S>();
            const Mat<S> b = RandomMat(bt ? N : K, (bt ? K : N) + pad, 72 + bt).template cast<S>();
            const Mat<S> c0 = RandomMat(M, N + pad, 74).template cast<S>();
            Mat<S> c = c0;
            (ref ? GemmReference<S> : Gemm<S>)(M, N, K, a.data(), a.cols(), at, b.data(), b.cols(), bt, c.data(),
                                               c.cols(), acc);
            double err = 0, scale = 1;
            for (int i = 0; i < M; ++i)
              for (int j = 0; j < N + pad; ++j) {
                double want = acc || j >= N ? double(c0(i, j)) : 0;
                if (j < N)
                  for (int k = 0; k < K; ++k) want += double(at ? a(k, i) : a(i, k)) * double(bt ? b(j, k) : b(k, j));
                err = std::max(err, std::abs(double(c(i, j)) - want)), scale = std::max(scale, std::abs(want));
              }
            EXPECT_LT(err, tol * scale * K)
                << M << "x" << N << "x" << K << " at " << at << " bt " << bt << " acc " << acc << " ref " << ref;
            own += !ref && int64_t(M) * N * K >= kOwnGemmMinMacs;
          }
  EXPECT_EQ(own, 24) << "three shapes above the cutoff, eight cases each";
}

TEST(Gemm, OwnKernelsAndReferenceEqualALoop) {
  CheckGemmAgainstALoop<float>();
  CheckGemmAgainstALoop<double>();
}

TEST(Blas, EigenProductsRunThroughOpenBlasOnTheCallingThread) {
#ifndef EIGEN_USE_BLAS
  FAIL() << "built without EIGEN_USE_BLAS";
#endif
  if (!std::getenv("OPENBLAS_NUM_THREADS") && !std::getenv("OMP_NUM_THREADS")) {
    EXPECT_EQ(openblas_get_num_threads(), 1);
  }
  CheckProductsAgainstALoop<float>();
  CheckProductsAgainstALoop<double>();
}

// The packed forward product (the LSTM's W_ih and W_hh at every rollout
// step) against a loop: output widths off the 32-column panels, depths off
// the 512-deep blocks, every tail of rows below the 12-row kernel, +=, and
// leading dimensions wider than the rows.
TEST(PackedWeight, MatchesALoopAtEveryTail) {
  for (auto [n, k] : {std::pair{70, 600}, std::pair{32, 512}, std::pair{5, 33}, std::pair{96, 1100}}) {
    const Mat<float> w = RandomMat(n, k, 11).cast<float>();
    const PackedWeight p(w);
    EXPECT_EQ(p.rows(), n);
    EXPECT_EQ(p.cols(), k);
    for (int m : {1, 4, 11, 12, 13, 25, 64}) {
      const Mat<float> x = RandomMat(m, k + 3, 12).cast<float>();  // lda = k + 3
      Mat<float> y = RandomMat(m, n + 5, 13).cast<float>();          // ldc = n + 5
      const Mat<float> y0 = y;
      p.Multiply(x.data(), x.cols(), m, y.data(), y.cols(), /*accumulate=*/true);
      double err = 0, err_set = 0;
      Mat<float> z;
      p.Multiply(Mat<float>(x.leftCols(k)), &z, /*accumulate=*/false);
      for (int i = 0; i < m; ++i)
        for (int j = 0; j < n + 5; ++j) {
          if (j >= n) {
            EXPECT_EQ(y(i, j), y0(i, j)) << "wrote beyond the output width";
            continue;
          }
          double want = 0;
          for (int q = 0; q < k; ++q) want += double(x(i, q)) * double(w(j, q));
          err = std::max(err, std::abs(double(y(i, j)) - (double(y0(i, j)) + want)));
          err_set = std::max(err_set, std::abs(double(z(i, j)) - want));
        }
      EXPECT_LT(err, 1e-3) << "n " << n << " k " << k << " m " << m;
      EXPECT_LT(err_set, 1e-3) << "n " << n << " k " << k << " m " << m;
    }
  }
}

TEST(PackedWeight, LstmForwardWithPackedWeightsMatchesEigen) {
  pipeline::Rng rng(5);
  LSTMCell<float> cell(150, 40, &rng);
  const Mat<float> x = RandomMat(9, 150, 1).cast<float>(), h = RandomMat(9, 40, 2).cast<float>(),
                   c = RandomMat(9, 40, 3).cast<float>();
  LSTMCell<float>::Packed packed;
  cell.Pack(&packed);
  Mat<float> h1, c1, h2, c2;
  cell.Forward(x, h, c, &h1, &c1, nullptr);
  cell.Forward(x, h, c, &h2, &c2, nullptr, &packed);
  EXPECT_LT((h1 - h2).cwiseAbs().maxCoeff(), 1e-5);
  EXPECT_LT((c1 - c2).cwiseAbs().maxCoeff(), 1e-5);
}

TEST(GradCheck, Linear) {
  pipeline::Rng rng(1);
  Linear<double> l(5, 3, &rng);
  CheckModule(&l, RandomMat(4, 5, 2), "Linear");
}

TEST(GradCheck, Activations) {
  for (Act a : {Act::kReLU, Act::kLeakyReLU, Act::kSigmoid, Act::kTanh, Act::kGELU}) {
    Activation<double> f(a, 0.1);
    CheckModule(&f, RandomMat(3, 7, 3, 2.0), "Activation");
  }
}

TEST(GradCheck, DropoutIsSeededAndMasksTheGradient) {
  Dropout<double> d(0.3);
  M x = RandomMat(6, 10, 4), y1, y2, dx;
  pipeline::Rng a(5), b(5);
  Dropout<double>::Cache c1, c2;
  d.Forward(x, &y1, &c1, true, &a);
  d.Forward(x, &y2, &c2, true, &b);
  EXPECT_EQ(y1, y2);  // same seed, same mask
  int zeros = 0;
  for (Eigen::Index i = 0; i < y1.size(); ++i) zeros += c1.mask.data()[i] == 0;
  EXPECT_GT(zeros, 5);
  EXPECT_LT(zeros, 35);
  d.Backward(M::Ones(6, 10), c1, &dx);
  EXPECT_EQ(dx, c1.mask);
  d.Forward(x, &y1, nullptr, false, &a);
  EXPECT_EQ(y1, x);  // evaluation: identity
}

TEST(GradCheck, LayerNorm) {
  LayerNorm<double> ln(6);
  ln.gain.value = RandomMat(1, 6, 7) + M::Ones(1, 6);
  ln.bias.value = RandomMat(1, 6, 8);
  CheckModule(&ln, RandomMat(4, 6, 9, 3.0), "LayerNorm");
}

TEST(GradCheck, Embedding) {
  pipeline::Rng rng(2);
  Embedding<double> e(5, 3, &rng);
  std::vector<int> ids{4, 0, 4, 2};
  M y;
  e.Forward(ids, &y, nullptr);
  const M r = RandomMat(4, 3, 3);
  std::vector<GradCheckEntry> entries{{"table", &e.table.value, &e.table.grad}};
  auto rep = GradCheck().Check(
      entries,
      [&] {
        M o;
        e.Forward(ids, &o, nullptr);
        return Dot(o, r);
      },
      [&] {
        e.table.ZeroGrad();
        Embedding<double>::Cache c;
        M o;
        e.Forward(ids, &o, &c);
        e.Backward(r, c);
      });
  EXPECT_TRUE(rep.ok) << rep.table;
}

TEST(GradCheck, Conv2dGeneralAndPointwise) {
  pipeline::Rng rng(3);
  ConvShape s{3, 6, 5, 4, 3, 3, 2, 1};  // 3x6x5 -> 4 channels, 3x3, stride 2, pad 1
  Conv2d<double> c(s, &rng);
  CheckModule(&c, RandomMat(2, s.in_size(), 4), "Conv2d 3x3/2");
  ConvShape same{3, 5, 4, 4, 3, 3, 1, 1};  // stride 1, pad 1: the banded copies' "same" branch
  Conv2d<double> cs(same, &rng);
  CheckModule(&cs, RandomMat(2, same.in_size(), 12), "Conv2d 3x3/1");
  ConvShape p{8, 4, 4, 5, 1, 1, 1, 0};
  Conv2d<double> pw(p, &rng);
  ASSERT_TRUE(pw.pointwise());
  CheckModule(&pw, RandomMat(3, p.in_size(), 5), "Conv2d 1x1");
}

// The pointwise fast path against a direct convolution (the oracle).
TEST(Conv2d, FastPathsMatchDirectConvolution) {
  pipeline::Rng rng(4);
  for (ConvShape s :
       {ConvShape{8, 4, 4, 5, 1, 1, 1, 0}, ConvShape{3, 7, 6, 4, 3, 3, 2, 1}, ConvShape{2, 5, 5, 3, 5, 5, 1, 2}}) {
    Conv2d<double> c(s, &rng);
    c.bias.value = RandomMat(1, s.oc, 6);
    M x = RandomMat(2, s.in_size(), 7), y;
    c.Forward(x, &y, nullptr);
    for (int n = 0; n < 2; ++n)
      for (int o = 0; o < s.oc; ++o)
        for (int oy = 0; oy < s.oh(); ++oy)
          for (int ox = 0; ox < s.ow(); ++ox) {
            double acc = c.bias.value(0, o);
            for (int ch = 0; ch < s.c; ++ch)
              for (int ky = 0; ky < s.kh; ++ky)
                for (int kx = 0; kx < s.kw; ++kx) {
                  int iy = oy * s.stride - s.pad + ky, ix = ox * s.stride - s.pad + kx;
                  if (iy < 0 || iy >= s.h || ix < 0 || ix >= s.w) continue;
                  acc += c.weight.value(o, (ch * s.kh + ky) * s.kw + kx) * x(n, (ch * s.h + iy) * s.w + ix);
                }
            EXPECT_NEAR(y(n, (o * s.oh() + oy) * s.ow() + ox), acc, 1e-12);
          }
  }
}

TEST(GradCheck, Pooling) {
  Pool2d<double> mx(PoolKind::kMax, ConvShape{2, 6, 6, 2, 3, 3, 2, 1});
  CheckModule(&mx, RandomMat(2, 72, 8), "MaxPool");
  Pool2d<double> av(PoolKind::kAvg, ConvShape{2, 6, 6, 2, 2, 2, 2, 0});
  CheckModule(&av, RandomMat(2, 72, 9), "AvgPool");
  GlobalAvgPool<double> g{3, 4};
  M x = RandomMat(2, 12, 10), y, dx;
  g.Forward(x, &y);
  EXPECT_NEAR(y(1, 2), x.row(1).segment(8, 4).mean(), 1e-15);
  g.Backward(M::Ones(2, 3), &dx);
  EXPECT_DOUBLE_EQ(dx(0, 5), 0.25);
}

// One LSTM step, and a rollout whose sequence backward must equal the
// step-by-step backward (the GEMM-over-steps fast path vs its reference).
TEST(GradCheck, LstmCellRollout) {
  pipeline::Rng rng(5);
  LSTMCell<double> cell(4, 3, &rng);
  for (auto* p : CollectParams<double>(&cell))
    p->value += RandomMat(int(p->value.rows()), int(p->value.cols()), 11, 0.3);
  const int T = 4, B = 2;
  std::vector<M> xs;
  for (int t = 0; t < T; ++t) xs.push_back(RandomMat(B, 4, 20 + t));
  M h0 = RandomMat(B, 3, 30), c0 = RandomMat(B, 3, 31);
  std::vector<M> rs;
  for (int t = 0; t < T; ++t) rs.push_back(RandomMat(B, 3, 40 + t));
  auto loss = [&] {
    M h = h0, c = c0, hn, cn;
    double L = 0;
    for (int t = 0; t < T; ++t) {
      cell.Forward(xs[size_t(t)], h, c, &hn, &cn, nullptr);
      h = hn, c = cn;
      L += Dot(h, rs[size_t(t)]);
    }
    return L;
  };
  std::vector<M> dxs;
  M dh0, dc0;
  auto grads = [&] {
    ZeroGrad<double>(&cell);
    std::vector<LSTMCell<double>::Cache> caches(T);
    M h = h0, c = c0, hn, cn;
    for (int t = 0; t < T; ++t) {
      cell.Forward(xs[size_t(t)], h, c, &hn, &cn, &caches[size_t(t)]);
      h = hn, c = cn;
    }
    cell.BackwardSequence(caches, rs, M::Zero(B, 3), M::Zero(B, 3), &dxs, &dh0, &dc0);
  };
  grads();
  std::vector<GradCheckEntry> entries{{"h0", &h0, &dh0}, {"c0", &c0, &dc0}};
  for (int t = 0; t < T; ++t) entries.push_back({"x" + std::to_string(t), &xs[size_t(t)], &dxs[size_t(t)]});
  for (auto* p : CollectParams<double>(&cell)) entries.push_back({p->name, &p->value, &p->grad});
  auto rep = GradCheck().Check(entries, loss, grads);
  EXPECT_TRUE(rep.ok) << rep.table;
  // Step-by-step reference.
  std::vector<M> seq_grads;
  for (auto* p : CollectParams<double>(&cell)) seq_grads.push_back(p->grad);
  ZeroGrad<double>(&cell);
  std::vector<LSTMCell<double>::Cache> caches(T);
  M h = h0, c = c0, hn, cn;
  for (int t = 0; t < T; ++t) {
    cell.Forward(xs[size_t(t)], h, c, &hn, &cn, &caches[size_t(t)]);
    h = hn, c = cn;
  }
  M dh = M::Zero(B, 3), dc = M::Zero(B, 3), dx, dhp, dcp;
  for (int t = T; t-- > 0;) {
    cell.Backward(dh + rs[size_t(t)], dc, caches[size_t(t)], &dx, &dhp, &dcp);
    EXPECT_LT((dx - dxs[size_t(t)]).cwiseAbs().maxCoeff(), 1e-12);
    dh = dhp, dc = dcp;
  }
  auto ps = CollectParams<double>(&cell);
  for (size_t i = 0; i < ps.size(); ++i) EXPECT_LT((ps[i]->grad - seq_grads[i]).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(GradCheck, GcnLayerOverASparseAdjacency) {
  pipeline::Rng rng(6);
  // A 5-node path graph with self loops, symmetric-normalised, as a dense
  // propagation (the graph/ backends are tested against it separately).
  M A = M::Zero(5, 5);
  for (int i = 0; i < 5; ++i) {
    A(i, i) = 1;
    if (i + 1 < 5) A(i, i + 1) = A(i + 1, i) = 1;
  }
  Eigen::VectorXd d = A.rowwise().sum().cwiseSqrt().cwiseInverse();
  M Ahat = d.asDiagonal() * A * d.asDiagonal();
  Propagate<double> prop = [&](const M& x, M* y) { *y = Ahat * x; };
  GcnLayer<double> g(4, 3, &rng, Act::kTanh);
  M v = RandomMat(5, 4, 12), r = RandomMat(5, 3, 13), dv;
  std::vector<GradCheckEntry> entries{{"v", &v, &dv}};
  for (auto* p : CollectParams<double>(&g)) entries.push_back({p->name, &p->value, &p->grad});
  auto rep = GradCheck().Check(
      entries,
      [&] {
        M f;
        g.Forward(prop, v, &f, nullptr);
        return Dot(f, r);
      },
      [&] {
        ZeroGrad<double>(&g);
        GcnLayer<double>::Cache c;
        M f;
        g.Forward(prop, v, &f, &c);
        g.Backward(prop, r, c, &dv);
      });
  EXPECT_TRUE(rep.ok) << rep.table;
}

// A loss L(x) with gradient: check dL/dx.
void CheckLoss(M x, const std::function<double(const M&, M*)>& f, const char* what) {
  M g;
  std::vector<GradCheckEntry> entries{{"x", &x, &g}};
  auto rep = GradCheck().Check(
      entries,
      [&] {
        M tmp;
        return f(x, &tmp);
      },
      [&] { f(x, &g); });
  EXPECT_TRUE(rep.ok) << what << "\n" << rep.table;
}

TEST(GradCheck, Losses) {
  std::vector<int> t{2, 0, 1};
  CheckLoss(
      RandomMat(3, 4, 14, 3.0), [&](const M& x, M* g) { return SoftmaxCrossEntropy(x, t, g); }, "CE");
  M y = (RandomMat(3, 4, 15).array() > 0).cast<double>();
  CheckLoss(
      RandomMat(3, 4, 16, 3.0), [&](const M& x, M* g) { return BceWithLogits(x, y, g); }, "BCE");
  M tgt = RandomMat(3, 4, 17);
  CheckLoss(
      RandomMat(3, 4, 18), [&](const M& x, M* g) { return MseLoss(x, tgt, g); }, "MSE");
  CheckLoss(
      RandomMat(3, 4, 19), [&](const M& x, M* g) { return L1Loss(x, tgt, g); }, "L1");
  M hb = RandomMat(7, 3, 20);
  CheckLoss(
      RandomMat(7, 3, 21),
      [&](const M& x, M* g) {
        M gb;
        return CcaSsgLoss(x, hb, 0.05, g, &gb);
      },
      "CCA-SSG view A");
  M ha = RandomMat(7, 3, 22);
  CheckLoss(
      RandomMat(7, 3, 23),
      [&](const M& x, M* g) {
        M ga;
        return CcaSsgLoss(ha, x, 0.05, &ga, g);
      },
      "CCA-SSG view B");
}

TEST(GradCheck, A3cLossPolicyAndValue) {
  const int T = 5;
  std::vector<int> actions{0, 3, 5, 1, 2};
  std::vector<double> rewards{-0.01, -0.01, -0.01, -0.01, 4.99};
  M values = RandomMat(T, 1, 24), logits = RandomMat(T, 6, 25, 2.0);
  A3cOptions o;
  // Policy gradient with the advantages held fixed (they are detached).
  CheckLoss(
      logits,
      [&](const M& x, M* g) {
        M dv;
        return A3cLoss(x, values, actions, rewards, 0.3, o, g, &dv).policy;
      },
      "A3C policy");
  CheckLoss(
      values,
      [&](const M& v, M* g) {
        M dl;
        auto terms = A3cLoss(logits, v, actions, rewards, 0.3, o, &dl, g);
        return 0.5 * terms.value;
      },
      "A3C value");
  // Against a hand computation of the returns: γ = 0.99, bootstrap 0.3.
  M dl, dv;
  auto terms = A3cLoss(logits, values, actions, rewards, 0.3, o, &dl, &dv);
  double R = 0.3, v = 0;
  for (int t = T; t-- > 0;) {
    R = rewards[size_t(t)] + 0.99 * R;
    v += 0.5 * (R - values(t, 0)) * (R - values(t, 0));
  }
  EXPECT_NEAR(terms.value, v, 1e-12);
  EXPECT_NEAR(terms.total, terms.policy + 0.5 * terms.value, 1e-12);
}

// The checker itself: a Linear whose backward is wrong by 10% must fail.
template <typename S>
class BadLinear : public Linear<S> {
 public:
  using Linear<S>::Linear;
  void Backward(const Mat<S>& dy, const typename Linear<S>::Cache& c, Mat<S>* dx) {
    Linear<S>::Backward(dy, c, dx);
    this->weight.grad *= S(1.1);
  }
};
TEST(GradCheck, CheckerFailsOnAWrongBackward) {
  pipeline::Rng rng(7);
  BadLinear<double> bad(4, 3, &rng);
  M x = RandomMat(2, 4, 26), y, dx;
  bad.Forward(x, &y, nullptr);
  const M r = RandomMat(2, 3, 27);
  std::vector<GradCheckEntry> entries{{"x", &x, &dx}, {"weight", &bad.weight.value, &bad.weight.grad}};
  auto rep = GradCheck().Check(
      entries,
      [&] {
        M o;
        bad.Forward(x, &o, nullptr);
        return Dot(o, r);
      },
      [&] {
        ZeroGrad<double>(&bad);
        Linear<double>::Cache c;
        M o;
        bad.Forward(x, &o, &c);
        bad.Backward(r, c, &dx);
      });
  EXPECT_FALSE(rep.ok);
  EXPECT_NE(rep.table.find("weight"), std::string::npos) << rep.table;
}

TEST(Optim, SgdMovesByExactlyMinusLrGrad) {
  Param<double> p;
  p.Init("w", 2, 2);
  p.value = RandomMat(2, 2, 28);
  p.grad = RandomMat(2, 2, 29);
  const M before = p.value;
  Sgd<double>({&p}, 0.1).Step();
  EXPECT_LT((p.value - (before - 0.1 * p.grad)).cwiseAbs().maxCoeff(), 1e-15);
}

TEST(Optim, AdamAmsgradMatchesTheFormulaAndConverges) {
  Param<double> p;
  p.Init("w", 1, 3);
  p.value << 1.0, -2.0, 3.0;
  AdamOptions o;
  o.lr = 0.1;
  Adam<double> adam({&p}, o);
  p.grad << 0.5, -1.0, 2.0;
  adam.Step();
  // Step 1: m = 0.1 g, v = 0.001 g², m̂ = g, v̂ = g²: Δ = lr g / (|g| + eps·sqrt(bc2)) · ... (PyTorch form)
  for (int k = 0; k < 3; ++k) {
    const double g = p.grad(0, k), m = 0.1 * g, v = 0.001 * g * g;
    const double expect = (k == 0   ? 1.0
                           : k == 1 ? -2.0
                                    : 3.0) -
                          0.1 / 0.1 * m / (std::sqrt(v) / std::sqrt(0.001) + 1e-3);
    EXPECT_NEAR(p.value(0, k), expect, 1e-12);
  }
  // A convex problem: minimise ||w - t||².
  M t(1, 3);
  t << 0.3, 0.2, -0.1;
  for (int i = 0; i < 2000; ++i) {
    p.grad = 2 * (p.value - t);
    adam.Step();
  }
  EXPECT_LT((p.value - t).cwiseAbs().maxCoeff(), 1e-2);
  EXPECT_TRUE((adam.state()[0].vmax.array() >= adam.state()[0].v.array()).all());
}

// Decoupled weight decay (AdamW): matrices shrink by (1 − lr·wd) before the
// Adam step, vectors (biases, BatchNorm) not at all.
TEST(Optim, AdamWeightDecayIsDecoupledAndSkipsVectors) {
  Param<double> w, b;
  w.Init("w", 2, 2);
  b.Init("b", 1, 2);
  w.value = RandomMat(2, 2, 31);
  b.value = RandomMat(1, 2, 32);
  w.grad = RandomMat(2, 2, 33);
  b.grad = RandomMat(1, 2, 34);
  AdamOptions plain;
  plain.lr = 0.1;
  AdamOptions decayed = plain;
  decayed.weight_decay = 0.5;
  Param<double> w0 = w, b0 = b;
  Adam<double>({&w0, &b0}, plain).Step();  // the same step without decay
  const M wv = w.value, bv = b.value;
  Adam<double>({&w, &b}, decayed).Step();
  // w·(1 − 0.05) then the same Adam update (which does not depend on θ).
  EXPECT_LT((w.value - (wv * 0.95 + (w0.value - wv))).cwiseAbs().maxCoeff(), 1e-14);
  EXPECT_LT((b.value - b0.value).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_GT((w.value - w0.value).cwiseAbs().maxCoeff(), 1e-3);
}

TEST(Optim, ClipGradNorm) {
  Param<double> a, b;
  a.Init("a", 1, 2);
  b.Init("b", 1, 1);
  a.grad << 3, 0;
  b.grad << 4;
  EXPECT_DOUBLE_EQ(ClipGradNorm<double>({&a, &b}, 1.0), 5.0);
  EXPECT_NEAR(std::sqrt(a.grad.squaredNorm() + b.grad.squaredNorm()), 1.0, 1e-12);
  EXPECT_DOUBLE_EQ(ClipGradNorm<double>({&a, &b}, 10.0), 1.0);  // below the limit: untouched
}

TEST(Optim, FastWeightsAdaptWithoutCopyingAndRelease) {
  pipeline::Rng rng(8);
  Linear<double> l(3, 2, &rng);
  M x = RandomMat(4, 3, 30), y, dx, r = RandomMat(4, 2, 31);
  Linear<double>::Cache c;
  l.Forward(x, &y, &c);
  l.Backward(r, c, &dx);
  const M w0 = l.weight.value, g = l.weight.grad, b0 = l.bias.value, gb = l.bias.grad;
  {
    FastWeights<double> fw(CollectParams<double>(&l));
    fw.Adapt(0.5);
    M y_fast;
    l.Forward(x, &y_fast, nullptr);
    Linear<double> copy = l;  // the reference: a module holding θ'
    copy.weight.fast = copy.bias.fast = nullptr;
    copy.weight.value = w0 - 0.5 * g;
    copy.bias.value = b0 - 0.5 * gb;
    M y_ref;
    copy.Forward(x, &y_ref, nullptr);
    EXPECT_LT((y_fast - y_ref).cwiseAbs().maxCoeff(), 1e-14);
    EXPECT_EQ(l.weight.value, w0);  // θ itself untouched
  }
  M y_back;
  l.Forward(x, &y_back, nullptr);
  EXPECT_EQ(y_back, y);  // released: θ again
}

// Checkpoints: 6 steps straight == 3 steps, save, load into a fresh model, 3 steps.
struct TinyNet {
  explicit TinyNet(uint64_t seed) : rng(seed), l1(4, 8, &rng), l2(8, 2, &rng) {}
  pipeline::Rng rng;
  Linear<float> l1, l2;
  Activation<float> act{Act::kTanh};
  void VisitParameters(ParameterVisitor<float>* v, const std::string& p) {
    l1.VisitParameters(v, Join(p, "l1"));
    l2.VisitParameters(v, Join(p, "l2"));
  }
  void TrainStep(Adam<float>* adam, pipeline::Rng* data) {
    Mat<float> x(8, 4), t(8, 2);
    for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = float(data->Uniform(-1, 1));
    t.col(0) = x.col(0) - x.col(1);
    t.col(1) = x.col(2).cwiseProduct(x.col(3));
    ZeroGrad<float>(this);
    Linear<float>::Cache c1, c2;
    Activation<float>::Cache ca;
    Mat<float> h, a, y, dy, da, dh, dx;
    l1.Forward(x, &h, &c1);
    act.Forward(h, &a, &ca);
    l2.Forward(a, &y, &c2);
    MseLoss(y, t, &dy);
    l2.Backward(dy, c2, &da);
    act.Backward(da, ca, &dh);
    l1.Backward(dh, c1, &dx);
    adam->Step();
  }
};

TEST(Checkpoint, ResumeReproducesAnUninterruptedRun) {
  std::string dir = testing::FreshDir("checkpoint");
  TinyNet straight(1);
  Adam<float> a1(CollectParams<float>(&straight), {1e-2, 0.9, 0.999, 1e-3, true});
  pipeline::Rng data1(7);
  for (int i = 0; i < 6; ++i) straight.TrainStep(&a1, &data1);

  TinyNet first(1);
  Adam<float> a2(CollectParams<float>(&first), {1e-2, 0.9, 0.999, 1e-3, true});
  pipeline::Rng data2(7);
  for (int i = 0; i < 3; ++i) first.TrainStep(&a2, &data2);
  CheckpointExtras ex;
  ex.counters["step"] = 3;
  ex.rng_state.assign(data2.state(), data2.state() + 4);
  ASSERT_TRUE(SaveCheckpoint(dir + "/ck.h5", CollectParams<float>(&first), &a2, ex).ok());

  TinyNet resumed(99);  // other initial weights: all must come from the file
  Adam<float> a3(CollectParams<float>(&resumed), {1e-2, 0.9, 0.999, 1e-3, true});
  CheckpointExtras got;
  ASSERT_TRUE(LoadCheckpoint(dir + "/ck.h5", CollectParams<float>(&resumed), &a3, &got).ok());
  EXPECT_EQ(got.counters["step"], 3);
  pipeline::Rng data3 = pipeline::Rng::FromState(got.rng_state.data());
  for (int i = 0; i < 3; ++i) resumed.TrainStep(&a3, &data3);
  auto ps = CollectParams<float>(&straight), pr = CollectParams<float>(&resumed);
  for (size_t i = 0; i < ps.size(); ++i) EXPECT_EQ(ps[i]->value, pr[i]->value) << ps[i]->name;
}

TEST(Checkpoint, BuffersRoundTrip) {
  std::string dir = testing::FreshDir("checkpoint_buffers");
  TinyNet net(1);
  CheckpointExtras ex;
  ex.buffers["bn.running_mean"] = Mat<float>::Constant(1, 3, 0.5f);
  ASSERT_TRUE(SaveCheckpoint(dir + "/ck.h5", CollectParams<float>(&net), nullptr, ex).ok());
  CheckpointExtras got;
  got.buffers["bn.running_mean"] = Mat<float>::Zero(1, 3);
  ASSERT_TRUE(LoadCheckpoint(dir + "/ck.h5", CollectParams<float>(&net), nullptr, &got).ok());
  EXPECT_EQ(got.buffers["bn.running_mean"](0, 2), 0.5f);
  CheckpointExtras missing;
  missing.buffers["bn.running_var"] = Mat<float>::Zero(1, 3);
  auto s = LoadCheckpoint(dir + "/ck.h5", CollectParams<float>(&net), nullptr, &missing);
  EXPECT_NE(s.message().find("buffer 'bn.running_var' missing"), std::string::npos) << s.message();
}

TEST(Checkpoint, AnotherArchitectureIsAClearErrorAndChangesNothing) {
  std::string dir = testing::FreshDir("checkpoint_bad");
  TinyNet net(1);
  ASSERT_TRUE(SaveCheckpoint(dir + "/ck.h5", CollectParams<float>(&net), nullptr, {}).ok());
  pipeline::Rng rng(3);
  Linear<float> other(5, 8, &rng);  // l1 with another input width
  const Mat<float> before = other.weight.value;
  std::vector<Param<float>*> ps;
  LambdaVisitor<float> v([&](Param<float>* p) { ps.push_back(p); });
  other.VisitParameters(&v, "l1");
  auto s = LoadCheckpoint(dir + "/ck.h5", ps, nullptr, nullptr);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("/params/l1.weight: shape (8,4) in the checkpoint, (8,5) in the model"), std::string::npos)
      << s.message();
  EXPECT_EQ(other.weight.value, before);
  ps[0]->name = "l9.weight";
  s = LoadCheckpoint(dir + "/ck.h5", ps, nullptr, nullptr);
  EXPECT_NE(s.message().find("parameter 'l9.weight' missing"), std::string::npos);
}

}  // namespace
}  // namespace zsnav::models
