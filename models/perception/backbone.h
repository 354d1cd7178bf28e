// The observation backbone: a ResNet-18-family trunk (width 64 at 224² is
// ResNet-18 itself, 512x7x7 out; narrower members for the small profiles)
// and, for pretraining only, a multi-label head over the known classes
// (global average pooling, Linear, BCE) and, optionally, a cell head: a
// 1×1 convolution on the map that says which known classes cover each of
// its cells (BCE per class and cell), which teaches the map where the
// objects are and not only that they are there. Frames are uint8 RGB
// (H, W, 3), normalised as (v / 255 − 0.5) / 0.25 into channel-major rows.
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
  bool cell_head = false;  // pretraining also predicts the classes of each map cell
  // ... and of each cell of the finer map (fine_layer's; the detector's):
  // a small object covers a fraction of one coarse cell, and that layer learns
  // where it is only from a loss at its own resolution.
  bool fine_cell_head = false;
  // The fine map's layer: 3 (layer3, twice the map's side) or 2 (layer2,
  // four times), what Features() writes beside the map and the fine cell
  // head reads.
  int fine_layer = 3;
};

// The loss of one pretraining step, by head.
template <typename S>
struct BackboneLoss {
  S presence = 0, cells = 0, fine_cells = 0;  // BCE means (0 without the head)
  S total() const { return presence + cells + fine_cells; }
};

template <typename S>
class BackboneT {
 public:
  BackboneT(const BackboneConfig& c, pipeline::Rng* rng)
      : cfg_(c), trunk_(c.input, c.width, rng, c.stem_pool), head_(trunk_.out_channels(), c.classes, rng) {
    gap_.c = trunk_.out_channels();
    gap_.hw = trunk_.out_hw() * trunk_.out_hw();
    if (c.cell_head)
      cells_ =
          Conv2d<S>(ConvShape{trunk_.out_channels(), trunk_.out_hw(), trunk_.out_hw(), c.classes, 1, 1, 1, 0}, rng);
    if (c.fine_cell_head)  // drawn after every other weight: without it the network is as before
      fine_cells_ = Conv2d<S>(ConvShape{fine_channels(), fine_side(), fine_side(), c.classes, 1, 1, 1, 0}, rng);
  }
  const BackboneConfig& config() const { return cfg_; }
  int channels() const { return trunk_.out_channels(); }
  int map_side() const { return trunk_.out_hw(); }
  int fine_channels() const { return trunk_.layer_channels(cfg_.fine_layer); }  // the fine map (fine_layer's output)
  int fine_side() const { return trunk_.layer_hw(cfg_.fine_layer); }

  // uint8 (side, side, 3) -> one normalised channel-major row.
  static void Preprocess(const uint8_t* rgb, int side, float* row) {
    for (int y = 0; y < side; ++y)
      for (int x = 0; x < side; ++x)
        for (int c = 0; c < 3; ++c)
          row[(c * side + y) * side + x] = (rgb[(y * side + x) * 3 + c] / 255.f - 0.5f) / 0.25f;
  }

  // Feature maps (N, C*h*w) in inference mode (running BN statistics).
  // With `fine`, also the fine layer's maps (N, fine_channels·fine_side²),
  // the finer map the detector's last decoder layers may read.
  void Features(const Mat<S>& x, Mat<S>* maps, Mat<S>* fine = nullptr) {
    trunk_.Forward(x, maps, nullptr, false, fine, cfg_.fine_layer);
  }

  // One pretraining step's loss and gradients (accumulated) for a batch with
  // multi-label targets (N, classes) in {0, 1} and, with the cell head,
  // cell targets (N, classes·h·w) in {0, 1}, class-major as the maps are
  // channel-major (row n, column k·h·w + y·w + x); with the fine cell head,
  // the same at the fine map's side (N, classes·fine_side²).
  BackboneLoss<S> TrainLoss(const Mat<S>& x, const Mat<S>& targets, const Mat<S>* cell_targets = nullptr,
                            const Mat<S>* fine_cell_targets = nullptr) {
    ZSNAV_CHECK(cfg_.cell_head == (cell_targets != nullptr))
        << "Backbone::TrainLoss(): cell targets " << (cfg_.cell_head ? "missing" : "without a cell head");
    ZSNAV_CHECK(cfg_.fine_cell_head == (fine_cell_targets != nullptr))
        << "Backbone::TrainLoss(): fine cell targets "
        << (cfg_.fine_cell_head ? "missing" : "without a fine cell head");
    typename ResNet18<S>::Cache tc;
    typename Linear<S>::Cache hc;
    Mat<S> maps, pooled, logits, dlogits, dpooled, dmaps, fine, dfine;
    trunk_.Forward(x, &maps, &tc, true, cfg_.fine_cell_head ? &fine : nullptr, cfg_.fine_layer);
    gap_.Forward(maps, &pooled);
    head_.Forward(pooled, &logits, &hc);
    BackboneLoss<S> loss;
    loss.presence = BceWithLogits(logits, targets, &dlogits);
    head_.Backward(dlogits, hc, &dpooled);
    gap_.Backward(dpooled, &dmaps);
    if (cfg_.cell_head) {
      typename Conv2d<S>::Cache cc;
      Mat<S> clogits, dclogits, dmaps2;
      ZSNAV_CHECK(cell_targets->rows() == x.rows() && cell_targets->cols() == cells_.shape().out_size())
          << "Backbone::TrainLoss(): cell targets " << cell_targets->rows() << "x" << cell_targets->cols()
          << ", expected " << x.rows() << "x" << cells_.shape().out_size();
      cells_.Forward(maps, &clogits, &cc);
      loss.cells = BceWithLogits(clogits, *cell_targets, &dclogits);
      cells_.Backward(dclogits, cc, &dmaps2);
      dmaps += dmaps2;
    }
    if (cfg_.fine_cell_head) {
      typename Conv2d<S>::Cache fc;
      Mat<S> flogits, dflogits;
      ZSNAV_CHECK(fine_cell_targets->rows() == x.rows() && fine_cell_targets->cols() == fine_cells_.shape().out_size())
          << "Backbone::TrainLoss(): fine cell targets " << fine_cell_targets->rows() << "x"
          << fine_cell_targets->cols() << ", expected " << x.rows() << "x" << fine_cells_.shape().out_size();
      fine_cells_.Forward(fine, &flogits, &fc);
      loss.fine_cells = BceWithLogits(flogits, *fine_cell_targets, &dflogits);
      fine_cells_.Backward(dflogits, fc, &dfine);
    }
    trunk_.Backward(dmaps, tc, nullptr, cfg_.fine_cell_head ? &dfine : nullptr,
                    cfg_.fine_layer);  // the frames need no gradient
    return loss;
  }
  // Head logits (N, classes) from feature maps (N, C·h·w) as Features()
  // writes them (evaluation reads the stored maps).
  void LogitsOfMaps(const Mat<S>& maps, Mat<S>* logits) const {
    Mat<S> pooled;
    gap_.Forward(maps, &pooled);
    head_.Forward(pooled, logits, nullptr);
  }
  // Cell-head logits (N, classes·h·w) from feature maps (needs the cell head).
  void CellLogitsOfMaps(const Mat<S>& maps, Mat<S>* logits) const {
    ZSNAV_CHECK(cfg_.cell_head) << "Backbone::CellLogitsOfMaps(): no cell head";
    cells_.Forward(maps, logits, nullptr);
  }

  void VisitParameters(ParameterVisitor<S>* v, const std::string& p) {
    trunk_.VisitParameters(v, p);
    head_.VisitParameters(v, Join(p, "head"));
    if (cfg_.cell_head) cells_.VisitParameters(v, Join(p, "cell_head"));
    if (cfg_.fine_cell_head) fine_cells_.VisitParameters(v, Join(p, "fine_cell_head"));
  }
  void ExportBuffers(std::map<std::string, Mat<S>>* out) const { trunk_.ExportBuffers(out); }
  void ImportBuffers(const std::map<std::string, Mat<S>>& in) { trunk_.ImportBuffers(in); }

 private:
  BackboneConfig cfg_;
  ResNet18<S> trunk_;
  GlobalAvgPool<S> gap_;
  Linear<S> head_;
  Conv2d<S> cells_;       // the cell head (cfg_.cell_head)
  Conv2d<S> fine_cells_;  // on the fine map (cfg_.fine_cell_head)
};

using Backbone = BackboneT<float>;

}  // namespace zsnav::models
