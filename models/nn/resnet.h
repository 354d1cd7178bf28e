// The ResNet BasicBlock: conv3x3(stride) -> BN -> ReLU -> conv3x3 -> BN,
// plus the shortcut (identity, or conv1x1(stride) -> BN when the shape
// changes), then ReLU; torchvision's layout and parameter names
// (conv1, bn1, conv2, bn2, downsample.0, downsample.1).
#pragma once

#include "models/nn/batchnorm.h"
#include "models/nn/conv.h"
#include "models/nn/layers.h"

namespace zsnav::models {

template <typename S>
class BasicBlock {
 public:
  struct Cache {
    typename Conv2d<S>::Cache c1, c2, cd;
    typename BatchNorm2d<S>::Cache b1, b2, bd;
    Mat<S> a1, sum;  // after bn1 (pre-ReLU), and the residual sum (pre-ReLU)
  };
  BasicBlock() = default;
  // in: channels, height, width; out channels; stride 1 or 2.
  BasicBlock(int c, int h, int w, int oc, int stride, pipeline::Rng* rng)
      : conv1_({c, h, w, oc, 3, 3, stride, 1}, rng, false),
        conv2_({oc, conv1_.shape().oh(), conv1_.shape().ow(), oc, 3, 3, 1, 1}, rng, false),
        bn1_(oc, conv1_.shape().oh() * conv1_.shape().ow()),
        bn2_(oc, conv1_.shape().oh() * conv1_.shape().ow()),
        down_(stride != 1 || c != oc) {
    if (down_) {
      convd_ = Conv2d<S>({c, h, w, oc, 1, 1, stride, 0}, rng, false);
      bnd_ = BatchNorm2d<S>(oc, conv1_.shape().oh() * conv1_.shape().ow());
    }
  }
  int out_size() const { return conv2_.shape().out_size(); }
  int out_channels() const { return conv2_.shape().oc; }
  int out_hw() const { return conv2_.shape().oh(); }

  void Forward(const Mat<S>& x, Mat<S>* y, Cache* k, bool training) {
    Mat<S> t, a, r, u, v, sc;
    conv1_.Forward(x, &t, k ? &k->c1 : nullptr);
    bn1_.Forward(t, &a, k ? &k->b1 : nullptr, training);
    r = a.cwiseMax(S(0));
    conv2_.Forward(r, &u, k ? &k->c2 : nullptr);
    bn2_.Forward(u, &v, k ? &k->b2 : nullptr, training);
    if (down_) {
      Mat<S> d;
      convd_.Forward(x, &d, k ? &k->cd : nullptr);
      bnd_.Forward(d, &sc, k ? &k->bd : nullptr, training);
      v += sc;
    } else {
      v += x;
    }
    *y = v.cwiseMax(S(0));
    if (k) k->a1 = std::move(a), k->sum = std::move(v);
  }
  void Backward(const Mat<S>& dy, const Cache& k, Mat<S>* dx) {
    Mat<S> ds = dy.cwiseProduct((k.sum.array() > S(0)).template cast<S>().matrix());
    Mat<S> du, dr, da, dt, dx1;
    bn2_.Backward(ds, k.b2, &du);
    conv2_.Backward(du, k.c2, &dr);
    da = dr.cwiseProduct((k.a1.array() > S(0)).template cast<S>().matrix());
    bn1_.Backward(da, k.b1, &dt);
    conv1_.Backward(dt, k.c1, &dx1);
    if (down_) {
      Mat<S> dd, dxd;
      bnd_.Backward(ds, k.bd, &dd);
      convd_.Backward(dd, k.cd, &dxd);
      *dx = dx1 + dxd;
    } else {
      *dx = dx1 + ds;
    }
  }
  void ExportBuffers(const std::string& p, std::map<std::string, Mat<S>>* out) const {
    bn1_.ExportBuffers(Join(p, "bn1"), out);
    bn2_.ExportBuffers(Join(p, "bn2"), out);
    if (down_) bnd_.ExportBuffers(Join(p, "downsample.1"), out);
  }
  void ImportBuffers(const std::string& p, const std::map<std::string, Mat<S>>& in) {
    bn1_.ImportBuffers(Join(p, "bn1"), in);
    bn2_.ImportBuffers(Join(p, "bn2"), in);
    if (down_) bnd_.ImportBuffers(Join(p, "downsample.1"), in);
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& p) {
    conv1_.VisitParameters(v, Join(p, "conv1"));
    bn1_.VisitParameters(v, Join(p, "bn1"));
    conv2_.VisitParameters(v, Join(p, "conv2"));
    bn2_.VisitParameters(v, Join(p, "bn2"));
    if (down_) {
      convd_.VisitParameters(v, Join(p, "downsample.0"));
      bnd_.VisitParameters(v, Join(p, "downsample.1"));
    }
  }

 private:
  Conv2d<S> conv1_, conv2_, convd_;
  BatchNorm2d<S> bn1_, bn2_, bnd_;
  bool down_ = false;
};

// The ResNet-18 trunk of torchvision (no pooling head, no fc): conv1 7x7/2,
// bn1, ReLU, max-pool 3x3/2, layer1..layer4 of two BasicBlocks each with
// widths w, 2w, 4w, 8w (w = 64: ResNet-18 itself; smaller w for the family's
// smaller members). 224x224 in -> 8w x 7x7 out. Parameter names as
// torchvision's state_dict ("layer2.0.downsample.0.weight").
// stem_pool = false drops the max-pool (as ResNets for small images do):
// the trunk's stride is 16, so a 96² frame gives the 6×6 map that a 192²
// one gives with the pool, at a quarter of the stem's work; the parameters
// are the same.
template <typename S>
class ResNet18 {
 public:
  struct Cache {
    typename Conv2d<S>::Cache c1;
    typename BatchNorm2d<S>::Cache b1;
    typename Pool2d<S>::Cache pool;
    Mat<S> a1;
    std::vector<typename BasicBlock<S>::Cache> blocks;
  };
  ResNet18(int size, int width, pipeline::Rng* rng, bool stem_pool = true)
      : conv1_({3, size, size, width, 7, 7, 2, 3}, rng, false),
        bn1_(width, conv1_.shape().oh() * conv1_.shape().ow()),
        pool_(PoolKind::kMax, {width, conv1_.shape().oh(), conv1_.shape().ow(), width, 3, 3, 2, 1}),
        stem_pool_(stem_pool) {
    int c = width, h = stem_pool ? pool_.shape().oh() : conv1_.shape().oh();
    for (int stage = 0; stage < 4; ++stage) {
      const int oc = width << stage, stride = stage == 0 ? 1 : 2;
      blocks_.emplace_back(c, h, h, oc, stride, rng);
      h = (h + 2 - 3) / stride + 1;
      blocks_.emplace_back(oc, h, h, oc, 1, rng);
      c = oc;
    }
    out_c_ = c, out_hw_ = h;
  }
  int out_channels() const { return out_c_; }
  int out_hw() const { return out_hw_; }
  // Layer l's output (l in 1..4; layer3's is the map before the last
  // stride: twice the side, half the channels).
  int layer_channels(int l) const { return blocks_[LastBlock(l)].out_channels(); }
  int layer_hw(int l) const { return blocks_[LastBlock(l)].out_hw(); }
  bool stem_pool() const { return stem_pool_; }

  // With `tap`, also layer `tap_layer`'s output (a copy, in training too).
  void Forward(const Mat<S>& x, Mat<S>* y, Cache* k, bool training, Mat<S>* tap = nullptr, int tap_layer = 3) {
    Mat<S> t, a, r, p;
    conv1_.Forward(x, &t, k ? &k->c1 : nullptr);
    bn1_.Forward(t, &a, k ? &k->b1 : nullptr, training);
    r = a.cwiseMax(S(0));
    if (stem_pool_)
      pool_.Forward(r, &p, k ? &k->pool : nullptr);
    else
      p = std::move(r);
    if (k) k->a1 = std::move(a), k->blocks.resize(blocks_.size());
    for (size_t i = 0; i < blocks_.size(); ++i) {
      Mat<S> o;
      blocks_[i].Forward(p, &o, k ? &k->blocks[i] : nullptr, training);
      p = std::move(o);
      if (tap && i == LastBlock(tap_layer)) *tap = p;
    }
    *y = std::move(p);
  }
  // With `dtap`, the loss also depends on layer `tap_layer`'s output
  // (Forward's `tap`) with that gradient.
  void Backward(const Mat<S>& dy, const Cache& k, Mat<S>* dx, const Mat<S>* dtap = nullptr, int tap_layer = 3) {
    Mat<S> g = dy;
    for (size_t i = blocks_.size(); i-- > 0;) {
      if (dtap && i == LastBlock(tap_layer)) g += *dtap;
      Mat<S> d;
      blocks_[i].Backward(g, k.blocks[i], &d);
      g = std::move(d);
    }
    Mat<S> dr, da, dt;
    if (stem_pool_)
      pool_.Backward(g, k.pool, &dr);
    else
      dr = std::move(g);
    da = dr.cwiseProduct((k.a1.array() > S(0)).template cast<S>().matrix());
    bn1_.Backward(da, k.b1, &dt);
    conv1_.Backward(dt, k.c1, dx);
  }
  // BatchNorm running statistics by torchvision name ("layer1.0.bn1.running_mean").
  void ExportBuffers(std::map<std::string, Mat<S>>* out) const {
    bn1_.ExportBuffers("bn1", out);
    for (size_t i = 0; i < blocks_.size(); ++i) blocks_[i].ExportBuffers(BlockName(i), out);
  }
  void ImportBuffers(const std::map<std::string, Mat<S>>& in) {
    bn1_.ImportBuffers("bn1", in);
    for (size_t i = 0; i < blocks_.size(); ++i) blocks_[i].ImportBuffers(BlockName(i), in);
  }
  static size_t LastBlock(int layer) {
    ZSNAV_CHECK(layer >= 1 && layer <= 4) << "ResNet18: layer " << layer << ", expected 1..4";
    return size_t(2 * layer - 1);
  }
  static std::string BlockName(size_t i) { return "layer" + std::to_string(i / 2 + 1) + "." + std::to_string(i % 2); }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& p) {
    conv1_.VisitParameters(v, Join(p, "conv1"));
    bn1_.VisitParameters(v, Join(p, "bn1"));
    for (size_t i = 0; i < blocks_.size(); ++i)
      blocks_[i].VisitParameters(v,
                                 Join(p, ("layer" + std::to_string(i / 2 + 1) + "." + std::to_string(i % 2)).c_str()));
  }

 private:
  Conv2d<S> conv1_;
  BatchNorm2d<S> bn1_;
  Pool2d<S> pool_;
  bool stem_pool_ = true;
  std::vector<BasicBlock<S>> blocks_;
  int out_c_ = 0, out_hw_ = 0;
};

}  // namespace zsnav::models
