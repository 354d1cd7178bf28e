// A small UNet for denoising diffusion (Ho et al. 2020's, reduced): group
// normalisation, SiLU, residual blocks that add a per-channel projection of
// an embedding (timestep and condition), strided-convolution downsampling,
// nearest upsampling and skip connections concatenated along channels
// (channel-major rows make that a concatenation of row segments).
// Conventions in tensor.h; every module here is gradient-checked (nn4_test).
#pragma once

#include <cmath>
#include <vector>

#include "models/nn/conv.h"
#include "models/nn/layers.h"

namespace zsnav::models {

// GroupNorm (Wu & He 2018) on rows (N, C*HW): each item's C channels in G
// groups, each normalised over its (C/G)·HW values; per-channel gain and bias.
template <typename S>
class GroupNorm {
 public:
  struct Cache {
    Mat<S> xhat, rstd;  // rstd (N, G)
  };
  GroupNorm() = default;
  GroupNorm(int channels, int hw, int groups, double eps = 1e-5)
      : c_(channels), hw_(hw), g_(groups), eps_(static_cast<S>(eps)) {
    ZSNAV_CHECK(groups > 0 && channels % groups == 0) << "GroupNorm: " << channels << " channels in " << groups
                                                     << " groups";
    gain.Init("weight", 1, channels);
    gain.value.setOnes();
    bias.Init("bias", 1, channels);
  }
  void Forward(const Mat<S>& x, Mat<S>* y, Cache* cache) const {
    ZSNAV_CHECK_EQ(x.cols(), Eigen::Index(c_) * hw_) << "GroupNorm::Forward(): width";
    const int len = c_ / g_ * hw_;
    Mat<S> xhat(x.rows(), x.cols()), rstd(x.rows(), g_);
    y->resize(x.rows(), x.cols());
    for (Eigen::Index n = 0; n < x.rows(); ++n)
      for (int g = 0; g < g_; ++g) {
        const auto seg = x.row(n).segment(Eigen::Index(g) * len, len);
        const S mean = seg.mean(), var = (seg.array() - mean).square().mean();
        rstd(n, g) = S(1) / std::sqrt(var + eps_);
        xhat.row(n).segment(Eigen::Index(g) * len, len) = (seg.array() - mean) * rstd(n, g);
      }
    const Mat<S>& w = gain.Eff();
    const Mat<S>& b = bias.Eff();
    for (Eigen::Index n = 0; n < x.rows(); ++n)
      for (int c = 0; c < c_; ++c)
        y->row(n).segment(Eigen::Index(c) * hw_, hw_) =
            xhat.row(n).segment(Eigen::Index(c) * hw_, hw_).array() * w(0, c) + b(0, c);
    if (cache) cache->xhat = std::move(xhat), cache->rstd = std::move(rstd);
  }
  void Backward(const Mat<S>& dy, const Cache& k, Mat<S>* dx) {
    const int len = c_ / g_ * hw_;
    const Mat<S>& w = gain.Eff();
    Mat<S> gy(dy.rows(), dy.cols());
    for (Eigen::Index n = 0; n < dy.rows(); ++n)
      for (int c = 0; c < c_; ++c) {
        const auto d = dy.row(n).segment(Eigen::Index(c) * hw_, hw_);
        gain.grad(0, c) += d.cwiseProduct(k.xhat.row(n).segment(Eigen::Index(c) * hw_, hw_)).sum();
        bias.grad(0, c) += d.sum();
        gy.row(n).segment(Eigen::Index(c) * hw_, hw_) = d * w(0, c);
      }
    dx->resize(dy.rows(), dy.cols());
    for (Eigen::Index n = 0; n < dy.rows(); ++n)
      for (int g = 0; g < g_; ++g) {
        const Eigen::Index o = Eigen::Index(g) * len;
        const auto gs = gy.row(n).segment(o, len);
        const auto xs = k.xhat.row(n).segment(o, len);
        const S mg = gs.mean(), mgx = gs.cwiseProduct(xs).mean();
        dx->row(n).segment(o, len) = (gs.array() - mg - xs.array() * mgx) * k.rstd(n, g);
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
  int c_ = 1, hw_ = 1, g_ = 1;
  S eps_ = S(1e-5);
};

// Nearest-neighbour 2× upsampling: (N, C*H*W) -> (N, C*2H*2W).
template <typename S>
struct Upsample2x {
  int c = 1, h = 1, w = 1;
  void Forward(const Mat<S>& x, Mat<S>* y) const {
    y->resize(x.rows(), Eigen::Index(c) * 4 * h * w);
    for (Eigen::Index n = 0; n < x.rows(); ++n)
      for (int k = 0; k < c; ++k)
        for (int yy = 0; yy < 2 * h; ++yy)
          for (int xx = 0; xx < 2 * w; ++xx)
            (*y)(n, (k * 2 * h + yy) * 2 * w + xx) = x(n, (k * h + yy / 2) * w + xx / 2);
  }
  void Backward(const Mat<S>& dy, Mat<S>* dx) const {
    dx->setZero(dy.rows(), Eigen::Index(c) * h * w);
    for (Eigen::Index n = 0; n < dy.rows(); ++n)
      for (int k = 0; k < c; ++k)
        for (int yy = 0; yy < 2 * h; ++yy)
          for (int xx = 0; xx < 2 * w; ++xx)
            (*dx)(n, (k * h + yy / 2) * w + xx / 2) += dy(n, (k * 2 * h + yy) * 2 * w + xx);
  }
};

// The transformer's sinusoidal embedding of integer timesteps (DDPM's):
// row i is [sin(t_i f_k), cos(t_i f_k)], f_k = 10000^(−k / (dim/2)).
template <typename S>
Mat<S> TimestepEmbedding(const std::vector<int>& t, int dim) {
  const int half = dim / 2;
  Mat<S> e = Mat<S>::Zero(Eigen::Index(t.size()), dim);
  for (size_t i = 0; i < t.size(); ++i)
    for (int k = 0; k < half; ++k) {
      const double f = std::exp(-std::log(10000.0) * k / std::max(1, half)), a = t[i] * f;
      e(Eigen::Index(i), k) = static_cast<S>(std::sin(a));
      e(Eigen::Index(i), half + k) = static_cast<S>(std::cos(a));
    }
  return e;
}

// h = conv1(SiLU(norm1(x))) + Linear(SiLU(emb)) per channel;
// y = conv2(SiLU(norm2(h))) + skip(x), skip a 1×1 convolution when the
// channel counts differ.
template <typename S>
class ResBlock {
 public:
  struct Cache {
    typename GroupNorm<S>::Cache n1, n2;
    typename Activation<S>::Cache a1, a2, ae;
    typename Conv2d<S>::Cache c1, c2, skip;
    typename Linear<S>::Cache proj;
  };
  ResBlock() = default;
  ResBlock(int in, int out, int side, int emb_dim, int groups, pipeline::Rng* rng)
      : in_(in), out_(out), hw_(side * side),
        norm1_(in, side * side, groups),
        conv1_(ConvShape{in, side, side, out, 3, 3, 1, 1}, rng),
        proj_(emb_dim, out, rng),
        norm2_(out, side * side, groups),
        conv2_(ConvShape{out, side, side, out, 3, 3, 1, 1}, rng) {
    if (in != out) skip_ = Conv2d<S>(ConvShape{in, side, side, out, 1, 1, 1, 0}, rng);
  }
  int out_channels() const { return out_; }

  void Forward(const Mat<S>& x, const Mat<S>& emb, Mat<S>* y, Cache* c) const {
    Mat<S> h, a, e, ae;
    norm1_.Forward(x, &h, c ? &c->n1 : nullptr);
    act_.Forward(h, &a, c ? &c->a1 : nullptr);
    conv1_.Forward(a, &h, c ? &c->c1 : nullptr);
    act_.Forward(emb, &ae, c ? &c->ae : nullptr);
    proj_.Forward(ae, &e, c ? &c->proj : nullptr);
    for (Eigen::Index n = 0; n < h.rows(); ++n)
      for (int k = 0; k < out_; ++k) h.row(n).segment(Eigen::Index(k) * hw_, hw_).array() += e(n, k);
    norm2_.Forward(h, &a, c ? &c->n2 : nullptr);
    act_.Forward(a, &h, c ? &c->a2 : nullptr);
    conv2_.Forward(h, y, c ? &c->c2 : nullptr);
    if (in_ != out_) {
      Mat<S> s;
      skip_.Forward(x, &s, c ? &c->skip : nullptr);
      *y += s;
    } else {
      *y += x;
    }
  }
  // dx is written; demb accumulates (+=), sized like the embedding.
  void Backward(const Mat<S>& dy, const Cache& c, Mat<S>* dx, Mat<S>* demb) {
    Mat<S> d, d2, de;
    conv2_.Backward(dy, c.c2, &d);
    act_.Backward(d, c.a2, &d2);
    norm2_.Backward(d2, c.n2, &d);  // d: the gradient of h after the embedding's add
    Mat<S> dproj(d.rows(), out_);
    for (Eigen::Index n = 0; n < d.rows(); ++n)
      for (int k = 0; k < out_; ++k) dproj(n, k) = d.row(n).segment(Eigen::Index(k) * hw_, hw_).sum();
    proj_.Backward(dproj, c.proj, &de);
    act_.Backward(de, c.ae, &d2);
    *demb += d2;
    conv1_.Backward(d, c.c1, &d2);
    act_.Backward(d2, c.a1, &d);
    norm1_.Backward(d, c.n1, dx);
    if (in_ != out_) {
      skip_.Backward(dy, c.skip, &d);
      *dx += d;
    } else {
      *dx += dy;
    }
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix) {
    norm1_.VisitParameters(v, Join(prefix, "norm1"));
    conv1_.VisitParameters(v, Join(prefix, "conv1"));
    proj_.VisitParameters(v, Join(prefix, "emb_proj"));
    norm2_.VisitParameters(v, Join(prefix, "norm2"));
    conv2_.VisitParameters(v, Join(prefix, "conv2"));
    if (in_ != out_) skip_.VisitParameters(v, Join(prefix, "skip"));
  }

 private:
  int in_ = 1, out_ = 1, hw_ = 1;
  GroupNorm<S> norm1_;
  Conv2d<S> conv1_;
  Linear<S> proj_;
  GroupNorm<S> norm2_;
  Conv2d<S> conv2_, skip_;
  Activation<S> act_{Act::kSiLU};
};

struct UNetConfig {
  int side = 16;               // square input side (a multiple of 2^(levels − 1))
  int channels = 3;            // image channels in and out
  int base = 16;               // channels of the first level
  std::vector<int> mults = {1, 2};  // per level: channels = base · mult; each level after the first halves the side
  int emb = 64;                // embedding width (timestep + condition)
  int groups = 4;              // GroupNorm groups (divides every level's channels)
};

// One residual block per level down, one in the middle, one per level up
// (on the concatenation of the path and the level's skip); strided 3×3
// convolutions down, nearest upsampling then a 3×3 convolution up; the head
// is GroupNorm, SiLU and a 3×3 convolution to the image channels.
template <typename S>
class UNet {
 public:
  struct Cache {
    typename Conv2d<S>::Cache in, out;
    std::vector<typename ResBlock<S>::Cache> down_res, up_res;
    std::vector<typename Conv2d<S>::Cache> down, up;
    typename ResBlock<S>::Cache mid;
    typename GroupNorm<S>::Cache norm;
    typename Activation<S>::Cache act;
    std::vector<int> cat_split;  // the path's channels·hw in each up block's input
  };
  UNet() = default;
  UNet(const UNetConfig& c, pipeline::Rng* rng) : cfg_(c) {
    const int L = levels();
    ZSNAV_CHECK(L >= 1 && c.side % (1 << (L - 1)) == 0) << "UNet: side " << c.side << " with " << L << " levels";
    in_ = Conv2d<S>(ConvShape{c.channels, c.side, c.side, ch(0), 3, 3, 1, 1}, rng);
    int prev = ch(0);
    for (int l = 0; l < L; ++l) {
      down_res_.emplace_back(prev, ch(l), side(l), c.emb, c.groups, rng);
      prev = ch(l);
      if (l + 1 < L) down_.emplace_back(ConvShape{prev, side(l), side(l), prev, 3, 3, 2, 1}, rng);
    }
    mid_ = ResBlock<S>(prev, prev, side(L - 1), c.emb, c.groups, rng);
    up_res_.resize(size_t(L)), up_.resize(size_t(L)), ups_.resize(size_t(L));
    for (int l = L - 1; l >= 0; --l) {
      up_res_[size_t(l)] = ResBlock<S>(prev + ch(l), ch(l), side(l), c.emb, c.groups, rng);
      prev = ch(l);
      if (l > 0) {
        ups_[size_t(l)] = Upsample2x<S>{prev, side(l), side(l)};
        up_[size_t(l)] = Conv2d<S>(ConvShape{prev, side(l - 1), side(l - 1), prev, 3, 3, 1, 1}, rng);
      }
    }
    norm_ = GroupNorm<S>(ch(0), c.side * c.side, c.groups);
    out_ = Conv2d<S>(ConvShape{ch(0), c.side, c.side, c.channels, 3, 3, 1, 1}, rng);
  }
  const UNetConfig& config() const { return cfg_; }
  int levels() const { return int(cfg_.mults.size()); }
  int ch(int l) const { return cfg_.base * cfg_.mults[size_t(l)]; }
  int side(int l) const { return cfg_.side >> l; }
  int input_size() const { return cfg_.channels * cfg_.side * cfg_.side; }

  // x (N, channels·side²), emb (N, emb) -> y like x.
  void Forward(const Mat<S>& x, const Mat<S>& emb, Mat<S>* y, Cache* c) const {
    const int L = levels();
    if (c) {
      c->down_res.resize(size_t(L)), c->up_res.resize(size_t(L));
      c->down.resize(size_t(L)), c->up.resize(size_t(L)), c->cat_split.assign(size_t(L), 0);
    }
    Mat<S> h, t;
    std::vector<Mat<S>> skips(static_cast<size_t>(L));
    in_.Forward(x, &h, c ? &c->in : nullptr);
    for (int l = 0; l < L; ++l) {
      down_res_[size_t(l)].Forward(h, emb, &skips[size_t(l)], c ? &c->down_res[size_t(l)] : nullptr);
      if (l + 1 < L)
        down_[size_t(l)].Forward(skips[size_t(l)], &h, c ? &c->down[size_t(l)] : nullptr);
      else
        h = skips[size_t(l)];
    }
    mid_.Forward(h, emb, &t, c ? &c->mid : nullptr);
    h.swap(t);
    for (int l = L - 1; l >= 0; --l) {
      Mat<S> cat(h.rows(), h.cols() + skips[size_t(l)].cols());
      cat << h, skips[size_t(l)];
      if (c) c->cat_split[size_t(l)] = int(h.cols());
      up_res_[size_t(l)].Forward(cat, emb, &h, c ? &c->up_res[size_t(l)] : nullptr);
      if (l > 0) {
        ups_[size_t(l)].Forward(h, &t);
        up_[size_t(l)].Forward(t, &h, c ? &c->up[size_t(l)] : nullptr);
      }
    }
    norm_.Forward(h, &t, c ? &c->norm : nullptr);
    act_.Forward(t, &h, c ? &c->act : nullptr);
    out_.Forward(h, y, c ? &c->out : nullptr);
  }
  // dx (may be null) is written; demb is written, sized like the embedding.
  void Backward(const Mat<S>& dy, const Cache& c, Mat<S>* dx, Mat<S>* demb) {
    const int L = levels();
    Mat<S> d, t;
    demb->setZero(dy.rows(), cfg_.emb);
    out_.Backward(dy, c.out, &d);
    act_.Backward(d, c.act, &t);
    norm_.Backward(t, c.norm, &d);
    std::vector<Mat<S>> dskips(static_cast<size_t>(L));
    for (int l = 0; l < L; ++l) {
      if (l > 0) {
        up_[size_t(l)].Backward(d, c.up[size_t(l)], &t);
        ups_[size_t(l)].Backward(t, &d);
      }
      Mat<S> dcat;
      up_res_[size_t(l)].Backward(d, c.up_res[size_t(l)], &dcat, demb);
      const int split = c.cat_split[size_t(l)];
      d = dcat.leftCols(split);
      dskips[size_t(l)] = dcat.rightCols(dcat.cols() - split);
    }
    mid_.Backward(d, c.mid, &t, demb);
    d.swap(t);
    for (int l = L - 1; l >= 0; --l) {
      if (l + 1 < L) {
        down_[size_t(l)].Backward(d, c.down[size_t(l)], &t);
        d.swap(t);
      }
      d += dskips[size_t(l)];
      down_res_[size_t(l)].Backward(d, c.down_res[size_t(l)], &t, demb);
      d.swap(t);
    }
    in_.Backward(d, c.in, dx);
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix) {
    in_.VisitParameters(v, Join(prefix, "conv_in"));
    for (size_t l = 0; l < down_res_.size(); ++l) {
      const std::string p = Join(prefix, ("down." + std::to_string(l)).c_str());
      down_res_[l].VisitParameters(v, Join(p, "res"));
      if (l < down_.size()) down_[l].VisitParameters(v, Join(p, "down"));
    }
    mid_.VisitParameters(v, Join(prefix, "mid"));
    for (size_t l = 0; l < up_res_.size(); ++l) {
      const std::string p = Join(prefix, ("up." + std::to_string(l)).c_str());
      up_res_[l].VisitParameters(v, Join(p, "res"));
      if (l > 0) up_[l].VisitParameters(v, Join(p, "up"));
    }
    norm_.VisitParameters(v, Join(prefix, "norm_out"));
    out_.VisitParameters(v, Join(prefix, "conv_out"));
  }

 private:
  UNetConfig cfg_;
  Conv2d<S> in_, out_;
  std::vector<ResBlock<S>> down_res_, up_res_;
  std::vector<Conv2d<S>> down_, up_;
  std::vector<Upsample2x<S>> ups_;
  ResBlock<S> mid_;
  GroupNorm<S> norm_;
  Activation<S> act_{Act::kSiLU};
};

}  // namespace zsnav::models
