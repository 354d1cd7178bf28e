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

}  // namespace zsnav::models
