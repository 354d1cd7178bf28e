// BatchNorm2d over channel-major image rows (N, C*H*W): batch statistics in
// training (biased variance to normalise, unbiased to update the running
// estimate, momentum 0.1 as PyTorch), running statistics folded into a
// per-channel scale and shift at inference.
#pragma once

#include <cmath>
#include <map>

#include "models/nn/tensor.h"

namespace zsnav::models {

template <typename S>
class BatchNorm2d {
 public:
  struct Cache {
    Mat<S> xhat;
    Vec<S> rstd;
  };
  BatchNorm2d() = default;
  BatchNorm2d(int channels, int hw, double eps = 1e-5, double momentum = 0.1)
      : c_(channels), hw_(hw), eps_(eps), momentum_(momentum) {
    gamma.Init("weight", 1, channels);
    gamma.value.setOnes();
    beta.Init("bias", 1, channels);
    running_mean = Vec<S>::Zero(channels);
    running_var = Vec<S>::Ones(channels);
  }

  // training: batch statistics (and the running update, unless cache is
  // null, so that a gradient check's repeated forwards do not drift).
  void Forward(const Mat<S>& x, Mat<S>* y, Cache* cache, bool training) {
    ZSNAV_CHECK_EQ(x.cols(), Eigen::Index(c_) * hw_) << "BatchNorm2d::Forward(): input size";
    y->resize(x.rows(), x.cols());
    if (!training) {
      for (int c = 0; c < c_; ++c) {
        const S scale = gamma.Eff()(0, c) / std::sqrt(running_var(c) + S(eps_));
        const S shift = beta.Eff()(0, c) - running_mean(c) * scale;
        y->middleCols(c * hw_, hw_) = (x.middleCols(c * hw_, hw_).array() * scale + shift).matrix();
      }
      return;
    }
    const double M = double(x.rows()) * hw_;
    Mat<S> xhat(x.rows(), x.cols());
    Vec<S> rstd(c_);
    for (int c = 0; c < c_; ++c) {
      auto blk = x.middleCols(c * hw_, hw_);
      const S mean = blk.sum() / S(M);
      const S var = (blk.array() - mean).square().sum() / S(M);
      rstd(c) = S(1) / std::sqrt(var + S(eps_));
      xhat.middleCols(c * hw_, hw_) = ((blk.array() - mean) * rstd(c)).matrix();
      y->middleCols(c * hw_, hw_) =
          (xhat.middleCols(c * hw_, hw_).array() * gamma.Eff()(0, c) + beta.Eff()(0, c)).matrix();
      if (cache) {
        running_mean(c) = S(1 - momentum_) * running_mean(c) + S(momentum_) * mean;
        running_var(c) = S(1 - momentum_) * running_var(c) + S(momentum_) * var * S(M / std::max(1.0, M - 1));
      }
    }
    if (cache) cache->xhat = std::move(xhat), cache->rstd = std::move(rstd);
  }
  void Backward(const Mat<S>& dy, const Cache& k, Mat<S>* dx) {
    dx->resize(dy.rows(), dy.cols());
    const S M = S(double(dy.rows()) * hw_);
    for (int c = 0; c < c_; ++c) {
      auto g = dy.middleCols(c * hw_, hw_);
      auto xh = k.xhat.middleCols(c * hw_, hw_);
      const S sg = g.sum(), sgx = (g.array() * xh.array()).sum();
      gamma.grad(0, c) += sgx;
      beta.grad(0, c) += sg;
      const S gm = gamma.Eff()(0, c);
      dx->middleCols(c * hw_, hw_) = ((g.array() * M - sg - xh.array() * sgx) * (gm * k.rstd(c) / M)).matrix();
    }
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix) {
    gamma.name = Join(prefix, "weight");
    beta.name = Join(prefix, "bias");
    v->Visit(&gamma);
    v->Visit(&beta);
  }
  // Running statistics for checkpoints: (prefix.running_mean, (1, C)), ...
  void ExportBuffers(const std::string& prefix, std::map<std::string, Mat<S>>* out) const {
    (*out)[Join(prefix, "running_mean")] = running_mean;
    (*out)[Join(prefix, "running_var")] = running_var;
  }
  void ImportBuffers(const std::string& prefix, const std::map<std::string, Mat<S>>& in) {
    running_mean = in.at(Join(prefix, "running_mean"));
    running_var = in.at(Join(prefix, "running_var"));
  }
  Param<S> gamma, beta;
  Vec<S> running_mean, running_var;  // buffers (saved with checkpoints by the owner)

 private:
  int c_ = 0, hw_ = 1;
  double eps_ = 1e-5, momentum_ = 0.1;
};

}  // namespace zsnav::models
