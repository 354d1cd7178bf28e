// LSTMCell as PyTorch's (gate order i, f, g, o), with backpropagation
// through a rollout. Per step: gates = x W_ih^T + b_ih + h W_hh^T + b_hh,
// c' = f*c + i*g, h' = o*tanh(c').
//
// BackwardSequence() runs the whole rollout backwards and forms the weight
// gradients as one GEMM over all steps (dW = dGates^T X), not T GEMVs.
#pragma once

#include <cmath>
#include <cstdint>
#include <type_traits>
#include <vector>

#include "models/nn/bf16_gemm.h"
#include "models/nn/packed_gemm.h"
#include "models/nn/tensor.h"

namespace zsnav::models {

template <typename S>
class LSTMCell {
 public:
  struct Cache {
    Mat<S> x, h_prev, c_prev, i, f, g, o, c, tanh_c;
  };
  LSTMCell() = default;
  LSTMCell(int in, int hidden, pipeline::Rng* rng) : in_(in), h_(hidden) {
    w_ih.Init("w_ih", 4 * hidden, in);
    w_hh.Init("w_hh", 4 * hidden, hidden);
    b_ih.Init("b_ih", 1, 4 * hidden);
    b_hh.Init("b_hh", 1, 4 * hidden);
    const double k = 1.0 / std::sqrt(double(hidden));  // PyTorch's init; biases 0 as in SAVN
    for (auto* w : {&w_ih.value, &w_hh.value})
      for (Eigen::Index q = 0; q < w->size(); ++q) w->data()[q] = static_cast<S>(rng->Uniform(-k, k));
  }
  int hidden() const { return h_; }
  int in() const { return in_; }
  bool UseBf16() const { return std::is_same_v<S, float> && bf16_gemm; }

  // The weights prepared for many forward products of few rows, valid
  // until the weights change. float with AVX-512: packed once
  // (PackedWeight; at the Baseline's size and 64 rows, 1.2x OpenBLAS, which
  // repacks W_ih at every call). Otherwise transposed copies, (in, 4H) and
  // (H, 4H), for the BLAS.
  //
  // With `bf16_gemm` (float only; a run-time choice, not part of the model),
  // the three products with W_ih, which are 71% of the Baseline's
  // arithmetic at paper sizes (x W_ih^T forward; dW_ih = dG^T X and
  // dX = dG W_ih in BackwardSequence), run in bfloat16 with float32
  // accumulation (models/nn/bf16_gemm.h); W_hh and everything else stay
  // float32. BackwardSequence needs the Packed of the forward for it.
  static constexpr bool kPacked = std::is_same_v<S, float> && PackedWeight::kVectorized;
  struct Packed {
    PackedWeight ih, hh;
    Mat<S> w_ih_t, w_hh_t;
    bool bf16_gemm = false;
    bf16::Panels ih_bf, ih_t_bf;  // V = W_ih (forward), V = W_ih^T (dX)
  };
  bool bf16_gemm = false;
  void Pack(Packed* t) const {
    const bool half = UseBf16();
    t->bf16_gemm = half;
    if constexpr (std::is_same_v<S, float>) {
      if (half) {
        const Mat<S>& w = w_ih.Eff();
        t->ih_bf.Pack(w.data(), w.cols(), int(w.rows()), int(w.cols()), /*transposed=*/false);
        t->ih_t_bf.Pack(w.data(), w.cols(), int(w.cols()), int(w.rows()), /*transposed=*/true);
      }
    }
    if constexpr (kPacked) {
      if (!half) t->ih.Pack(w_ih.Eff());
      t->hh.Pack(w_hh.Eff());
    } else {
      if (!half) TransposeTiled(w_ih.Eff(), &t->w_ih_t);
      TransposeTiled(w_hh.Eff(), &t->w_hh_t);
    }
  }

  void Forward(const Mat<S>& x, const Mat<S>& h, const Mat<S>& c, Mat<S>* h_out, Mat<S>* c_out, Cache* cache,
               const Packed* wt = nullptr) const {
    ZSNAV_CHECK_EQ(x.cols(), in_) << "LSTMCell::Forward(): input width";
    ZSNAV_CHECK_EQ(h.cols(), h_) << "LSTMCell::Forward(): hidden width";
    const Eigen::Index n = x.rows();
    Mat<S> gates(n, 4 * h_);
    if (wt) {
      if constexpr (std::is_same_v<S, float>) {
        if (wt->bf16_gemm) {
          bf16::Rows xr;
          xr.Pack(x.data(), x.cols(), int(n), in_, /*transposed=*/false);
          bf16::Multiply(xr, wt->ih_bf, gates.data(), gates.cols(), /*accumulate=*/false);
        }
      }
      if constexpr (kPacked) {
        if (!wt->bf16_gemm) wt->ih.Multiply(x, &gates, false);
        wt->hh.Multiply(h, &gates, true);
      } else {
        if (!wt->bf16_gemm) gates.noalias() = x * wt->w_ih_t;
        gates.noalias() += h * wt->w_hh_t;
      }
    } else {
      gates.noalias() = x * w_ih.Eff().transpose();
      gates.noalias() += h * w_hh.Eff().transpose();
    }
    gates.rowwise() += b_ih.Eff().row(0) + b_hh.Eff().row(0);
    auto sig = [](S v) { return S(1) / (S(1) + std::exp(-v)); };
    Mat<S> i = gates.leftCols(h_).unaryExpr(sig), f = gates.middleCols(h_, h_).unaryExpr(sig);
    Mat<S> g = gates.middleCols(2 * h_, h_).array().tanh(), o = gates.rightCols(h_).unaryExpr(sig);
    Mat<S> cn = f.cwiseProduct(c) + i.cwiseProduct(g);
    Mat<S> tc = cn.array().tanh();
    *h_out = o.cwiseProduct(tc);
    *c_out = cn;
    if (cache) {
      cache->x = x, cache->h_prev = h, cache->c_prev = c;
      cache->i = std::move(i), cache->f = std::move(f), cache->g = std::move(g), cache->o = std::move(o);
      cache->c = std::move(cn), cache->tanh_c = std::move(tc);
    }
  }

  // Gate gradients of one step from dh (of h'), dc (of c', from the next
  // step); writes dc_prev. No weight gradients here.
  void GateGrads(const Mat<S>& dh, const Mat<S>& dc, const Cache& k, Mat<S>* dgates, Mat<S>* dc_prev) const {
    Mat<S> dct = dc + dh.cwiseProduct(k.o).cwiseProduct((S(1) - k.tanh_c.array().square()).matrix());
    dgates->resize(dh.rows(), 4 * h_);
    dgates->leftCols(h_) = dct.cwiseProduct(k.g).cwiseProduct(k.i.cwiseProduct((S(1) - k.i.array()).matrix()));
    dgates->middleCols(h_, h_) =
        dct.cwiseProduct(k.c_prev).cwiseProduct(k.f.cwiseProduct((S(1) - k.f.array()).matrix()));
    dgates->middleCols(2 * h_, h_) = dct.cwiseProduct(k.i).cwiseProduct((S(1) - k.g.array().square()).matrix());
    dgates->rightCols(h_) = dh.cwiseProduct(k.tanh_c).cwiseProduct(k.o.cwiseProduct((S(1) - k.o.array()).matrix()));
    *dc_prev = dct.cwiseProduct(k.f);
  }

  // One step backwards (weight gradients accumulated here).
  void Backward(const Mat<S>& dh, const Mat<S>& dc, const Cache& k, Mat<S>* dx, Mat<S>* dh_prev, Mat<S>* dc_prev) {
    Mat<S> dg;
    GateGrads(dh, dc, k, &dg, dc_prev);
    w_ih.grad.noalias() += dg.transpose() * k.x;
    w_hh.grad.noalias() += dg.transpose() * k.h_prev;
    b_ih.grad.row(0) += dg.colwise().sum();
    b_hh.grad.row(0) += dg.colwise().sum();
    if (dx) dx->noalias() = dg * w_ih.Eff();
    dh_prev->noalias() = dg * w_hh.Eff();
  }

  // A rollout of T steps backwards. dh_out[t] is the loss gradient of step
  // t's output h (zero rows allowed); dh_T, dc_T flow in from beyond the
  // rollout. dxs[t] receives the input gradients; dh0, dc0 those of the
  // initial state. The weight gradients are two GEMMs over all steps.
  // `resets` (optional, per step, per row): 1 where the state entering step
  // t was zeroed (a new episode began), so no gradient flows back through it.
  // `wt`: the forward's packed weights; when they are bf16 the W_ih
  // products run in bf16 too.
  void BackwardSequence(const std::vector<Cache>& caches, const std::vector<Mat<S>>& dh_out, const Mat<S>& dh_T,
                        const Mat<S>& dc_T, std::vector<Mat<S>>* dxs, Mat<S>* dh0, Mat<S>* dc0,
                        const std::vector<std::vector<uint8_t>>* resets = nullptr, const Packed* wt = nullptr) {
    const size_t T = caches.size();
    ZSNAV_CHECK_EQ(dh_out.size(), T) << "LSTMCell::BackwardSequence(): steps";
    const Eigen::Index n = dh_T.rows();
    Mat<S> dG(Eigen::Index(T) * n, 4 * h_), X(Eigen::Index(T) * n, in_), H(Eigen::Index(T) * n, h_);
    Mat<S> dh = dh_T, dc = dc_T, dg, dcp;
    for (size_t t = T; t-- > 0;) {
      Mat<S> dht = dh + dh_out[t];
      GateGrads(dht, dc, caches[t], &dg, &dcp);
      dG.middleRows(Eigen::Index(t) * n, n) = dg;
      X.middleRows(Eigen::Index(t) * n, n) = caches[t].x;
      H.middleRows(Eigen::Index(t) * n, n) = caches[t].h_prev;
      dh.noalias() = dg * w_hh.Eff();
      dc = dcp;
      if (resets)
        for (Eigen::Index r = 0; r < n; ++r)
          if ((*resets)[t][size_t(r)]) dh.row(r).setZero(), dc.row(r).setZero();
    }
    const bool half = wt && wt->bf16_gemm;
    if constexpr (std::is_same_v<S, float>) {
      if (half) {
        const int R = int(dG.rows()), G = int(dG.cols());
        bf16::Rows a;  // dG^T: 4H rows over the T·n steps
        a.Pack(dG.data(), G, G, R, /*transposed=*/true);
        bf16::Panels v;  // X^T
        v.Pack(X.data(), X.cols(), in_, R, /*transposed=*/true);
        bf16::Multiply(a, v, w_ih.grad.data(), w_ih.grad.cols(), /*accumulate=*/true);
      }
    }
    if (!half) w_ih.grad.noalias() += dG.transpose() * X;
    w_hh.grad.noalias() += dG.transpose() * H;
    b_ih.grad.row(0) += dG.colwise().sum();
    b_hh.grad.row(0) += dG.colwise().sum();
    if (dxs) {
      Mat<S> dX(dG.rows(), in_);
      if constexpr (std::is_same_v<S, float>) {
        if (half) {
          bf16::Rows a;
          a.Pack(dG.data(), dG.cols(), int(dG.rows()), int(dG.cols()), /*transposed=*/false);
          bf16::Multiply(a, wt->ih_t_bf, dX.data(), dX.cols(), /*accumulate=*/false);
        }
      }
      if (!half) dX.noalias() = dG * w_ih.Eff();
      dxs->resize(T);
      for (size_t t = 0; t < T; ++t) (*dxs)[t] = dX.middleRows(Eigen::Index(t) * n, n);
    }
    *dh0 = dh;
    *dc0 = dc;
  }

  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix) {
    for (auto* p : {&w_ih, &w_hh, &b_ih, &b_hh}) {
      const std::string base = p->name.substr(p->name.rfind('.') + 1);
      p->name = Join(prefix, base.c_str());
      v->Visit(p);
    }
  }
  Param<S> w_ih, w_hh, b_ih, b_hh;

 private:
  int in_ = 0, h_ = 0;
};

}  // namespace zsnav::models
