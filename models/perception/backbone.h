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
  int input = 64;    // square input side (frames are resized to it)
  int width = 8;     // ResNet width (64: ResNet-18)
  int classes = 20;  // known classes of the pretraining head
};

class Backbone {
 public:
  Backbone(const BackboneConfig& c, pipeline::Rng* rng)
      : cfg_(c), trunk_(c.input, c.width, rng), head_(trunk_.out_channels(), c.classes, rng) {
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
  void Features(const Mat<float>& x, Mat<float>* maps) { trunk_.Forward(x, maps, nullptr, false); }

  // One pretraining step's loss and gradients (accumulated) for a batch with
  // multi-label targets (N, classes) in {0, 1}.
  float TrainLoss(const Mat<float>& x, const Mat<float>& targets) {
    typename ResNet18<float>::Cache tc;
    typename Linear<float>::Cache hc;
    Mat<float> maps, pooled, logits, dlogits, dpooled, dmaps, dx;
    trunk_.Forward(x, &maps, &tc, true);
    gap_.Forward(maps, &pooled);
    head_.Forward(pooled, &logits, &hc);
    const float loss = BceWithLogits(logits, targets, &dlogits);
    head_.Backward(dlogits, hc, &dpooled);
    gap_.Backward(dpooled, &dmaps);
    trunk_.Backward(dmaps, tc, &dx);
    return loss;
  }
  // Head logits in inference mode (for tests and evaluation).
  void Logits(const Mat<float>& x, Mat<float>* logits) {
    Mat<float> maps, pooled;
    trunk_.Forward(x, &maps, nullptr, false);
    gap_.Forward(maps, &pooled);
    head_.Forward(pooled, logits, nullptr);
  }

  void VisitParameters(ParameterVisitor<float>* v, const std::string& p) {
    trunk_.VisitParameters(v, p);
    head_.VisitParameters(v, Join(p, "head"));
  }
  void ExportBuffers(std::map<std::string, Mat<float>>* out) const { trunk_.ExportBuffers(out); }
  void ImportBuffers(const std::map<std::string, Mat<float>>& in) { trunk_.ImportBuffers(in); }

 private:
  BackboneConfig cfg_;
  ResNet18<float> trunk_;
  GlobalAvgPool<float> gap_;
  Linear<float> head_;
};

}  // namespace zsnav::models
