// The float instantiation against the double one (STYLE's float smoke
// check): the same weights and inputs give outputs and gradients that agree
// to float precision, so no module has a float-only bug. Also the
// numerical-health check.
#include <gtest/gtest.h>

#include "models/nn/attention.h"
#include "models/nn/conv.h"
#include "models/nn/layers.h"
#include "models/nn/lstm.h"
#include "models/nn/optim.h"
#include "tests/support/grad_check.h"

namespace zsnav::models {
namespace {

using testing::RandomMat;
using M = Mat<double>;
using F = Mat<float>;

// Copies double parameters into the float module (same visiting order).
template <typename MD, typename MF>
void CopyWeights(MD* d, MF* f) {
  auto pd = CollectParams<double>(d);
  auto pf = CollectParams<float>(f);
  ASSERT_EQ(pd.size(), pf.size());
  for (size_t i = 0; i < pd.size(); ++i) pf[i]->value = pd[i]->value.template cast<float>();
}

template <typename MD, typename MF>
void ExpectGradsClose(MD* d, MF* f, double tol, const char* what) {
  auto pd = CollectParams<double>(d);
  auto pf = CollectParams<float>(f);
  for (size_t i = 0; i < pd.size(); ++i) {
    const double scale = std::max(1.0, pd[i]->grad.cwiseAbs().maxCoeff());
    EXPECT_LT((pf[i]->grad.template cast<double>() - pd[i]->grad).cwiseAbs().maxCoeff() / scale, tol)
        << what << " " << pd[i]->name;
  }
}

double MaxRel(const F& a, const M& b) {
  return (a.cast<double>() - b).cwiseAbs().maxCoeff() / std::max(1.0, b.cwiseAbs().maxCoeff());
}

TEST(FloatSmoke, LinearConvLayerNormLstmAttention) {
  pipeline::Rng r1(1), r2(1);
  {
    Linear<double> d(7, 5, &r1);
    Linear<float> f(7, 5, &r2);
    CopyWeights(&d, &f);
    M x = RandomMat(3, 7, 2), y, dy = RandomMat(3, 5, 3), dx;
    F xf = x.cast<float>(), yf, dxf;
    Linear<double>::Cache cd;
    Linear<float>::Cache cf;
    d.Forward(x, &y, &cd);
    f.Forward(xf, &yf, &cf);
    d.Backward(dy, cd, &dx);
    f.Backward(dy.cast<float>(), cf, &dxf);
    EXPECT_LT(MaxRel(yf, y), 1e-5);
    EXPECT_LT(MaxRel(dxf, dx), 1e-5);
    ExpectGradsClose(&d, &f, 1e-5, "Linear");
  }
  {
    ConvShape s{3, 9, 8, 4, 3, 3, 2, 1};
    Conv2d<double> d(s, &r1);
    Conv2d<float> f(s, &r2);
    CopyWeights(&d, &f);
    M x = RandomMat(2, s.in_size(), 4), y, dy, dx;
    F yf, dxf;
    Conv2d<double>::Cache cd;
    Conv2d<float>::Cache cf;
    d.Forward(x, &y, &cd);
    f.Forward(x.cast<float>(), &yf, &cf);
    dy = RandomMat(2, s.out_size(), 5);
    d.Backward(dy, cd, &dx);
    f.Backward(dy.cast<float>(), cf, &dxf);
    EXPECT_LT(MaxRel(yf, y), 1e-5);
    EXPECT_LT(MaxRel(dxf, dx), 1e-5);
    ExpectGradsClose(&d, &f, 1e-5, "Conv2d");
  }
  {
    LayerNorm<double> d(6);
    LayerNorm<float> f(6);
    M x = RandomMat(4, 6, 6, 3.0), y, dy = RandomMat(4, 6, 7), dx;
    F yf, dxf;
    LayerNorm<double>::Cache cd;
    LayerNorm<float>::Cache cf;
    d.Forward(x, &y, &cd);
    f.Forward(x.cast<float>(), &yf, &cf);
    d.Backward(dy, cd, &dx);
    f.Backward(dy.cast<float>(), cf, &dxf);
    EXPECT_LT(MaxRel(yf, y), 1e-5);
    EXPECT_LT(MaxRel(dxf, dx), 1e-4);
  }
  {
    LSTMCell<double> d(5, 4, &r1);
    LSTMCell<float> f(5, 4, &r2);
    CopyWeights(&d, &f);
    M x = RandomMat(2, 5, 8), h = RandomMat(2, 4, 9), c = RandomMat(2, 4, 10), hn, cn, dx, dh, dc;
    F hf, cf2, dxf, dhf, dcf;
    LSTMCell<double>::Cache kd;
    LSTMCell<float>::Cache kf;
    d.Forward(x, h, c, &hn, &cn, &kd);
    f.Forward(x.cast<float>(), h.cast<float>(), c.cast<float>(), &hf, &cf2, &kf);
    M gh = RandomMat(2, 4, 11), gc = RandomMat(2, 4, 12);
    d.Backward(gh, gc, kd, &dx, &dh, &dc);
    f.Backward(gh.cast<float>(), gc.cast<float>(), kf, &dxf, &dhf, &dcf);
    EXPECT_LT(MaxRel(hf, hn), 1e-5);
    EXPECT_LT(MaxRel(dxf, dx), 1e-5);
    ExpectGradsClose(&d, &f, 1e-5, "LSTMCell");
  }
  {
    TransformerEncoderLayer<double> d(8, 2, 16, &r1);
    TransformerEncoderLayer<float> f(8, 2, 16, &r2);
    CopyWeights(&d, &f);
    M src = RandomMat(5, 8, 13), pos = RandomMat(5, 8, 14), y, dy = RandomMat(5, 8, 15), dx;
    F yf, dxf;
    TransformerEncoderLayer<double>::Cache cd;
    TransformerEncoderLayer<float>::Cache cf;
    d.Forward(src, pos, &y, &cd);
    f.Forward(src.cast<float>(), pos.cast<float>(), &yf, &cf);
    d.Backward(dy, cd, &dx);
    f.Backward(dy.cast<float>(), cf, &dxf);
    EXPECT_LT(MaxRel(yf, y), 1e-4);
    EXPECT_LT(MaxRel(dxf, dx), 1e-3);
    ExpectGradsClose(&d, &f, 1e-3, "encoder");
  }
}

TEST(NumericalHealth, NonFiniteGradientNamesStepAndModule) {
  Param<float> a, b;
  a.Init("policy.weight", 2, 2);
  b.Init("lstm.w_ih", 2, 2);
  EXPECT_TRUE(CheckFiniteGradients<float>({&a, &b}, 7).ok());
  b.grad(1, 0) = std::numeric_limits<float>::quiet_NaN();
  auto s = CheckFiniteGradients<float>({&a, &b}, 7);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("step 7: non-finite gradient in 'lstm.w_ih'"), std::string::npos) << s.message();
}

}  // namespace
}  // namespace zsnav::models
