// The observation backbone: a ResNet-18-family trunk (width 64 at 224² is
// ResNet-18 itself, 512x7x7 out; narrower members for the small profiles)
// and, for pretraining only, a multi-label head over the known classes
// (global average pooling, Linear, BCE). Frames are uint8 RGB (H, W, 3),
// normalised as (v / 255 − 0.5) / 0.25 into channel-major rows.
#pragma once

#include <map>

#include "models/nn/conv.h"
#include "models/nn/layers.h"
#include "models/nn/losses.h"
#include "models/nn/resnet.h"

namespace zsnav::models {

struct BackboneConfig {
  int input = 64;         // square input side (frames are resized to it)
  int width = 8;          // ResNet width (64: ResNet-18)
  int classes = 20;       // known classes of the pretraining head
  bool stem_pool = true;  // false: no max-pool after the stem (ResNet18's comment)
};

template <typename S>
class BackboneT {
 public:
  BackboneT(const BackboneConfig& c, pipeline::Rng* rng)
      : cfg_(c), trunk_(c.input, c.width, rng, c.stem_pool), head_(trunk_.out_channels(), c.classes, rng) {
    gap_.c = trunk_.out_channels();
    gap_.hw = trunk_.out_hw() * trunk_.out_hw();
  }
  const BackboneConfig& config() const { return cfg_; }
  int channels() const { return trunk_.out_channels(); }
  int map_side() const { return trunk_.out_hw(); }

  // uint8 (side, side, 3) -> one normalised channel-major row.
  static void Preprocess(const uint8_t* rgb, int side, float* row) {
    for (int y = 0; y < side; ++y)
      for (int x = 0; x < side; ++x)
        for (int c = 0; c < 3; ++c)
          row[(c * side + y) * side + x] = (rgb[(y * side + x) * 3 + c] / 255.f - 0.5f) / 0.25f;
  }

  // Feature maps (N, C*h*w) in inference mode (running BN statistics).
  void Features(const Mat<S>& x, Mat<S>* maps) { trunk_.Forward(x, maps, nullptr, false); }

  // One pretraining step's loss and gradients (accumulated) for a batch with
  // multi-label targets (N, classes) in {0, 1}.
  S TrainLoss(const Mat<S>& x, const Mat<S>& targets) {
    typename ResNet18<S>::Cache tc;
    typename Linear<S>::Cache hc;
    Mat<S> maps, pooled, logits, dlogits, dpooled, dmaps;
    trunk_.Forward(x, &maps, &tc, true);
    gap_.Forward(maps, &pooled);
    head_.Forward(pooled, &logits, &hc);
    const S loss = BceWithLogits(logits, targets, &dlogits);
    head_.Backward(dlogits, hc, &dpooled);
    gap_.Backward(dpooled, &dmaps);
    trunk_.Backward(dmaps, tc, nullptr);  // the frames need no gradient
    return loss;
  }
  // Head logits (N, classes) from feature maps (N, C·h·w) as Features()
  // writes them (evaluation reads the stored maps).
  void LogitsOfMaps(const Mat<S>& maps, Mat<S>* logits) const {
    Mat<S> pooled;
    gap_.Forward(maps, &pooled);
    head_.Forward(pooled, logits, nullptr);
  }

  void VisitParameters(ParameterVisitor<S>* v, const std::string& p) {
    trunk_.VisitParameters(v, p);
    head_.VisitParameters(v, Join(p, "head"));
  }
  void ExportBuffers(std::map<std::string, Mat<S>>* out) const { trunk_.ExportBuffers(out); }
  void ImportBuffers(const std::map<std::string, Mat<S>>& in) { trunk_.ImportBuffers(in); }

 private:
  BackboneConfig cfg_;
  ResNet18<S> trunk_;
  GlobalAvgPool<S> gap_;
  Linear<S> head_;
};

using Backbone = BackboneT<float>;

}  // namespace zsnav::models
