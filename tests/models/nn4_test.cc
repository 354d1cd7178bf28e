// Gradient checks (label gradcheck) of the UOI transformer (f_t and CLS,
// one and several classes per sample), the diffusion UNet's parts and the
// TFG: SiLU, GroupNorm, nearest upsampling, the residual block with its
// embedding, the UNet, and the TFG's noise prediction through both
// conditioning paths and the learned null condition; the timestep
// embedding's values; the weight average; respaced DDIM steps; classifier-free and composable
// guidance by their formulas; and that a TFG learns two toy classes from
// one attribute each and composes them.
#include <gtest/gtest.h>

#include "models/nn/unet.h"
#include "models/nn/optim.h"
#include "models/tfg/tfg.h"
#include "models/uoi/uoi.h"
#include "tests/support/grad_check.h"

namespace zsnav::models {
namespace {

using testing::RandomMat;
using M = Mat<double>;

double Dot(const M& a, const M& b) { return (a.array() * b.array()).sum(); }

template <typename Module>
void Check(Module* m, std::vector<M*> xs, std::vector<M>* dxs, const std::function<M()>& fwd,
           const std::function<void(const M&)>& back, const char* what, testing::GradCheckOptions opt = {}) {
  testing::CheckModuleGradients(m, std::move(xs), dxs, fwd, back, what, opt);
}

TEST(GradCheck, UoiFeatureAndClsOverOneOrSeveralClasses) {
  for (int n : {1, 2}) {
    pipeline::Rng rng(30);
    UoiConfig c;
    c.channels = 3, c.side = 2, c.d_model = 8, c.heads = 2, c.ffn = 12, c.layers = 2, c.feature = 5;
    Uoi<double> u(c, &rng);
    M obs = RandomMat(2, 12, 31), gen = RandomMat(2 * n, 12, 32);
    std::vector<M> d;
    Check(
        &u, {&obs, &gen}, &d,
        [&] {
          M ft, logit, y(2, 6);
          u.Forward(obs, gen, n, &ft, &logit, nullptr);
          y << ft, logit;
          return y;
        },
        [&](const M& r) {
          Uoi<double>::Cache k;
          M ft, logit;
          u.Forward(obs, gen, n, &ft, &logit, &k);
          u.Backward(r.leftCols(5), r.rightCols(1), k, &d[0], &d[1]);
        },
        n == 1 ? "Uoi" : "Uoi/2 classes");
  }
  // Each sample's output depends on its own observation and classes only.
  pipeline::Rng rng(33);
  Uoi<double> u(UoiConfig{3, 2, 8, 2, 12, 1, 5}, &rng);
  M obs = RandomMat(2, 12, 34), gen = RandomMat(2, 12, 35), f1, l1, f2, l2;
  u.Forward(obs, gen, 1, &f1, &l1, nullptr);
  M obs2 = obs;
  obs2.row(1) *= 3;
  u.Forward(obs2, gen, 1, &f2, &l2, nullptr);
  EXPECT_LT((f1.row(0) - f2.row(0)).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_GT((l1.row(1) - l2.row(1)).cwiseAbs().maxCoeff(), 1e-9);
}

TEST(GradCheck, SiLU) {
  Activation<double> a(Act::kSiLU);
  M x = RandomMat(3, 9, 1, 3.0);
  std::vector<M> dx;
  Check(
      &a, {&x}, &dx,
      [&] {
        M y;
        a.Forward(x, &y, nullptr);
        return y;
      },
      [&](const M& r) {
        Activation<double>::Cache c;
        M y;
        a.Forward(x, &y, &c);
        a.Backward(r, c, &dx[0]);
      },
      "SiLU");
  M y;
  a.Forward(x, &y, nullptr);
  EXPECT_NEAR(y(1, 2), x(1, 2) / (1 + std::exp(-x(1, 2))), 1e-14);
}

TEST(GradCheck, GroupNormAndUpsample) {
  GroupNorm<double> gn(6, 4, 3);
  gn.gain.value = RandomMat(1, 6, 2) + M::Ones(1, 6);
  gn.bias.value = RandomMat(1, 6, 3);
  M x = RandomMat(3, 24, 4, 2.0);
  std::vector<M> dx;
  Check(
      &gn, {&x}, &dx,
      [&] {
        M y;
        gn.Forward(x, &y, nullptr);
        return y;
      },
      [&](const M& r) {
        GroupNorm<double>::Cache c;
        M y;
        gn.Forward(x, &y, &c);
        gn.Backward(r, c, &dx[0]);
      },
      "GroupNorm");
  // With unit gain and zero bias each group has mean 0 and variance 1.
  GroupNorm<double> plain(6, 4, 3);
  M y;
  plain.Forward(x, &y, nullptr);
  for (int g = 0; g < 3; ++g) {
    EXPECT_NEAR(y.row(1).segment(g * 8, 8).mean(), 0, 1e-12);
    EXPECT_NEAR((y.row(1).segment(g * 8, 8).array().square()).mean(), 1, 1e-4);
  }
  // Upsampling copies each value to a 2×2 block; its backward sums them.
  Upsample2x<double> up{2, 2, 3};
  M u = RandomMat(2, 12, 5), uy, du;
  up.Forward(u, &uy);
  EXPECT_EQ(uy(1, (1 * 4 + 3) * 6 + 5), u(1, (1 * 2 + 1) * 3 + 2));
  M r = RandomMat(2, 48, 6);
  up.Backward(r, &du);
  EXPECT_NEAR(Dot(uy, r), Dot(u, du), 1e-12);  // the adjoint
}

TEST(GradCheck, ResBlockWithEmbedding) {
  for (int out : {4, 6}) {
    pipeline::Rng rng(7);
    ResBlock<double> b(4, out, 4, 5, 2, &rng);
    M x = RandomMat(2, 4 * 16, 8), e = RandomMat(2, 5, 9);
    std::vector<M> d;
    Check(
        &b, {&x, &e}, &d,
        [&] {
          M y;
          b.Forward(x, e, &y, nullptr);
          return y;
        },
        [&](const M& r) {
          ResBlock<double>::Cache c;
          M y;
          b.Forward(x, e, &y, &c);
          d[1].setZero(e.rows(), e.cols());
          b.Backward(r, c, &d[0], &d[1]);
        },
        out == 4 ? "ResBlock" : "ResBlock/skip");
  }
}

UNetConfig SmallUNet() {
  UNetConfig c;
  c.side = 8, c.channels = 3, c.base = 4, c.mults = {1, 2}, c.emb = 6, c.groups = 2;
  return c;
}

TEST(GradCheck, UNet) {
  pipeline::Rng rng(10);
  UNet<double> u(SmallUNet(), &rng);
  M x = RandomMat(2, 3 * 64, 11), e = RandomMat(2, 6, 12);
  std::vector<M> d;
  Check(
      &u, {&x, &e}, &d,
      [&] {
        M y;
        u.Forward(x, e, &y, nullptr);
        return y;
      },
      [&](const M& r) {
        UNet<double>::Cache c;
        M y;
        u.Forward(x, e, &y, &c);
        u.Backward(r, c, &d[0], &d[1]);
      },
      "UNet");
  // Three levels at side 8 reach 2×2 in the middle.
  UNetConfig c3 = SmallUNet();
  c3.mults = {1, 1, 2};
  UNet<double> u3(c3, &rng);
  M y;
  u3.Forward(x, e, &y, nullptr);
  EXPECT_EQ(y.cols(), x.cols());
}

TfgConfig SmallTfg(TfgConditioning mode) {
  TfgConfig c;
  c.unet = SmallUNet();
  c.attributes = 5, c.diffusion_steps = 100, c.mode = mode;
  return c;
}

TEST(GradCheck, TfgNoisePredictionWithNullCondition) {
  pipeline::Rng rng(13);
  Tfg<double> g(SmallTfg(TfgConditioning::kJoint), &rng);
  M x = RandomMat(3, 3 * 64, 14), cond = RandomMat(3, 5, 15);
  const std::vector<int> t = {3, 50, 99};
  const std::vector<uint8_t> null = {0, 1, 0};  // the null embedding gets row 1's gradient
  std::vector<M> d;
  Check(
      &g, {}, &d,
      [&] {
        M eps;
        g.Predict(x, t, cond, null, &eps, nullptr);
        return eps;
      },
      [&](const M& r) {
        Tfg<double>::Cache c;
        M eps;
        g.Predict(x, t, cond, null, &eps, &c);
        g.Backward(r, c);
      },
      "Tfg");
  // A null row ignores its condition.
  M e1, e2;
  g.Predict(x, t, cond, null, &e1, nullptr);
  g.Predict(x, t, 5 * cond, null, &e2, nullptr);
  EXPECT_LT((e1.row(1) - e2.row(1)).cwiseAbs().maxCoeff(), 1e-14);
  EXPECT_GT((e1.row(0) - e2.row(0)).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_GT((e1.row(2) - e2.row(2)).cwiseAbs().maxCoeff(), 1e-6);
}

// A batch split between threads: parts weighted by their share sum to the
// whole batch's loss and gradients, from the same draws.
TEST(Tfg, SplitBatchSumsToTheWholeBatch) {
  for (TfgConditioning mode : {TfgConditioning::kComposable, TfgConditioning::kJoint}) {
    pipeline::Rng init(21);
    Tfg<double> whole(SmallTfg(mode), &init);
    Tfg<double> split = whole;
    const M x0 = RandomMat(5, 3 * 64, 22);
    std::vector<uint8_t> attrs(5 * 5);
    for (size_t i = 0; i < attrs.size(); ++i) attrs[i] = (i * 7) % 3 == 0;
    pipeline::Rng r1(23), r2(23);
    ZeroGrad<double>(&whole);
    const double loss = whole.TrainBatch(x0, attrs, 0.4, &r1);
    const Tfg<double>::Batch b = split.DrawBatch(x0, attrs, 0.4, &r2);
    ZeroGrad<double>(&split);
    const double parts = split.BatchLoss(b, 0, 2, 2.0 / 5) + split.BatchLoss(b, 2, 3, 3.0 / 5);
    EXPECT_NEAR(parts, loss, 1e-12 * loss);
    EXPECT_EQ(r1.Below(1u << 30), r2.Below(1u << 30)) << "the same draws";
    auto pw = CollectParams<double>(&whole), ps = CollectParams<double>(&split);
    ASSERT_EQ(pw.size(), ps.size());
    double largest = 0;
    for (size_t i = 0; i < pw.size(); ++i) {
      largest = std::max(largest, pw[i]->grad.cwiseAbs().maxCoeff());
      EXPECT_LT((pw[i]->grad - ps[i]->grad).cwiseAbs().maxCoeff(), 1e-12) << pw[i]->name;
    }
    EXPECT_GT(largest, 1e-6);
  }
}

TEST(WeightAverage, FollowsItsWarmedUpDecay) {
  Param<double> a, b;
  a.Init("a", 1, 2), b.Init("b", 2, 1);
  a.value << 1, 2, b.value << -1, 0;
  WeightAverage<double> avg({&a, &b}, 0.9);
  M ea = a.value;
  for (int n = 0; n < 40; ++n) {
    a.value.array() += 1.0;  // an optimizer step
    b.value.array() -= 0.5;
    avg.Update();
    const double d = std::min(0.9, (1.0 + n) / (10.0 + n));
    ea = d * ea + (1 - d) * a.value;
  }
  EXPECT_LT((avg.average(0) - ea).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT(avg.average(0)(0, 0), a.value(0, 0));  // it lags behind the moving weights
  avg.CopyTo();
  EXPECT_LT((a.value - ea).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(b.value, avg.average(1));
}

TEST(Ddim, TimestepsRespacingAndExactStep) {
  M e = TimestepEmbedding<double>({0, 7}, 6);
  EXPECT_NEAR(e(0, 0), 0, 1e-15);
  EXPECT_NEAR(e(0, 3), 1, 1e-15);
  EXPECT_NEAR(e(1, 1), std::sin(7 * std::exp(-std::log(10000.0) / 3)), 1e-14);
  EXPECT_EQ(RespacedSteps(1000, 4), (std::vector<int>{999, 666, 333, 0}));
  // The cosine schedule: ᾱ falls from ≈ 1 to ≈ 0, slower than the linear one at first.
  DdpmSchedule cos = DdpmSchedule::Cosine(1000), lin(1000);
  EXPECT_GT(cos.alpha_bar(0), 0.9999);
  EXPECT_LT(cos.alpha_bar(999), 1e-4);
  EXPECT_GT(cos.alpha_bar(300), lin.alpha_bar(300));
  for (int t = 1; t < 1000; ++t) EXPECT_LT(cos.alpha_bar(t), cos.alpha_bar(t - 1));
  EXPECT_EQ(RespacedSteps(10, 50).size(), 10u);
  // With the true noise, one step to ᾱ = 1 returns x_0 exactly.
  DdpmSchedule s(1000);
  M x0 = RandomMat(2, 7, 16, 0.9), eps = RandomMat(2, 7, 17);
  M x = s.Noise(x0, eps, 600);
  DdimStep(&x, eps, s.alpha_bar(600), 1.0);
  EXPECT_LT((x - x0).cwiseAbs().maxCoeff(), 1e-12);
  // ... and to an intermediate step, x_0 noised at that step with the same noise.
  x = s.Noise(x0, eps, 600);
  DdimStep(&x, eps, s.alpha_bar(600), s.alpha_bar(200));
  EXPECT_LT((x - s.Noise(x0, eps, 200)).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(Tfg, GuidanceFollowsItsFormulas) {
  for (TfgConditioning mode : {TfgConditioning::kJoint, TfgConditioning::kComposable}) {
    pipeline::Rng rng(18);
    Tfg<double> g(SmallTfg(mode), &rng);
    const std::vector<uint8_t> attrs = {1, 0, 1, 0, 0};
    M x = RandomMat(2, 3 * 64, 19);
    const int t = 40;
    auto predict = [&](const M& cond, bool null) {
      M eps;
      g.Predict(x, {t, t}, cond.replicate(2, 1), {uint8_t(null), uint8_t(null)}, &eps, nullptr);
      return eps;
    };
    M none = predict(M::Zero(1, 5), true), want = none;
    if (mode == TfgConditioning::kJoint) {
      M c(1, 5);
      c << 1, 0, 1, 0, 0;
      want += 2.5 * (predict(c, false) - none);
    } else {
      for (int a : {0, 2}) {
        M c = M::Zero(1, 5);
        c(0, a) = 1;
        want += 2.5 * (predict(c, false) - none);
      }
    }
    EXPECT_LT((g.GuidedNoise(x, t, attrs, 2.5) - want).cwiseAbs().maxCoeff(), 1e-12) << TfgConditioningName(mode);
    // With v-prediction the same combination of outputs is v̂, turned into ε̂.
    TfgConfig vc = SmallTfg(mode);
    vc.v_prediction = true, vc.cosine = true;
    pipeline::Rng same(18);
    Tfg<double> gv(vc, &same);  // the same weights: the schedule draws nothing
    const double ab = gv.schedule().alpha_bar(t);
    EXPECT_LT((gv.GuidedNoise(x, t, attrs, 2.5) - (std::sqrt(1 - ab) * x + std::sqrt(ab) * want)).cwiseAbs().maxCoeff(),
              1e-12);
    // Composable training conditions are one-hot on a held attribute.
    std::vector<double> row(5);
    for (int k = 0; k < 20; ++k) {
      g.TrainingCondition(attrs.data(), &rng, row.data());
      double sum = 0;
      for (int a = 0; a < 5; ++a) {
        sum += row[size_t(a)];
        EXPECT_TRUE(row[size_t(a)] == 0 || attrs[size_t(a)]);
      }
      EXPECT_EQ(sum, mode == TfgConditioning::kJoint ? 2 : 1);
    }
  }
}

// Two toy classes, a red and a blue square on black, each named by one
// attribute (plus a shared one): a small TFG trained on them draws each in
// its colour from its attribute vector alone, in both conditioning modes.
TEST(Tfg, LearnsTwoToyClassesAndDrawsEachInItsColour) {
  for (TfgConditioning mode : {TfgConditioning::kJoint, TfgConditioning::kComposable}) {
    pipeline::Rng rng(20);
    TfgConfig cfg = SmallTfg(mode);
    cfg.unet.side = 4, cfg.unet.base = 8, cfg.unet.groups = 4, cfg.unet.emb = 16;
    Tfg<float> g(cfg, &rng);
    AdamOptions ao;
    ao.lr = 2e-3, ao.eps = 1e-8, ao.amsgrad = false;
    Adam<float> adam(CollectParams<float>(&g), ao);
    const int side = 4, hw = side * side;
    auto centre = [&](const Mat<float>& x, int n, int ch) {
      double v = 0;
      for (int y = 1; y < 3; ++y)
        for (int xx = 1; xx < 3; ++xx) v += x(n, ch * hw + y * side + xx);
      return v / 4;
    };
    const std::vector<uint8_t> red = {1, 0, 1, 0, 0}, blue = {0, 1, 1, 0, 0};
    for (int step = 0; step < 2000; ++step) {
      Mat<float> x = Mat<float>::Constant(16, 3 * hw, -1);
      std::vector<uint8_t> attrs;
      for (int n = 0; n < 16; ++n) {
        for (int y = 1; y < 3; ++y)
          for (int xx = 1; xx < 3; ++xx) x(n, (n % 2 ? 2 : 0) * hw + y * side + xx) = 1;
        const auto& a = n % 2 ? blue : red;
        attrs.insert(attrs.end(), a.begin(), a.end());
      }
      ZeroGrad<float>(&g);
      g.TrainBatch(x, attrs, 0.1, &rng);
      adam.Step();
    }
    for (int cls : {0, 1}) {
      Mat<float> s = g.Sample(cls ? blue : red, 8, 20, 2.0, &rng);
      int right = 0;
      for (int n = 0; n < 8; ++n) {
        const double r = centre(s, n, 0), b = centre(s, n, 2);
        right += cls ? b > 0.5 && r < 0 : r > 0.5 && b < 0;
      }
      EXPECT_GE(right, 7) << TfgConditioningName(mode) << " class " << cls << ": " << right << " of 8";
    }
  }
}

}  // namespace
}  // namespace zsnav::models
