// A graph convolution F = δ(Â V Wᵀ) (Kipf & Welling; the paper's MOGL):
// V (n, in) node features, W (out, in), Â given as a propagation callable so
// that the sparse backend (graph/: SuiteSparse, Eigen sparse, dense) is
// chosen by the caller: models/ depends on no graph library.
#pragma once

#include <functional>

#include "models/nn/layers.h"

namespace zsnav::models {

template <typename S>
using Propagate = std::function<void(const Mat<S>& x, Mat<S>* y)>;  // y = Â x (or Âᵀ x)

template <typename S>
class GcnLayer {
 public:
  struct Cache {
    Mat<S> v, pre;  // input features, Â V Wᵀ before the activation
  };
  GcnLayer() = default;
  GcnLayer(int in, int out, pipeline::Rng* rng, Act act = Act::kReLU, bool activate = true)
      : lin_(in, out, rng, /*bias=*/false), act_(act), activate_(activate) {}

  void Forward(const Propagate<S>& A, const Mat<S>& v, Mat<S>* f, Cache* cache) const {
    Mat<S> vw;
    lin_.Forward(v, &vw, nullptr);
    Mat<S> pre;
    A(vw, &pre);
    if (activate_)
      act_.Forward(pre, f, nullptr);
    else
      *f = pre;
    if (cache) cache->v = v, cache->pre = std::move(pre);
  }
  // AT applies Âᵀ (the same callable for a symmetric Â).
  void Backward(const Propagate<S>& AT, const Mat<S>& df, const Cache& c, Mat<S>* dv) {
    Mat<S> dpre;
    if (activate_) {
      typename Activation<S>::Cache ac{c.pre};
      act_.Backward(df, ac, &dpre);
    } else {
      dpre = df;
    }
    Mat<S> dvw;
    AT(dpre, &dvw);
    typename Linear<S>::Cache lc{c.v};
    lin_.Backward(dvw, lc, dv);
  }
  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix) { lin_.VisitParameters(v, prefix); }
  Linear<S>& linear() { return lin_; }

 private:
  Linear<S> lin_;
  Activation<S> act_;
  bool activate_ = true;
};

}  // namespace zsnav::models
