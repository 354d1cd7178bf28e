// Convolutions and pooling on channel-major image rows (N, C*H*W).
//
// Conv2d: im2col + one GEMM per image (W (OC, C*KH*KW) times the column
// matrix); 1x1 convolutions at stride 1 skip im2col (the image is already
// its column matrix). Buffers live in the module's workspace (mutable,
// reused) so that no call allocates after the first. Under IntraOpThreads
// the images are split between threads (models/nn/parallel.h).
#pragma once

#include <algorithm>
#include <limits>

#include "models/nn/eigen_gemm.h"
#include "models/nn/parallel.h"
#include "models/nn/tensor.h"

namespace zsnav::models {

struct ConvShape {
  int c = 1, h = 1, w = 1;                          // input channels, height, width
  int oc = 1, kh = 1, kw = 1, stride = 1, pad = 0;  // output channels, kernel, stride, padding
  int oh() const { return (h + 2 * pad - kh) / stride + 1; }
  int ow() const { return (w + 2 * pad - kw) / stride + 1; }
  int in_size() const { return c * h * w; }
  int out_size() const { return oc * oh() * ow(); }
};

// cols (C*KH*KW, OH*OW) of one image, a test per element: the slow
// reference the banded Im2ColRows (what Conv2d runs) is tested against.
template <typename S>
void Im2Col(const S* img, const ConvShape& s, S* cols) {
  const int oh = s.oh(), ow = s.ow();
  for (int c = 0; c < s.c; ++c)
    for (int ky = 0; ky < s.kh; ++ky)
      for (int kx = 0; kx < s.kw; ++kx) {
        S* row = cols + ((c * s.kh + ky) * s.kw + kx) * oh * ow;
        for (int y = 0; y < oh; ++y) {
          const int iy = y * s.stride - s.pad + ky;
          for (int x = 0; x < ow; ++x) {
            const int ix = x * s.stride - s.pad + kx;
            row[y * ow + x] = (iy >= 0 && iy < s.h && ix >= 0 && ix < s.w) ? img[(c * s.h + iy) * s.w + ix] : S(0);
          }
        }
      }
}

// Columns of output rows [y0, y1) only: a (K, (y1 - y0) * OW) block. Rows
// are filled segment by segment (a copy of the inside of each input row,
// zeros for the padding), without a test per element.
template <typename S>
void Im2ColRows(const S* img, const ConvShape& s, int y0, int y1, S* cols) {
  const int ow = s.ow(), n = (y1 - y0) * ow;
  if (s.stride == 1 && ow == s.w && ow > s.pad) {
    // "Same" convolutions at stride 1 (3x3 pad 1): a column row's valid
    // output rows are one contiguous run of the input shifted by kx - pad;
    // one copy per run, then the few cells whose input column is outside
    // (taken from the neighbouring row) are zeroed.
    for (int c = 0; c < s.c; ++c)
      for (int ky = 0; ky < s.kh; ++ky) {
        const int ya = std::clamp(s.pad - ky, y0, y1), yb = std::clamp(s.h + s.pad - ky, ya, y1);
        for (int kx = 0; kx < s.kw; ++kx) {
          S* row = cols + ((c * s.kh + ky) * s.kw + kx) * n;
          const int off = kx - s.pad, count = (yb - ya) * ow;
          std::fill(row, row + (ya - y0) * ow, S(0));
          std::fill(row + (yb - y0) * ow, row + n, S(0));
          if (count == 0) continue;
          // dst[i] = in[i + off] for the run's i in [0, count).
          S* dst = row + (ya - y0) * ow;
          const S* in = img + (c * s.h + ya - s.pad + ky) * s.w;
          if (off <= 0) {
            std::copy(in, in + count + off, dst - off);
            for (int r = 0; r < yb - ya; ++r) std::fill(dst + r * ow, dst + r * ow - off, S(0));
          } else {
            std::copy(in + off, in + count, dst);
            for (int r = 0; r < yb - ya; ++r) std::fill(dst + (r + 1) * ow - off, dst + (r + 1) * ow, S(0));
          }
        }
      }
    return;
  }
  for (int c = 0; c < s.c; ++c)
    for (int ky = 0; ky < s.kh; ++ky)
      for (int kx = 0; kx < s.kw; ++kx) {
        S* row = cols + ((c * s.kh + ky) * s.kw + kx) * n;
        // Output columns x whose input column ix = x*stride - pad + kx is inside.
        const int off = kx - s.pad;
        int xa = off >= 0 ? 0 : (-off + s.stride - 1) / s.stride;
        int xb = std::min(ow, (s.w - 1 - off) / s.stride + 1);
        if (xb < xa) xb = xa;
        for (int y = y0; y < y1; ++y) {
          S* o = row + (y - y0) * ow;
          const int iy = y * s.stride - s.pad + ky;
          if (iy < 0 || iy >= s.h) {
            std::fill(o, o + ow, S(0));
            continue;
          }
          const S* in = img + (c * s.h + iy) * s.w + off;
          std::fill(o, o + xa, S(0));
          if (s.stride == 1) {
            std::copy(in + xa, in + xb, o + xa);
          } else {
            for (int x = xa; x < xb; ++x) o[x] = in[x * s.stride];
          }
          std::fill(o + xb, o + ow, S(0));
        }
      }
}

template <typename S>
using RowArray = Eigen::Map<Eigen::Array<S, 1, Eigen::Dynamic>>;
template <typename S>
using ConstRowArray = Eigen::Map<const Eigen::Array<S, 1, Eigen::Dynamic>>;

// The adjoint of Im2ColRows: accumulates a (K, (y1 - y0) * OW) block of
// column gradients into the image gradient, segment by segment.
template <typename S>
void Col2ImRows(const S* cols, const ConvShape& s, int y0, int y1, S* img) {
  const int ow = s.ow(), n = (y1 - y0) * ow;
  for (int c = 0; c < s.c; ++c)
    for (int ky = 0; ky < s.kh; ++ky)
      for (int kx = 0; kx < s.kw; ++kx) {
        const S* row = cols + ((c * s.kh + ky) * s.kw + kx) * n;
        const int off = kx - s.pad;
        const int xa = off >= 0 ? 0 : (-off + s.stride - 1) / s.stride;
        const int xb = std::min(ow, (s.w - 1 - off) / s.stride + 1);
        for (int y = y0; y < y1; ++y) {
          const int iy = y * s.stride - s.pad + ky;
          if (iy < 0 || iy >= s.h) continue;
          const S* o = row + (y - y0) * ow;
          S* out = img + (c * s.h + iy) * s.w + off;
          if (s.stride == 1) {
            // Eigen's packets: GCC -O2 leaves this loop scalar (its pointers may alias). The same sums, the same bytes.
            if (xb > xa) RowArray<S>(out + xa, xb - xa) += ConstRowArray<S>(o + xa, xb - xa);
          } else {
            for (int x = xa; x < xb; ++x) out[x * s.stride] += o[x];
          }
        }
      }
}

// The adjoint of Im2Col: accumulates cols into an image gradient (the
// reference for Col2ImRows).
template <typename S>
void Col2Im(const S* cols, const ConvShape& s, S* img) {
  const int oh = s.oh(), ow = s.ow();
  for (int c = 0; c < s.c; ++c)
    for (int ky = 0; ky < s.kh; ++ky)
      for (int kx = 0; kx < s.kw; ++kx) {
        const S* row = cols + ((c * s.kh + ky) * s.kw + kx) * oh * ow;
        for (int y = 0; y < oh; ++y) {
          const int iy = y * s.stride - s.pad + ky;
          if (iy < 0 || iy >= s.h) continue;
          for (int x = 0; x < ow; ++x) {
            const int ix = x * s.stride - s.pad + kx;
            if (ix >= 0 && ix < s.w) img[(c * s.h + iy) * s.w + ix] += row[y * ow + x];
          }
        }
      }
}

template <typename S>
class Conv2d {
 public:
  struct Cache {
    Mat<S> x;
  };
  Conv2d() = default;
  Conv2d(const ConvShape& s, pipeline::Rng* rng, bool bias = true) : s_(s), has_bias_(bias) {
    weight.Init("weight", s.oc, s.c * s.kh * s.kw);
    GlorotUniform(&weight.value, s.c * s.kh * s.kw, s.oc * s.kh * s.kw, rng);
    if (bias) this->bias.Init("bias", 1, s.oc);
  }
  const ConvShape& shape() const { return s_; }
  bool pointwise() const { return s_.kh == 1 && s_.kw == 1 && s_.stride == 1 && s_.pad == 0; }

  void Forward(const Mat<S>& x, Mat<S>* y, Cache* cache) const {
    ZSNAV_CHECK_EQ(x.cols(), s_.in_size()) << "Conv2d::Forward(): input size";
    const int P = s_.oh() * s_.ow(), K = s_.c * s_.kh * s_.kw;
    y->resize(x.rows(), s_.out_size());
    using MapM = Eigen::Map<Mat<S>>;
    const int T = Workspaces(x.rows());
    ParallelChunks(x.rows(), T, [&](int t, Eigen::Index n0, Eigen::Index n1) {
      Mat<S>& cols = ws_[size_t(t)].cols;
      if (!pointwise()) cols.resize(K, Band() * s_.ow());  // one band's columns
      const S* w = weight.Eff().data();
      for (Eigen::Index n = n0; n < n1; ++n) {
        MapM out(y->row(n).data(), s_.oc, P);
        if (pointwise()) {
          Gemm<S>(s_.oc, P, K, w, K, false, x.row(n).data(), P, false, out.data(), P, false);  // W x
        } else {
          // Output rows in bands whose column block stays in L2 (~1 MB).
          const int ow = s_.ow(), oh = s_.oh();
          const int band = Band();
          for (int y0 = 0; y0 < oh; y0 += band) {
            const int y1 = std::min(oh, y0 + band), np = (y1 - y0) * ow;
            Im2ColRows(x.row(n).data(), s_, y0, y1, cols.data());
            Gemm<S>(s_.oc, np, K, w, K, false, cols.data(), np, false, out.data() + y0 * ow, P, false);  // W cols
          }
        }
        if (has_bias_) out.colwise() += bias.Eff().row(0).transpose();
      }
    });
    if (cache) cache->x = x;
  }

  // With T > 1 threads each chunk's weight and bias gradients are summed
  // apart, then added in chunk order.
  void Backward(const Mat<S>& dy, const Cache& c, Mat<S>* dx) {
    const int P = s_.oh() * s_.ow(), K = s_.c * s_.kh * s_.kw;
    using CMapM = Eigen::Map<const Mat<S>>;
    if (dx) dx->setZero(dy.rows(), s_.in_size());
    const int T = Workspaces(dy.rows());
    ParallelChunks(dy.rows(), T, [&](int t, Eigen::Index n0, Eigen::Index n1) {
      Workspace& ws = ws_[size_t(t)];
      Mat<S>& gw = T == 1 ? weight.grad : ws.gw;
      Mat<S>& gb = T == 1 ? bias.grad : ws.gb;
      if (T > 1) gw.setZero(weight.grad.rows(), weight.grad.cols()), gb.setZero(1, s_.oc);
      if (!pointwise()) ws.cols.resize(K, Band() * s_.ow()), ws.dcols.resize(K, Band() * s_.ow());
      const S* w = weight.Eff().data();
      for (Eigen::Index n = n0; n < n1; ++n) {
        CMapM g(dy.row(n).data(), s_.oc, P);
        if (has_bias_) gb.row(0) += g.rowwise().sum().transpose();
        if (pointwise()) {
          Gemm<S>(s_.oc, K, P, g.data(), P, false, c.x.row(n).data(), P, true, gw.data(), K, true);   // += g x^T
          if (dx) Gemm<S>(K, P, s_.oc, w, K, true, g.data(), P, false, dx->row(n).data(), P, false);  // W^T g
        } else {
          // In output-row bands, as Forward (the column block stays in L2).
          const int ow = s_.ow(), oh = s_.oh();
          const int band = Band();
          for (int y0 = 0; y0 < oh; y0 += band) {
            const int y1 = std::min(oh, y0 + band), np = (y1 - y0) * ow;
            const S* gband = g.data() + y0 * ow;  // columns [y0·OW, y1·OW) of g (stride P)
            Im2ColRows(c.x.row(n).data(), s_, y0, y1, ws.cols.data());
            Gemm<S>(s_.oc, K, np, gband, P, false, ws.cols.data(), np, true, gw.data(), K, true);  // += g cols^T
            if (dx) {
              Gemm<S>(K, np, s_.oc, w, K, true, gband, P, false, ws.dcols.data(), np, false);  // W^T g
              Col2ImRows(ws.dcols.data(), s_, y0, y1, dx->row(n).data());
            }
          }
        }
      }
    });
    if (T > 1)
      for (int t = 0; t < T; ++t) {
        weight.grad += ws_[size_t(t)].gw;
        if (has_bias_) bias.grad += ws_[size_t(t)].gb;
      }
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix) {
    VisitWeightBias(v, prefix, &weight, has_bias_ ? &bias : nullptr);
  }
  Param<S> weight, bias;

 private:
  struct Workspace {
    Mat<S> cols, dcols, gw, gb;
  };
  // Output rows per band: the band's column block is ~1 MB.
  int Band() const {
    const int K = s_.c * s_.kh * s_.kw;
    return std::max(1, std::min(s_.oh(), int((1 << 20) / sizeof(S)) / std::max(1, K * s_.ow())));
  }
  // The threads used for `rows` images; one workspace each.
  int Workspaces(Eigen::Index rows) const {
    const int T = int(std::max<Eigen::Index>(1, std::min<Eigen::Index>(IntraOpThreadCount(), rows)));
    if (ws_.size() < size_t(T)) ws_.resize(size_t(T));
    return T;
  }

  ConvShape s_;
  bool has_bias_ = true;
  mutable std::vector<Workspace> ws_;  // per thread, reused across calls
};

enum class PoolKind { kMax, kAvg };

// Max or average pooling (average counts padding, as PyTorch's default);
// ConvShape's oc is ignored (channels pass through).
template <typename S>
class Pool2d {
 public:
  struct Cache {
    std::vector<int> argmax;  // per output element, input index (max)
    Eigen::Index rows = 0;
  };
  Pool2d(PoolKind kind, const ConvShape& s) : kind_(kind), s_(s) { s_.oc = s.c; }
  const ConvShape& shape() const { return s_; }
  void Forward(const Mat<S>& x, Mat<S>* y, Cache* cache) const {
    ZSNAV_CHECK_EQ(x.cols(), s_.in_size()) << "Pool2d::Forward(): input size";
    const int oh = s_.oh(), ow = s_.ow();
    y->resize(x.rows(), s_.c * oh * ow);
    if (cache) cache->argmax.assign(size_t(x.rows()) * size_t(s_.c * oh * ow), -1), cache->rows = x.rows();
    for (Eigen::Index n = 0; n < x.rows(); ++n)
      for (int c = 0; c < s_.c; ++c)
        for (int oy = 0; oy < oh; ++oy)
          for (int ox = 0; ox < ow; ++ox) {
            S best = -std::numeric_limits<S>::infinity(), sum = 0;
            int arg = -1;
            for (int ky = 0; ky < s_.kh; ++ky)
              for (int kx = 0; kx < s_.kw; ++kx) {
                const int iy = oy * s_.stride - s_.pad + ky, ix = ox * s_.stride - s_.pad + kx;
                if (iy < 0 || iy >= s_.h || ix < 0 || ix >= s_.w) continue;
                const int idx = (c * s_.h + iy) * s_.w + ix;
                const S v = x(n, idx);
                sum += v;
                if (v > best) best = v, arg = idx;
              }
            const int o = (c * oh + oy) * ow + ox;
            (*y)(n, o) = kind_ == PoolKind::kMax ? best : sum / S(s_.kh * s_.kw);
            if (cache) cache->argmax[size_t(n) * size_t(s_.c * oh * ow) + size_t(o)] = arg;
          }
  }
  void Backward(const Mat<S>& dy, const Cache& c, Mat<S>* dx) const {
    const int oh = s_.oh(), ow = s_.ow();
    dx->setZero(dy.rows(), s_.in_size());
    for (Eigen::Index n = 0; n < dy.rows(); ++n)
      for (int ch = 0; ch < s_.c; ++ch)
        for (int oy = 0; oy < oh; ++oy)
          for (int ox = 0; ox < ow; ++ox) {
            const int o = (ch * oh + oy) * ow + ox;
            const S g = dy(n, o);
            if (kind_ == PoolKind::kMax) {
              (*dx)(n, c.argmax[size_t(n) * size_t(s_.c * oh * ow) + size_t(o)]) += g;
              continue;
            }
            for (int ky = 0; ky < s_.kh; ++ky)
              for (int kx = 0; kx < s_.kw; ++kx) {
                const int iy = oy * s_.stride - s_.pad + ky, ix = ox * s_.stride - s_.pad + kx;
                if (iy >= 0 && iy < s_.h && ix >= 0 && ix < s_.w)
                  (*dx)(n, (ch * s_.h + iy) * s_.w + ix) += g / S(s_.kh * s_.kw);
              }
          }
  }
  void VisitParameters(ParameterVisitor<S>*, const std::string&) {}

 private:
  PoolKind kind_;
  ConvShape s_;
};

// Mean over each channel's H*W values: (N, C*H*W) -> (N, C).
template <typename S>
struct GlobalAvgPool {
  int c = 1, hw = 1;
  void Forward(const Mat<S>& x, Mat<S>* y) const {
    y->resize(x.rows(), c);
    for (Eigen::Index n = 0; n < x.rows(); ++n)
      for (int k = 0; k < c; ++k) (*y)(n, k) = x.row(n).segment(k * hw, hw).mean();
  }
  void Backward(const Mat<S>& dy, Mat<S>* dx) const {
    dx->resize(dy.rows(), c * hw);
    for (Eigen::Index n = 0; n < dy.rows(); ++n)
      for (int k = 0; k < c; ++k) dx->row(n).segment(k * hw, hw).setConstant(dy(n, k) / S(hw));
  }
};

}  // namespace zsnav::models
