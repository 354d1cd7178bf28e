// Dense layers: Linear, element-wise activations, Dropout, LayerNorm,
// Embedding. Conventions in tensor.h.
#pragma once

#include <cmath>

#include "models/nn/eigen_gemm.h"
#include "models/nn/tensor.h"

namespace zsnav::models {

// y = x W^T + b; W is (out, in) as in PyTorch, b is (1, out).
template <typename S>
class Linear {
 public:
  struct Cache {
    Mat<S> x;
  };
  Linear() = default;
  Linear(int in, int out, pipeline::Rng* rng, bool bias = true) : in_(in), out_(out), has_bias_(bias) {
    weight.Init("weight", out, in);
    GlorotUniform(&weight.value, in, out, rng);
    if (bias) this->bias.Init("bias", 1, out);
  }
  int in() const { return in_; }
  int out() const { return out_; }

  void Forward(const Mat<S>& x, Mat<S>* y, Cache* cache) const {
    ZSNAV_CHECK_EQ(x.cols(), in_) << "Linear::Forward(): input width";
    y->resize(x.rows(), out_);
    const Mat<S>& w = weight.Eff();
    Gemm<S>(x.rows(), out_, in_, x.data(), in_, false, w.data(), in_, true, y->data(), out_, false);  // x W^T
    if (has_bias_) y->rowwise() += bias.Eff().row(0);
    if (cache) cache->x = x;
  }
  void Backward(const Mat<S>& dy, const Cache& c, Mat<S>* dx) {
    ZSNAV_CHECK_EQ(dy.rows(), c.x.rows()) << "Linear::Backward(): batch";
    const Eigen::Index n = dy.rows();
    Gemm<S>(out_, in_, n, dy.data(), out_, true, c.x.data(), in_, false, weight.grad.data(), in_, true);  // += dy^T x
    if (has_bias_) bias.grad.row(0) += dy.colwise().sum();
    if (dx) {
      dx->resize(n, in_);
      Gemm<S>(n, in_, out_, dy.data(), out_, false, weight.Eff().data(), in_, false, dx->data(), in_, false);  // dy W
    }
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix) {
    VisitWeightBias(v, prefix, &weight, has_bias_ ? &bias : nullptr);
  }

  Param<S> weight, bias;

 private:
  int in_ = 0, out_ = 0;
  bool has_bias_ = true;
};

enum class Act { kReLU, kLeakyReLU, kSigmoid, kTanh, kGELU, kSiLU };

// Element-wise activation; the cache keeps the input.
template <typename S>
class Activation {
 public:
  struct Cache {
    Mat<S> x;
  };
  explicit Activation(Act a = Act::kReLU, double slope = 0.01) : a_(a), slope_(static_cast<S>(slope)) {}
  void Forward(const Mat<S>& x, Mat<S>* y, Cache* cache) const {
    *y = x.unaryExpr([this](S v) { return F(v); });
    if (cache) cache->x = x;
  }
  void Backward(const Mat<S>& dy, const Cache& c, Mat<S>* dx) const {
    *dx = dy.cwiseProduct(c.x.unaryExpr([this](S v) { return dF(v); }));
  }
  void VisitParameters(ParameterVisitor<S>*, const std::string&) {}

  S F(S v) const {
    switch (a_) {
      case Act::kReLU:
        return v > 0 ? v : S(0);
      case Act::kLeakyReLU:
        return v > 0 ? v : slope_ * v;
      case Act::kSigmoid:
        return S(1) / (S(1) + std::exp(-v));
      case Act::kTanh:
        return std::tanh(v);
      case Act::kGELU:
        return S(0.5) * v * (S(1) + std::erf(v / std::sqrt(S(2))));  // exact GELU
      case Act::kSiLU:
        return v / (S(1) + std::exp(-v));
    }
    return v;
  }
  S dF(S v) const {
    switch (a_) {
      case Act::kReLU:
        return v > 0 ? S(1) : S(0);
      case Act::kLeakyReLU:
        return v > 0 ? S(1) : slope_;
      case Act::kSigmoid: {
        S s = F(v);
        return s * (S(1) - s);
      }
      case Act::kTanh: {
        S t = std::tanh(v);
        return S(1) - t * t;
      }
      case Act::kGELU: {
        const S cdf = S(0.5) * (S(1) + std::erf(v / std::sqrt(S(2))));
        const S pdf = std::exp(-S(0.5) * v * v) / std::sqrt(S(2) * S(M_PI));
        return cdf + v * pdf;
      }
      case Act::kSiLU: {
        const S sg = S(1) / (S(1) + std::exp(-v));
        return sg * (S(1) + v * (S(1) - sg));
      }
    }
    return S(1);
  }

 private:
  Act a_;
  S slope_;
};

// Inverted dropout with a seeded mask (the cache keeps it). In evaluation
// mode (training = false) it is the identity.
template <typename S>
class Dropout {
 public:
  struct Cache {
    Mat<S> mask;
  };
  explicit Dropout(double p = 0.25) : p_(p) {}
  void Forward(const Mat<S>& x, Mat<S>* y, Cache* cache, bool training, pipeline::Rng* rng) const {
    if (!training || p_ == 0) {
      *y = x;
      if (cache) cache->mask = Mat<S>::Ones(x.rows(), x.cols());
      return;
    }
    Mat<S> mask(x.rows(), x.cols());
    const S keep = static_cast<S>(1.0 / (1.0 - p_));
    for (Eigen::Index i = 0; i < mask.size(); ++i) mask.data()[i] = rng->Uniform() < p_ ? S(0) : keep;
    *y = x.cwiseProduct(mask);
    if (cache) cache->mask = std::move(mask);
  }
  void Backward(const Mat<S>& dy, const Cache& c, Mat<S>* dx) const { *dx = dy.cwiseProduct(c.mask); }
  void VisitParameters(ParameterVisitor<S>*, const std::string&) {}

 private:
  double p_;
};

// Layer normalisation over each row, with gain and bias.
template <typename S>
class LayerNorm {
 public:
  struct Cache {
    Mat<S> xhat;
    Mat<S> rstd;  // (N, 1)
  };
  LayerNorm() = default;
  explicit LayerNorm(int dim, double eps = 1e-5) : dim_(dim), eps_(static_cast<S>(eps)) {
    gain.Init("weight", 1, dim);
    gain.value.setOnes();
    bias.Init("bias", 1, dim);
  }
  void Forward(const Mat<S>& x, Mat<S>* y, Cache* cache) const {
    ZSNAV_CHECK_EQ(x.cols(), dim_) << "LayerNorm::Forward(): width";
    const Eigen::Index n = x.rows();
    Mat<S> xhat(n, dim_), rstd(n, 1);
    for (Eigen::Index i = 0; i < n; ++i) {
      const S mean = x.row(i).mean();
      const S var = (x.row(i).array() - mean).square().mean();
      rstd(i, 0) = S(1) / std::sqrt(var + eps_);
      xhat.row(i) = (x.row(i).array() - mean) * rstd(i, 0);
    }
    *y = (xhat.array().rowwise() * gain.Eff().row(0).array()).rowwise() + bias.Eff().row(0).array();
    if (cache) cache->xhat = std::move(xhat), cache->rstd = std::move(rstd);
  }
  void Backward(const Mat<S>& dy, const Cache& c, Mat<S>* dx) {
    gain.grad.row(0) += dy.cwiseProduct(c.xhat).colwise().sum();
    bias.grad.row(0) += dy.colwise().sum();
    Mat<S> g = dy.array().rowwise() * gain.Eff().row(0).array();
    dx->resize(dy.rows(), dim_);
    for (Eigen::Index i = 0; i < dy.rows(); ++i) {
      const S mg = g.row(i).mean(), mgx = g.row(i).cwiseProduct(c.xhat.row(i)).mean();
      dx->row(i) = (g.row(i).array() - mg - c.xhat.row(i).array() * mgx) * c.rstd(i, 0);
    }
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix) {
    gain.name = Join(prefix, "weight");
    bias.name = Join(prefix, "bias");
    v->Visit(&gain);
    v->Visit(&bias);
  }
  Param<S> gain, bias;

 private:
  int dim_ = 0;
  S eps_ = S(1e-5);
};

// Rows of a table by index.
template <typename S>
class Embedding {
 public:
  struct Cache {
    std::vector<int> ids;
  };
  Embedding() = default;
  Embedding(int count, int dim, pipeline::Rng* rng) : count_(count) {
    table.Init("weight", count, dim);
    for (Eigen::Index i = 0; i < table.value.size(); ++i) table.value.data()[i] = static_cast<S>(rng->Normal());
  }
  void Forward(const std::vector<int>& ids, Mat<S>* y, Cache* cache) const {
    y->resize(Eigen::Index(ids.size()), table.value.cols());
    for (size_t i = 0; i < ids.size(); ++i) {
      ZSNAV_CHECK(ids[i] >= 0 && ids[i] < count_) << "Embedding::Forward(): id " << ids[i];
      y->row(Eigen::Index(i)) = table.Eff().row(ids[i]);
    }
    if (cache) cache->ids = ids;
  }
  void Backward(const Mat<S>& dy, const Cache& c) {
    for (size_t i = 0; i < c.ids.size(); ++i) table.grad.row(c.ids[i]) += dy.row(Eigen::Index(i));
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix) {
    table.name = Join(prefix, "weight");
    v->Visit(&table);
  }
  Param<S> table;

 private:
  int count_ = 0;
};

}  // namespace zsnav::models
