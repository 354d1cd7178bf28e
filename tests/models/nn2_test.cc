// Gradient checks (label gradcheck) of BatchNorm2d, the ResNet BasicBlock,
// multi-head attention, DETR's encoder and decoder layers (post- and
// pre-norm), SAVN's temporal convolution and the backbone's pretraining
// loss; the sine embedding's values; banded and threaded convolutions
// against their references.
#include <gtest/gtest.h>

#include <set>
#include <thread>

#include "models/nn/attention.h"
#include "models/nn/batchnorm.h"
#include "models/nn/conv1d.h"
#include "models/nn/optim.h"
#include "models/nn/resnet.h"
#include "models/perception/backbone.h"
#include "tests/support/grad_check.h"

namespace zsnav::models {
namespace {

using testing::GradCheck;
using testing::GradCheckEntry;
using testing::RandomMat;
using M = Mat<double>;

template <typename Module>
void Check(Module* m, std::vector<M*> xs, std::vector<M>* dxs, const std::function<M()>& fwd,
           const std::function<void(const M&)>& back, const char* what, testing::GradCheckOptions opt = {}) {
  testing::CheckModuleGradients(m, std::move(xs), dxs, fwd, back, what, opt);
}

TEST(GradCheck, BatchNorm2dTrainingAndFoldedInference) {
  BatchNorm2d<double> bn(3, 4);
  bn.gamma.value = RandomMat(1, 3, 1) + M::Ones(1, 3);
  bn.beta.value = RandomMat(1, 3, 2);
  M x = RandomMat(5, 12, 3, 2.0);
  std::vector<M> dx;
  Check(
      &bn, {&x}, &dx,
      [&] {
        M y;
        bn.Forward(x, &y, nullptr, true);
        return y;
      },
      [&](const M& r) {
        BatchNorm2d<double>::Cache c;
        M y;
        bn.Forward(x, &y, &c, true);
        bn.Backward(r, c, &dx[0]);
      },
      "BatchNorm2d");
  // Inference: (x - running_mean) / sqrt(running_var + eps) * gamma + beta.
  bn.running_mean << 0.1, -0.2, 0.3;
  bn.running_var << 0.5, 1.5, 2.0;
  M y;
  bn.Forward(x, &y, nullptr, false);
  EXPECT_NEAR(y(2, 5), (x(2, 5) + 0.2) / std::sqrt(1.5 + 1e-5) * bn.gamma.value(0, 1) + bn.beta.value(0, 1), 1e-12);
}

TEST(GradCheck, ResNetBasicBlockIdentityAndDownsample) {
  for (int stride : {1, 2}) {
    pipeline::Rng rng(4);
    const int c = 3, oc = stride == 1 ? 3 : 4;
    BasicBlock<double> b(c, 6, 6, oc, stride, &rng);
    M x = RandomMat(2, c * 36, 5);
    std::vector<M> dx;
    Check(
        &b, {&x}, &dx,
        [&] {
          M y;
          b.Forward(x, &y, nullptr, true);
          return y;
        },
        [&](const M& r) {
          BasicBlock<double>::Cache k;
          M y;
          b.Forward(x, &y, &k, true);
          b.Backward(r, k, &dx[0]);
        },
        stride == 1 ? "BasicBlock" : "BasicBlock/2");
    int names = 0;
    for (auto* p : CollectParams<double>(&b)) names += p->name.find("downsample.0.weight") != std::string::npos;
    EXPECT_EQ(names, stride == 1 ? 0 : 1);
  }
}

TEST(GradCheck, MultiHeadAttention) {
  pipeline::Rng rng(6);
  MultiHeadAttention<double> att(8, 2, &rng);
  M q = RandomMat(3, 8, 7), k = RandomMat(5, 8, 8), v = RandomMat(5, 8, 9);
  std::vector<M> d;
  Check(
      &att, {&q, &k, &v}, &d,
      [&] {
        M o;
        att.Forward(q, k, v, &o, nullptr);
        return o;
      },
      [&](const M& r) {
        MultiHeadAttention<double>::Cache c;
        M o;
        att.Forward(q, k, v, &o, &c);
        att.Backward(r, c, &d[0], &d[1], &d[2]);
      },
      "MHA");
  // A mask of -inf hides keys: the output ignores them.
  M mask = M::Zero(3, 5);
  mask.col(4).setConstant(-std::numeric_limits<double>::infinity());
  M o1, o2, v2 = v;
  v2.row(4) *= 10;
  att.Forward(q, k, v, &o1, nullptr, &mask);
  att.Forward(q, k, v2, &o2, nullptr, &mask);
  EXPECT_LT((o1 - o2).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(GradCheck, TransformerEncoderAndDecoderLayers) {
  for (bool pre : {false, true}) {
    pipeline::Rng rng(10);
    TransformerEncoderLayer<double> enc(8, 2, 16, &rng, pre);
    M src = RandomMat(5, 8, 11), pos = RandomMat(5, 8, 12);
    std::vector<M> d;
    Check(
        &enc, {&src}, &d,
        [&] {
          M o;
          enc.Forward(src, pos, &o, nullptr);
          return o;
        },
        [&](const M& r) {
          TransformerEncoderLayer<double>::Cache c;
          M o;
          enc.Forward(src, pos, &o, &c);
          enc.Backward(r, c, &d[0]);
        },
        pre ? "encoder pre-norm" : "encoder post-norm");
    TransformerDecoderLayer<double> dec(8, 2, 16, &rng, pre);
    M tgt = RandomMat(3, 8, 13), mem = RandomMat(5, 8, 14), qpos = RandomMat(3, 8, 15);
    std::vector<M> dd;
    Check(
        &dec, {&tgt, &mem}, &dd,
        [&] {
          M o;
          dec.Forward(tgt, mem, pos, qpos, &o, nullptr);
          return o;
        },
        [&](const M& r) {
          TransformerDecoderLayer<double>::Cache c;
          M o;
          dec.Forward(tgt, mem, pos, qpos, &o, &c);
          dec.Backward(r, c, &dd[0], &dd[1]);
        },
        pre ? "decoder pre-norm" : "decoder post-norm");
  }
}

TEST(GradCheck, TemporalConv1dOfSavnsLearnedLoss) {
  pipeline::Rng rng(16);
  // 6 time steps as channels, a 20-long signal (518 in SAVN), k 2, dilation 2.
  TemporalConv1d<double> tc(6, 4, 20, 2, 2, &rng);
  M x = RandomMat(2, 120, 17);
  std::vector<M> d;
  Check(
      &tc, {&x}, &d,
      [&] {
        M y;
        tc.Forward(x, &y, nullptr);
        return y;
      },
      [&](const M& r) {
        TemporalConv1d<double>::Cache c;
        M y;
        tc.Forward(x, &y, &c);
        tc.Backward(r, c, &d[0]);
      },
      "TemporalConv1d");
  // Causal: output t depends on no input after t.
  M y1, y2, x2 = x;
  x2(0, 15) += 1;
  tc.Forward(x, &y1, nullptr);
  tc.Forward(x2, &y2, nullptr);
  for (int t = 0; t < 15; ++t) EXPECT_EQ(y1(0, t), y2(0, t));
}

TEST(GradCheck, BackbonePretrainingLoss) {
  // Presence head alone, with the cell head (a 1×1 conv on the map), with
  // the fine cell head too (a 1×1 conv on layer3's output, whose gradient
  // joins the trunk's there), and with the fine map on layer2 instead.
  for (int heads = 0; heads < 4; ++heads) {
    const bool cell_head = heads >= 1, fine_head = heads >= 2;
    const int fine_layer = heads == 3 ? 2 : 3;
    SCOPED_TRACE(heads == 0   ? "presence head only"
                 : heads == 1 ? "with the cell head"
                 : heads == 2 ? "with both cell heads"
                              : "with both cell heads, the fine one on layer2");
    pipeline::Rng rng(31);
    // A 2-wide member at 64x64: 16 x 2x2 out, layer3 8 x 4x4, layer2 4 x 8x8, 3 classes.
    BackboneT<double> net({64, 2, 3, true, cell_head, fine_head, fine_layer}, &rng);
    const int fs = fine_layer == 2 ? 8 : 4;
    ASSERT_EQ(net.fine_side(), fs);
    ASSERT_EQ(net.fine_channels(), fine_layer == 2 ? 4 : 8);
    M x = RandomMat(3, 3 * 64 * 64, 32), y = M::Zero(3, 3), yc = M::Zero(3, 3 * 2 * 2), yf = M::Zero(3, 3 * fs * fs);
    y(0, 1) = y(1, 0) = y(1, 2) = 1;
    yc(0, 1 * 4 + 3) = yc(1, 0 * 4 + 0) = yc(1, 0 * 4 + 1) = yc(1, 2 * 4 + 2) = 1;
    yf(0, 1 * fs * fs + 15) = yf(1, 0 * fs * fs + 0) = yf(1, 0 * fs * fs + 5) = yf(1, 2 * fs * fs + 10) = 1;
    const M* cells = cell_head ? &yc : nullptr;
    const M* fine = fine_head ? &yf : nullptr;
    // The heads, and the trunk's first and last tensors, and layer3's and layer2's last
    // (the gradient flows back through the whole trunk; every trunk module
    // has its own check).
    std::vector<GradCheckEntry> entries;
    for (auto* p : CollectParams<double>(&net))
      if (p->name.find("head") != std::string::npos || p->name == "conv1.weight" || p->name == "bn1.weight" ||
          p->name == "layer4.1.conv2.weight" || p->name == "layer4.1.bn2.bias" || p->name == "layer3.1.conv2.weight" ||
          p->name == "layer2.1.conv2.weight")
        entries.push_back({p->name, &p->value, &p->grad});
    ASSERT_EQ(entries.size(), size_t(8 + 2 * std::min(heads, 2)));
    testing::GradCheckOptions o;
    o.max_elements = 30;
    o.eps = 1e-5;
    o.abs_floor = 1e-7;
    o.tolerance = 1e-5;
    // The loss of a training step (on a copy: BatchNorm's running statistics
    // move), the gradients from TrainLoss itself.
    auto rep = GradCheck(o).Check(
        entries, [&] { return BackboneT<double>(net).TrainLoss(x, y, cells, fine).total(); },
        [&] {
          ZeroGrad<double>(&net);
          const auto l = net.TrainLoss(x, y, cells, fine);
          EXPECT_EQ(l.fine_cells > 0, fine_head);
        });
    EXPECT_TRUE(rep.ok) << rep.table;
    EXPECT_GT(rep.checked, 100);
  }
}

// The banded column builders (the fast path) against the whole-image ones.
TEST(Conv2d, BandedColumnsEqualWholeImageColumns) {
  for (const ConvShape& s :
       {ConvShape{3, 9, 8, 5, 3, 3, 2, 1}, ConvShape{2, 11, 7, 4, 7, 7, 2, 3}, ConvShape{4, 6, 6, 3, 3, 3, 1, 1},
        ConvShape{2, 6, 5, 3, 1, 1, 2, 0}, ConvShape{3, 5, 9, 2, 3, 3, 1, 1}, ConvShape{2, 7, 6, 3, 5, 5, 1, 2},
        ConvShape{2, 3, 4, 2, 5, 5, 1, 2}, ConvShape{2, 6, 6, 2, 3, 3, 1, 0}}) {
    const int K = s.c * s.kh * s.kw, P = s.oh() * s.ow(), ow = s.ow();
    M img = RandomMat(1, s.in_size(), 51), whole(K, P), dcols = RandomMat(K, P, 52);
    Im2Col(img.data(), s, whole.data());
    M dimg = M::Zero(1, s.in_size()), dbanded = M::Zero(1, s.in_size());
    Col2Im(dcols.data(), s, dimg.data());
    for (int band : {1, 2, s.oh()}) {
      dbanded.setZero();
      for (int y0 = 0; y0 < s.oh(); y0 += band) {
        const int y1 = std::min(s.oh(), y0 + band), np = (y1 - y0) * ow;
        M part(K, np);
        Im2ColRows(img.data(), s, y0, y1, part.data());
        EXPECT_EQ(part, whole.middleCols(y0 * ow, np)) << "band " << band << " rows " << y0;
        M dpart = dcols.middleCols(y0 * ow, np);
        Col2ImRows(dpart.data(), s, y0, y1, dbanded.data());
      }
      EXPECT_LT((dbanded - dimg).cwiseAbs().maxCoeff(), 1e-14) << "band " << band;
      // One band sums in the reference's order: the same bytes.
      if (band == s.oh()) {
        EXPECT_EQ(dbanded, dimg);
      }
    }
  }
}

TEST(Conv2d, ThreadedImagesEqualOneThread) {
  for (const ConvShape& s : {ConvShape{3, 9, 8, 5, 3, 3, 2, 1}, ConvShape{4, 5, 5, 6, 1, 1, 1, 0}}) {
    pipeline::Rng rng(41);
    Conv2d<double> one(s, &rng), three = one;
    M x = RandomMat(7, s.in_size(), 42), dy = RandomMat(7, s.out_size(), 43);
    M y1, y3, dx1, dx3;
    Conv2d<double>::Cache c1, c3;
    one.Forward(x, &y1, &c1);
    one.weight.grad.setZero(), one.bias.grad.setZero();
    one.Backward(dy, c1, &dx1);
    {
      IntraOpThreads t(3);
      EXPECT_EQ(IntraOpThreadCount(), 3);
      three.Forward(x, &y3, &c3);
      three.weight.grad.setZero(), three.bias.grad.setZero();
      three.Backward(dy, c3, &dx3);
    }
    EXPECT_EQ(IntraOpThreadCount(), 1);
    EXPECT_EQ(y1, y3) << "forward: each image is computed as with one thread";
    EXPECT_EQ(dx1, dx3);
    EXPECT_LT((one.weight.grad - three.weight.grad).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT((one.bias.grad - three.bias.grad).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_GT(one.weight.grad.norm(), 1e-3);
  }
}

TEST(GradCheck, ResNet18FamilyMemberAndTorchvisionNames) {
  // A 4-wide member at 32x32: 32 x 1x1 out, or 32 x 2x2 without the stem's
  // max-pool (stride 16), with the same parameters.
  size_t params[2] = {0, 0};
  for (bool pool : {true, false}) {
    pipeline::Rng rng(pool ? 18 : 21);
    ResNet18<double> net(32, 4, &rng, pool);
    EXPECT_EQ(net.stem_pool(), pool);
    EXPECT_EQ(net.out_channels(), 32);
    EXPECT_EQ(net.out_hw(), pool ? 1 : 2);
    for (auto* p : CollectParams<double>(&net)) params[pool] += size_t(p->value.size());
    M x = RandomMat(2, 3 * 32 * 32, pool ? 19 : 22);
    std::vector<M> d;
    Check(
        &net, {&x}, &d,
        [&] {
          M y;
          net.Forward(x, &y, nullptr, true);
          return y;
        },
        [&](const M& r) {
          ResNet18<double>::Cache k;
          M y;
          net.Forward(x, &y, &k, true);
          net.Backward(r, k, &d[0]);
        },
        pool ? "ResNet18/4" : "ResNet18/4 without the stem's max-pool",
        [] {
          // A deep composite: sample 40 entries per tensor; a larger step
          // and floor keep round-off (~|L| 1e-16 / eps) below the tolerance.
          testing::GradCheckOptions o;
          o.max_elements = 40;
          o.eps = 1e-5;
          o.abs_floor = 1e-7;
          o.tolerance = 1e-5;  // measured 2e-6 over 1,426 entries; each module alone passes 1e-6
          return o;
        }());
  }
  EXPECT_EQ(params[0], params[1]);
  {
    pipeline::Rng r4(23);
    ResNet18<float> def(96, 16, &r4, false);  // the default profile's backbone
    EXPECT_EQ(def.out_channels(), 128);
    EXPECT_EQ(def.out_hw(), 6);
  }
  // ResNet-18 itself: torchvision's parameter names and count (no fc).
  pipeline::Rng r2(20);
  ResNet18<float> full(224, 64, &r2);
  EXPECT_EQ(full.out_channels(), 512);
  EXPECT_EQ(full.out_hw(), 7);
  size_t count = 0;
  std::set<std::string> names;
  for (auto* p : CollectParams<float>(&full)) count += size_t(p->value.size()), names.insert(p->name);
  EXPECT_EQ(count, 11176512u);  // torchvision resnet18: 11,689,512 minus fc's 513,000
  for (const char* n : {"conv1.weight", "bn1.weight", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight",
                        "layer2.0.downsample.1.bias", "layer4.1.bn2.weight"})
    EXPECT_TRUE(names.count(n)) << n;
}

// Hogwild: two worker threads pull, compute their own gradients of a
// convex problem and push; the shared parameters converge and every tensor
// took every push.
TEST(Optim, SharedAdamHogwildWorkersConverge) {
  Param<float> w;
  w.Init("w", 1, 4);
  AdamOptions o;
  o.lr = 0.05;
  SharedAdam<float> shared({&w}, o);
  Mat<float> target(1, 4);
  target << 0.5f, -0.25f, 0.125f, 1.0f;
  auto worker = [&](uint64_t seed) {
    Param<float> local;
    local.Init("w", 1, 4);
    pipeline::Rng rng(seed);
    for (int i = 0; i < 400; ++i) {
      shared.Pull({&local});
      Mat<float> noise(1, 4);
      for (int k = 0; k < 4; ++k) noise(0, k) = float(rng.Uniform(-0.01, 0.01));
      local.grad = 2 * (local.value - target) + noise;
      shared.Push({&local});
    }
  };
  std::thread a(worker, 1), b(worker, 2);
  a.join();
  b.join();
  EXPECT_EQ(shared.steps(0), 800);
  EXPECT_LT((w.value - target).cwiseAbs().maxCoeff(), 0.05f) << w.value;
}

TEST(SinePositionEmbedding, ValuesOfDetrsFormula) {
  M p = SinePositionEmbedding<double>(7, 7, 128);
  ASSERT_EQ(p.rows(), 49);
  ASSERT_EQ(p.cols(), 256);
  const double scale = 2 * M_PI, ye = 3 / (7 + 1e-6) * scale, xe = 5 / (7 + 1e-6) * scale;
  // position (y=2, x=4); feature 0 = sin(y/1), 1 = cos(y/1), 2 = sin(y / 10000^(2/128)).
  EXPECT_NEAR(p(2 * 7 + 4, 0), std::sin(ye), 1e-12);
  EXPECT_NEAR(p(2 * 7 + 4, 1), std::cos(ye), 1e-12);
  EXPECT_NEAR(p(2 * 7 + 4, 2), std::sin(ye / std::pow(10000.0, 2.0 / 128)), 1e-12);
  EXPECT_NEAR(p(2 * 7 + 4, 128 + 3), std::cos(xe / std::pow(10000.0, 2.0 / 128)), 1e-12);
}

}  // namespace
}  // namespace zsnav::models
