// The unlabeled object identifier (UOI, the paper's section on it): is an
// object of an unlabeled class n in view? Tokens per (observation, class):
// X^n = [OT; Pos(f_o); Pos(g_t^n)]: a learned output token, then the cells
// of the observation's backbone map f_o and of the class's generated map
// g_t^n, each projected to d_model, with DETR's sine position of its cell
// and a learned type embedding (output token, observation, generated).
// Y transformer encoder layers; OT^n is the output token of the last;
// f_t = ReLU(mean_n OT^n · W_M1) (as wide as the detector's feature, so
// that it joins the known objects in the object graph); CLS = f_t · W_M2.
// N classes per sample (the paper's mean over classes); navigation asks
// one class at a time (N = 1).
#pragma once

#include <string>
#include <vector>

#include "models/nn/attention.h"

namespace zsnav::models {

struct UoiConfig {
  int channels = 8;  // C of the backbone map
  int side = 2;      // the map's side m (m² cells)
  int d_model = 32, heads = 4, ffn = 64, layers = 1;
  int feature = 32;  // f_t's width
};

template <typename S>
class Uoi {
 public:
  struct Cache {
    typename Linear<S>::Cache po, pg, m1, m2;
    std::vector<typename TransformerEncoderLayer<S>::Cache> layers;
    std::vector<Mat<S>> inputs;  // each layer's input
    Mat<S> pre_relu;             // mean OT · W_M1 before the ReLU
    Eigen::Index sequences = 0;
    int n = 1;
  };
  Uoi() = default;
  Uoi(const UoiConfig& c, pipeline::Rng* rng);
  const UoiConfig& config() const { return cfg_; }
  int map_size() const { return cfg_.channels * cfg_.side * cfg_.side; }
  int tokens() const { return 1 + 2 * cfg_.side * cfg_.side; }

  // obs (B, C·m²) observation maps; gen (B·n, C·m²) the generated maps of
  // n classes per sample (rows b·n .. b·n + n − 1 go with obs row b).
  // f_t (B, feature); logit (B, 1).
  void Forward(const Mat<S>& obs, const Mat<S>& gen, int n, Mat<S>* ft, Mat<S>* logit, Cache* c) const;
  // Accumulates parameter gradients from those of f_t (zero if empty) and
  // of the logits; dobs and dgen (either may be null) are written.
  void Backward(const Mat<S>& dft, const Mat<S>& dlogit, const Cache& c, Mat<S>* dobs, Mat<S>* dgen);
  void VisitParameters(ParameterVisitor<S>* v, const std::string& prefix);

 private:
  // (R, C·m²) channel-major maps -> (R·m², C) cell rows, and back.
  Mat<S> Cells(const Mat<S>& maps) const;
  Mat<S> Uncells(const Mat<S>& cells, Eigen::Index rows) const;

  UoiConfig cfg_;
  Linear<S> proj_obs_, proj_gen_, m1_, m2_;
  Param<S> token_, type_;  // (1, d), (3, d)
  Mat<S> pos_;             // (m², d) sine positions of the cells
  std::vector<TransformerEncoderLayer<S>> layers_;
};

extern template class Uoi<float>;
extern template class Uoi<double>;

}  // namespace zsnav::models
