// The 1-D temporal convolution of SAVN's learned loss (models/tcn.py):
// conv1d over a length-L signal with `in` channels (the rollout's time
// steps), kernel k, dilation, padding (k-1)*dilation on both sides, then
// the trailing padding chomped (causal). Rows are (in*L) channel-major.
#pragma once

#include "models/nn/tensor.h"

namespace zsnav::models {

template <typename S>
class TemporalConv1d {
 public:
  struct Cache {
    Mat<S> x;
  };
  TemporalConv1d() = default;
  TemporalConv1d(int in, int out, int length, int kernel, int dilation, pipeline::Rng* rng)
      : in_(in), out_(out), len_(length), k_(kernel), dil_(dilation) {
    weight.Init("weight", out, in * kernel);
    GlorotUniform(&weight.value, in * kernel, out * kernel, rng);
    bias.Init("bias", 1, out);
  }
  int length() const { return len_; }
  // Output length equals input length (causal padding, chomped).
  void Forward(const Mat<S>& x, Mat<S>* y, Cache* c) const {
    ZSNAV_CHECK_EQ(x.cols(), Eigen::Index(in_) * len_) << "TemporalConv1d::Forward(): input size";
    const int pad = (k_ - 1) * dil_;
    y->resize(x.rows(), Eigen::Index(out_) * len_);
    for (Eigen::Index n = 0; n < x.rows(); ++n)
      for (int o = 0; o < out_; ++o)
        for (int t = 0; t < len_; ++t) {
          S acc = bias.Eff()(0, o);
          for (int ci = 0; ci < in_; ++ci)
            for (int kk = 0; kk < k_; ++kk) {
              const int src = t - pad + kk * dil_;
              if (src >= 0 && src < len_) acc += weight.Eff()(o, ci * k_ + kk) * x(n, ci * len_ + src);
            }
          (*y)(n, o * len_ + t) = acc;
        }
    if (c) c->x = x;
  }
  void Backward(const Mat<S>& dy, const Cache& c, Mat<S>* dx) {
    const int pad = (k_ - 1) * dil_;
    if (dx) dx->setZero(dy.rows(), Eigen::Index(in_) * len_);
    for (Eigen::Index n = 0; n < dy.rows(); ++n)
      for (int o = 0; o < out_; ++o)
        for (int t = 0; t < len_; ++t) {
          const S g = dy(n, o * len_ + t);
          bias.grad(0, o) += g;
          for (int ci = 0; ci < in_; ++ci)
            for (int kk = 0; kk < k_; ++kk) {
              const int src = t - pad + kk * dil_;
              if (src < 0 || src >= len_) continue;
              weight.grad(o, ci * k_ + kk) += g * c.x(n, ci * len_ + src);
              if (dx) (*dx)(n, ci * len_ + src) += g * weight.Eff()(o, ci * k_ + kk);
            }
        }
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& p) { VisitWeightBias(v, p, &weight, &bias); }
  Param<S> weight, bias;

 private:
  int in_ = 0, out_ = 0, len_ = 0, k_ = 2, dil_ = 1;
};

}  // namespace zsnav::models
