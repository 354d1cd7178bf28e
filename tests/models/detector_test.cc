// The DETR-style detector: its set loss and every parameter against finite
// differences (label gradcheck), average precision on hand-made cases, and
// the model learning one small synthetic set in float.
#include "models/perception/detector.h"

#include <gtest/gtest.h>

#include <cmath>

#include "models/nn/optim.h"
#include "tests/support/grad_check.h"

namespace zsnav::models {
namespace {

using testing::GradCheck;
using testing::GradCheckEntry;
using testing::RandomMat;

DetectorConfig SmallConfig() {
  DetectorConfig c;
  c.channels = 6, c.map_side = 2, c.classes = 3;
  c.d = 8, c.heads = 2, c.ffn = 12, c.enc_layers = 1, c.dec_layers = 2, c.queries = 4;
  return c;
}

// SmallConfig with a 5-channel 4x4 finer map read by the last of its two
// decoder layers.
DetectorConfig FineConfig() {
  DetectorConfig c = SmallConfig();
  c.fine_channels = 5, c.fine_side = 4, c.fine_layers = 1;
  return c;
}

// The summed matching and denoising losses of every decoder layer, the
// denoising queries drawn from Rng(noise_seed): what TrainImage descends.
double MatchAndDenoiseLoss(const Detector<double>& det, const Mat<double>& map, const std::vector<DetTarget>& t,
                           const SetLossWeights& w, double ce_norm, double nb, uint64_t noise_seed) {
  const int Q = det.config().queries;
  pipeline::Rng noise(noise_seed);
  const auto dn = det.MakeDenoising(t, &noise);
  Detector<double>::Output out;
  det.Forward(map.data(), &out, nullptr, &dn);
  double L = 0;
  Mat<double> dl, db;
  for (size_t l = 0; l < out.logits.size(); ++l) {
    auto s = SetLoss<double>(out.logits[l].topRows(Q), out.boxes[l].topRows(Q), t, w, ce_norm, nb, &dl, &db);
    auto d = DenoiseLoss<double>(out.logits[l].bottomRows(dn.rows()), out.boxes[l].bottomRows(dn.rows()), t, dn.groups,
                                 w, nb, &dl, &db);
    L += s.ce + s.l1 + s.giou + d.ce + d.l1 + d.giou;
  }
  return L;
}

TEST(GradCheck, DetectorSetLossAndParameters) {
  pipeline::Rng rng(3);
  Detector<double> det(SmallConfig(), &rng);
  const Mat<double> map = RandomMat(1, 6 * 4, 11);
  std::vector<DetTarget> t{{0, {0.3, 0.4, 0.2, 0.3}}, {2, {0.7, 0.6, 0.3, 0.2}}};
  SetLossWeights w;
  const double ce_norm = 2 + 0.1 * 2, nb = 2;
  auto loss = [&]() {
    Detector<double>::Output out;
    det.Forward(map.data(), &out, nullptr);
    double L = 0;
    Mat<double> dl, db;
    for (size_t l = 0; l < out.logits.size(); ++l) {
      auto s = SetLoss(out.logits[l], out.boxes[l], t, w, ce_norm, nb, &dl, &db);
      L += s.ce + s.l1 + s.giou;
    }
    return L;
  };
  auto params = CollectParams<double>(&det);
  std::vector<GradCheckEntry> e;
  for (auto* p : params) e.push_back({p->name, &p->value, &p->grad});
  GradCheck gc;
  auto rep = gc.Check(e, loss, [&]() {
    ZeroGrad<double>(&det);
    det.TrainImage(map.data(), t, w, ce_norm, nb);
  });
  EXPECT_TRUE(rep.ok) << rep.table;
  EXPECT_GT(rep.checked, 300);
  // The head has one output per known class and one for no-object.
  EXPECT_EQ(det.outputs(), 4);
}

// The focal term's derivative against central differences, from deep in
// the negative tail to deep in the positive one, for both targets.
TEST(GradCheck, FocalTerm) {
  for (bool t : {false, true})
    for (double x : {-30.0, -6.0, -1.0, -0.1, 0.0, 0.3, 2.0, 8.0, 30.0}) {
      double dx = 0, unused = 0;
      const double f = FocalTerm(x, t, 0.25, 2.0, &dx);
      const double h = 1e-5;
      const double num = (FocalTerm(x + h, t, 0.25, 2.0, &unused) - FocalTerm(x - h, t, 0.25, 2.0, &unused)) / (2 * h);
      EXPECT_TRUE(std::isfinite(f)) << x;
      EXPECT_NEAR(dx, num, 1e-7 + 1e-5 * std::fabs(num)) << "t " << t << " x " << x;
      // The same value as the textbook formula where that is exact.
      if (std::fabs(x) < 10) {
        const double p = 1 / (1 + std::exp(-x));
        const double want = t ? -0.25 * (1 - p) * (1 - p) * std::log(p) : -0.75 * p * p * std::log(1 - p);
        EXPECT_NEAR(f, want, 1e-12) << "t " << t << " x " << x;
      }
    }
}

// The focal head: no no-object output, every parameter against finite
// differences through the matching and denoising losses, and the
// postprocessing's scores are the sigmoids.
TEST(GradCheck, DetectorFocalLoss) {
  DetectorConfig cfg = SmallConfig();
  cfg.focal = true;
  cfg.dn_groups = 1;
  pipeline::Rng rng(3);
  Detector<double> det(cfg, &rng);
  EXPECT_EQ(det.outputs(), 3);
  const Mat<double> map = RandomMat(1, 6 * 4, 11);
  std::vector<DetTarget> t{{0, {0.3, 0.4, 0.2, 0.3}}, {2, {0.7, 0.6, 0.3, 0.2}}};
  const SetLossWeights w = SetLossWeights::Focal();
  const double nb = 2;
  const int Q = cfg.queries;
  auto loss = [&]() { return MatchAndDenoiseLoss(det, map, t, w, 0, nb, 9); };
  auto params = CollectParams<double>(&det);
  std::vector<GradCheckEntry> e;
  for (auto* p : params) e.push_back({p->name, &p->value, &p->grad});
  // The prior keeps many gradients small (class probabilities near 0.01),
  // down to 1e-7, where the round-off of central differences (|loss| ·
  // 1e-16 / 1e-6 ≈ 1e-9) is a visible part of them; a larger step does not
  // do (the first decoder layer's LayerNorm of near-constant rows is too
  // curved), so agreement is required of gradients above 1e-6 only.
  testing::GradCheckOptions go;
  go.abs_floor = 1e-6;
  GradCheck gc(go);
  auto rep = gc.Check(e, loss, [&]() {
    ZeroGrad<double>(&det);
    pipeline::Rng noise(9);
    auto terms = det.TrainImage(map.data(), t, w, 0, nb, &noise);
    EXPECT_GT(terms.ce, 0.0);
  });
  EXPECT_TRUE(rep.ok) << rep.table;
  EXPECT_GT(rep.checked, 300);
  Detector<double>::Output out;
  det.Forward(map.data(), &out, nullptr);
  const auto top = PostprocessTopK(out.logits.back(), out.boxes.back(), 100, true);
  ASSERT_EQ(top.size(), size_t(Q * 3));  // every (query, class) pair, no no-object
  for (const auto& d : top) EXPECT_NEAR(d.score, Sigmoid(out.logits.back()(d.query, d.cls)), 1e-12);
  // The prior: every class starts near probability 0.01.
  EXPECT_LT(top.front().score, 0.2);
}

// DN-DETR's denoising queries: every parameter (the label embedding too)
// against finite differences through both losses, and the mask: the
// matching queries' predictions do not change when denoising queries join.
TEST(GradCheck, DetectorDenoisingQueries) {
  DetectorConfig cfg = SmallConfig();
  cfg.dn_groups = 2;
  cfg.dn_label_noise = 1.0;  // half the labels flipped: both paths exercised
  pipeline::Rng rng(3);
  Detector<double> det(cfg, &rng);
  const Mat<double> map = RandomMat(1, 6 * 4, 11);
  std::vector<DetTarget> t{{0, {0.3, 0.4, 0.2, 0.3}}, {2, {0.7, 0.6, 0.3, 0.2}}};
  SetLossWeights w;
  const double ce_norm = 2 + 0.1 * 2, nb = 2;
  const int Q = cfg.queries;
  auto loss = [&]() { return MatchAndDenoiseLoss(det, map, t, w, ce_norm, nb, 9); };
  auto params = CollectParams<double>(&det);
  bool has_label = false;
  std::vector<GradCheckEntry> e;
  for (auto* p : params) {
    e.push_back({p->name, &p->value, &p->grad});
    has_label = has_label || p->name == "label_enc.weight";
  }
  EXPECT_TRUE(has_label);
  GradCheck gc;
  auto rep = gc.Check(e, loss, [&]() {
    ZeroGrad<double>(&det);
    pipeline::Rng noise(9);
    auto terms = det.TrainImage(map.data(), t, w, ce_norm, nb, &noise);
    EXPECT_GT(terms.dn, 0.0);
  });
  EXPECT_TRUE(rep.ok) << rep.table;
  EXPECT_GT(rep.checked, 300);

  pipeline::Rng noise(9);
  const auto dn = det.MakeDenoising(t, &noise);
  ASSERT_EQ(dn.rows(), 4);
  bool flipped = false;
  for (int r = 0; r < dn.rows(); ++r) flipped = flipped || dn.labels[size_t(r)] != t[size_t(r % 2)].cls;
  EXPECT_TRUE(flipped) << "label noise 1.0 should flip some of four labels";
  Detector<double>::Output with, without;
  det.Forward(map.data(), &with, nullptr, &dn);
  det.Forward(map.data(), &without, nullptr);
  ASSERT_EQ(with.logits.back().rows(), Q + 4);
  for (size_t l = 0; l < with.logits.size(); ++l) {
    EXPECT_LT((with.logits[l].topRows(Q) - without.logits[l]).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT((with.boxes[l].topRows(Q) - without.boxes[l]).cwiseAbs().maxCoeff(), 1e-12);
  }
  // No targets, no denoising queries.
  EXPECT_EQ(det.MakeDenoising({}, &noise).rows(), 0);
}

// The batched pass (the training fast path) against image by image (the
// gradient-checked path): outputs, losses and every parameter's gradient,
// with denoising queries, an image without targets and ragged row counts.
void ExpectBatchedEqualsImageByImage(DetectorConfig cfg) {
  cfg.dn_groups = 2;
  cfg.dn_label_noise = 0.5;
  pipeline::Rng rng(5);
  Detector<double> one(cfg, &rng), batched = one;
  std::vector<Mat<double>> maps;
  for (int b = 0; b < 3; ++b) maps.push_back(RandomMat(1, int(one.input_size()), 20 + b));
  const std::vector<std::vector<DetTarget>> t{
      {{0, {0.3, 0.4, 0.2, 0.3}}, {2, {0.7, 0.6, 0.3, 0.2}}}, {}, {{1, {0.5, 0.5, 0.4, 0.6}}}};
  SetLossWeights w;
  const double ce_norm = 3 + 0.1 * 9, nb = 3;
  ZeroGrad<double>(&one);
  ZeroGrad<double>(&batched);
  std::vector<SetLossTerms> per;
  for (int b = 0; b < 3; ++b) {
    pipeline::Rng noise(40 + uint64_t(b));
    per.push_back(one.TrainImage(maps[size_t(b)].data(), t[size_t(b)], w, ce_norm, nb, &noise));
  }
  std::vector<pipeline::Rng> noises;
  for (int b = 0; b < 3; ++b) noises.emplace_back(40 + uint64_t(b));
  const auto all = batched.TrainBatch({maps[0].data(), maps[1].data(), maps[2].data()}, {&t[0], &t[1], &t[2]}, w,
                                      ce_norm, nb, {&noises[0], &noises[1], &noises[2]});
  ASSERT_EQ(all.size(), 3u);
  for (int b = 0; b < 3; ++b) {
    EXPECT_NEAR(all[size_t(b)].ce, per[size_t(b)].ce, 1e-12) << b;
    EXPECT_NEAR(all[size_t(b)].l1, per[size_t(b)].l1, 1e-12) << b;
    EXPECT_NEAR(all[size_t(b)].giou, per[size_t(b)].giou, 1e-12) << b;
    EXPECT_NEAR(all[size_t(b)].dn, per[size_t(b)].dn, 1e-12) << b;
  }
  EXPECT_GT(all[0].dn, 0.0);
  EXPECT_EQ(all[1].dn, 0.0);
  auto pa = CollectParams<double>(&one), pb = CollectParams<double>(&batched);
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pa.size(); ++i) {
    const double scale = std::max(1.0, pa[i]->grad.cwiseAbs().maxCoeff());
    EXPECT_LT((pa[i]->grad - pb[i]->grad).cwiseAbs().maxCoeff(), 1e-12 * scale) << pa[i]->name;
    EXPECT_GT(pa[i]->grad.cwiseAbs().maxCoeff(), 0.0) << pa[i]->name;
  }
  // Inference: the batch's rows are the images' rows, in order.
  Detector<double>::Output whole;
  one.ForwardBatch({maps[0].data(), maps[1].data(), maps[2].data()}, &whole, nullptr);
  for (int b = 0; b < 3; ++b) {
    Detector<double>::Output single;
    one.Forward(maps[size_t(b)].data(), &single, nullptr);
    for (size_t l = 0; l < single.logits.size(); ++l) {
      EXPECT_LT((whole.logits[l].middleRows(b * cfg.queries, cfg.queries) - single.logits[l]).cwiseAbs().maxCoeff(),
                1e-12);
      EXPECT_LT((whole.boxes[l].middleRows(b * cfg.queries, cfg.queries) - single.boxes[l]).cwiseAbs().maxCoeff(),
                1e-12);
    }
  }
}
TEST(Detector, BatchedTrainingEqualsImageByImage) { ExpectBatchedEqualsImageByImage(SmallConfig()); }
// The same with the finer map read by the last decoder layer: the batch's
// fine tokens and their upsampled memory stay within each image.
TEST(Detector, BatchedTrainingEqualsImageByImageWithTheFinerMap) { ExpectBatchedEqualsImageByImage(FineConfig()); }
// And with box refinement (the denoising rows refine too).
TEST(Detector, BatchedTrainingEqualsImageByImageWithBoxRefinement) {
  DetectorConfig c = FineConfig();
  c.refine = true;
  ExpectBatchedEqualsImageByImage(c);
}

// The finer map: every parameter (the fine projection, and the encoder
// through the upsampled memory) against finite differences, focal head and
// denoising on; the first decoder layer reads the coarse memory only, the
// last the fine tokens.
TEST(GradCheck, DetectorFinerMap) {
  DetectorConfig cfg = FineConfig();
  cfg.focal = true;
  cfg.dn_groups = 1;
  pipeline::Rng rng(8);
  Detector<double> det(cfg, &rng);
  ASSERT_EQ(det.input_size(), 6 * 4 + 5 * 16);
  const Mat<double> map = RandomMat(1, int(det.input_size()), 17);
  const std::vector<DetTarget> t{{0, {0.3, 0.4, 0.2, 0.3}}, {2, {0.7, 0.6, 0.3, 0.2}}};
  const SetLossWeights w = SetLossWeights::Focal();
  const double nb = 2;
  auto loss = [&]() { return MatchAndDenoiseLoss(det, map, t, w, 0, nb, 9); };
  auto params = CollectParams<double>(&det);
  std::vector<GradCheckEntry> e;
  bool has_fine = false;
  for (auto* p : params) {
    e.push_back({p->name, &p->value, &p->grad});
    has_fine = has_fine || p->name.rfind("input_proj_fine", 0) == 0;
  }
  EXPECT_TRUE(has_fine);
  testing::GradCheckOptions go;
  go.abs_floor = 1e-6;  // as DetectorFocalLoss: below it the central differences are round-off
  GradCheck gc(go);
  auto rep = gc.Check(e, loss, [&]() {
    ZeroGrad<double>(&det);
    pipeline::Rng noise(9);
    det.TrainImage(map.data(), t, w, 0, nb, &noise);
  });
  EXPECT_TRUE(rep.ok) << rep.table;
  EXPECT_GT(rep.checked, 400);
  // Changing the finer map moves the last layer's output only.
  Mat<double> other = map;
  for (int64_t i = 6 * 4; i < det.input_size(); ++i) other(0, Eigen::Index(i)) += 0.5;
  Detector<double>::Output a, b;
  det.Forward(map.data(), &a, nullptr);
  det.Forward(other.data(), &b, nullptr);
  EXPECT_EQ((a.boxes[0] - b.boxes[0]).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_GT((a.boxes[1] - b.boxes[1]).cwiseAbs().maxCoeff(), 1e-6);
}

// Iterative box refinement with the full gradient (refine_detach off):
// every parameter against finite differences, with denoising and the focal
// head, three decoder layers so that a box's gradient flows through two
// later ones. Detaching changes the gradient only, never the outputs.
TEST(GradCheck, DetectorBoxRefinement) {
  DetectorConfig cfg = SmallConfig();
  cfg.dec_layers = 3, cfg.focal = true, cfg.dn_groups = 1;
  cfg.refine = true, cfg.refine_detach = false;
  pipeline::Rng rng(12);
  Detector<double> det(cfg, &rng);
  const Mat<double> map = RandomMat(1, int(det.input_size()), 19);
  const std::vector<DetTarget> t{{0, {0.3, 0.4, 0.2, 0.3}}, {2, {0.7, 0.6, 0.3, 0.2}}};
  const SetLossWeights w = SetLossWeights::Focal();
  const double nb = 2;
  auto loss = [&]() { return MatchAndDenoiseLoss(det, map, t, w, 0, nb, 9); };
  auto params = CollectParams<double>(&det);
  std::vector<GradCheckEntry> e;
  for (auto* p : params) e.push_back({p->name, &p->value, &p->grad});
  testing::GradCheckOptions go;
  go.abs_floor = 1e-6;  // as DetectorFocalLoss
  GradCheck gc(go);
  auto train = [&](Detector<double>* d) {
    ZeroGrad<double>(d);
    pipeline::Rng noise(9);
    d->TrainImage(map.data(), t, w, 0, nb, &noise);
  };
  auto rep = gc.Check(e, loss, [&]() { train(&det); });
  EXPECT_TRUE(rep.ok) << rep.table;
  EXPECT_GT(rep.checked, 300);

  // Against the same weights without refinement: the first layer's boxes
  // (from the anchors) and every logit are unchanged, later boxes move.
  DetectorConfig plain_cfg = cfg;
  plain_cfg.refine = false;
  Detector<double> plain(plain_cfg, &rng);
  auto pp = CollectParams<double>(&plain);
  ASSERT_EQ(pp.size(), params.size());
  for (size_t i = 0; i < pp.size(); ++i) pp[i]->value = params[i]->value;
  Detector<double>::Output a, b;
  det.Forward(map.data(), &a, nullptr);
  plain.Forward(map.data(), &b, nullptr);
  EXPECT_EQ((a.boxes[0] - b.boxes[0]).cwiseAbs().maxCoeff(), 0.0);  // the first layer is the anchors'
  EXPECT_GT((a.boxes[2] - b.boxes[2]).cwiseAbs().maxCoeff(), 1e-6);
  EXPECT_EQ((a.logits[2] - b.logits[2]).cwiseAbs().maxCoeff(), 0.0);  // refinement moves boxes only

  // Detached: the same outputs, the gradient without the path through the
  // previous boxes (so the decoder's and heads' gradients differ).
  DetectorConfig detached_cfg = cfg;
  detached_cfg.refine_detach = true;
  Detector<double> detached(detached_cfg, &rng);
  auto pd = CollectParams<double>(&detached);
  for (size_t i = 0; i < pd.size(); ++i) pd[i]->value = params[i]->value;
  Detector<double>::Output c;
  detached.Forward(map.data(), &c, nullptr);
  EXPECT_EQ((a.boxes[2] - c.boxes[2]).cwiseAbs().maxCoeff(), 0.0);
  train(&det);
  train(&detached);
  double diff = 0;
  for (size_t i = 0; i < pd.size(); ++i) {
    EXPECT_TRUE(pd[i]->grad.allFinite()) << pd[i]->name;
    diff = std::max(diff, (pd[i]->grad - params[i]->grad).cwiseAbs().maxCoeff());
  }
  EXPECT_GT(diff, 1e-6);
}

TEST(AveragePrecision, HandCases) {
  // One image, two ground truths of class 0; three detections: a hit, a
  // duplicate of it (FP) and a hit on the second, in that score order.
  std::vector<std::vector<GroundTruth>> g{{{0, {0, 0, 0.5, 0.5}}, {0, {0.5, 0.5, 1, 1}}}};
  std::vector<std::vector<Detection>> d{
      {{0, 0, 0.9, {0, 0, 0.5, 0.5}}, {1, 0, 0.8, {0.01, 0, 0.5, 0.5}}, {2, 0, 0.7, {0.5, 0.5, 1, 1}}}};
  auto r = AveragePrecision(d, g, 2, 0.5);
  // Precision at recall 0.5 is 1, at recall 1 it is 2/3: AP = (51 * 1 + 50 * 2/3) / 101.
  EXPECT_NEAR(r.ap[0], (51 + 50 * 2.0 / 3) / 101, 1e-12);
  EXPECT_TRUE(std::isnan(r.ap[1]));
  EXPECT_NEAR(r.mean, r.ap[0], 1e-12);
  // Perfect ordering gives 1; an ignored ground truth swallows its detection.
  d[0].erase(d[0].begin() + 1);
  EXPECT_NEAR(AveragePrecision(d, g, 2).ap[0], 1.0, 1e-12);
  g[0].push_back({0, {0.2, 0.6, 0.4, 0.9}, true});
  d[0].push_back({3, 0, 0.95, {0.2, 0.6, 0.4, 0.9}});
  EXPECT_NEAR(AveragePrecision(d, g, 2).ap[0], 1.0, 1e-12);
  EXPECT_NEAR(Iou({0, 0, 2, 2}, {1, 0, 3, 2}), 1.0 / 3, 1e-12);
  // Area ranges (COCO's small / large): the ground truths of areas 0.25
  // and 0.06 count only in their own range; an unmatched detection outside
  // the range is ignored, one inside it is a false positive.
  std::vector<std::vector<GroundTruth>> gs{{{0, {0, 0, 0.5, 0.5}}, {0, {0.6, 0.6, 0.9, 0.8}}}};
  std::vector<std::vector<Detection>> ds{{{0, 0, 0.9, {0, 0, 0.5, 0.5}},        // large, hits
                                          {1, 0, 0.8, {0.6, 0.0, 0.9, 0.2}},    // small, misses
                                          {2, 0, 0.7, {0.6, 0.6, 0.9, 0.8}}}};  // small, hits
  const AreaRange small{0, 0.1}, large{0.1, 1.0};
  auto rs = AveragePrecision(ds, gs, 1, 0.5, small), rl = AveragePrecision(ds, gs, 1, 0.5, large);
  EXPECT_EQ(rs.positives[0], 1);
  EXPECT_EQ(rl.positives[0], 1);
  // small: the large hit is ignored; the small miss (FP) ranks above the
  // small hit: precision 1/2 at recall 1.
  EXPECT_NEAR(rs.ap[0], 0.5, 1e-12);
  // large: the hit first; the small miss is ignored, the small hit matches
  // an ignored ground truth: AP 1.
  EXPECT_NEAR(rl.ap[0], 1.0, 1e-12);
  EXPECT_NEAR(AveragePrecision(ds, gs, 1, 0.5).ap[0], (51 + 50 * 2.0 / 3) / 101, 1e-12);
  // A real match beats an ignored one even when the ignored box, listed
  // first, overlaps the detection more (COCO): the detection is a true
  // positive (AP 1), not swallowed (which would leave the truth missed, AP 0).
  std::vector<std::vector<GroundTruth>> gi{{{0, {0, 0, 0.5, 0.5}, true}, {0, {0, 0, 0.5, 0.4}}}};
  std::vector<std::vector<Detection>> di{{{0, 0, 0.9, {0, 0, 0.5, 0.5}}}};  // IoU 1 with the ignored, 0.8 with the real
  EXPECT_NEAR(AveragePrecision(di, gi, 1, 0.5).ap[0], 1.0, 1e-12);
}

// Top-k (query, class) pairs against the one-per-query PostProcess.
TEST(Postprocess, TopKPairsAndOnePerQuery) {
  // Two queries, classes 0, 1 and no-object (column 2).
  Mat<double> logits(2, 3), boxes(2, 4);
  logits << std::log(0.5), std::log(0.4), std::log(0.1),  // query 0: class 0 (0.5), class 1 (0.4)
      std::log(0.2), std::log(0.2), std::log(0.6);        // query 1: a tie of 0.2, mostly no-object
  boxes << 0.5, 0.5, 0.2, 0.2, 0.25, 0.25, 0.5, 0.5;
  auto one = Postprocess(logits, boxes);
  ASSERT_EQ(one.size(), 2u);
  EXPECT_EQ(one[0].cls, 0);
  EXPECT_NEAR(one[0].score, 0.5, 1e-12);
  EXPECT_EQ(one[1].cls, 0);  // the tie goes to the lower class
  auto top = PostprocessTopK(logits, boxes, 3);
  ASSERT_EQ(top.size(), 3u);
  const int want[3][2] = {{0, 0}, {0, 1}, {1, 0}};  // (query, class) by score, ties by query then class
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(top[size_t(i)].query, want[i][0]) << i;
    EXPECT_EQ(top[size_t(i)].cls, want[i][1]) << i;
  }
  EXPECT_NEAR(top[1].score, 0.4, 1e-12);
  EXPECT_NEAR(top[1].xyxy[0], 0.4, 1e-12);                    // the query's box for each of its classes
  EXPECT_EQ(PostprocessTopK(logits, boxes, 100).size(), 4u);  // every pair
  EXPECT_TRUE(PostprocessTopK(logits, boxes, 0).empty());
  // Its own queries' detections only add to what it finds: a second class
  // per query turns a miss into a hit.
  std::vector<std::vector<GroundTruth>> g{{{1, {0.4, 0.4, 0.6, 0.6}}}};
  EXPECT_NEAR(AveragePrecision(std::vector<std::vector<Detection>>{one}, g, 2).ap[1], 0.0, 1e-12);
  EXPECT_NEAR(AveragePrecision(std::vector<std::vector<Detection>>{top}, g, 2).ap[1], 1.0, 1e-12);
}

TEST(RankingAp, HandCases) {
  // Ranked: positive, negative, positive, negative. Precision 1 up to recall
  // 0.5, then 2/3: the same 101-point AP as the detection case above.
  EXPECT_NEAR(RankingAp({0.9f, 0.8f, 0.7f, 0.6f}, {1, 0, 1, 0}), (51 + 50 * 2.0 / 3) / 101, 1e-12);
  // The order of the items does not matter, only that of the scores.
  EXPECT_NEAR(RankingAp({0.6f, 0.7f, 0.9f, 0.8f}, {0, 1, 1, 0}), (51 + 50 * 2.0 / 3) / 101, 1e-12);
  EXPECT_NEAR(RankingAp({-1.f, 2.f, 3.f}, {0, 1, 1}), 1.0, 1e-12);
  EXPECT_TRUE(std::isnan(RankingAp({1.f, 2.f}, {0, 0})));
}

// A synthetic set: a map's channel c at token t lights up for an object of
// class c whose box centre falls in cell t; the detector must learn it.
TEST(Detector, LearnsASmallSyntheticSet) {
  DetectorConfig c;
  c.channels = 3, c.map_side = 2, c.classes = 3;
  c.d = 32, c.heads = 4, c.ffn = 64, c.enc_layers = 1, c.dec_layers = 2, c.queries = 6;
  pipeline::Rng rng(5);
  Detector<float> det(c, &rng);
  std::vector<Mat<float>> maps;
  std::vector<std::vector<DetTarget>> targets;
  for (int n = 0; n < 6; ++n) {
    Mat<float> m = Mat<float>::Zero(1, 3 * 4);
    std::vector<DetTarget> t;
    for (int k = 0; k < 2; ++k) {
      const int cls = (n + k) % 3, cell = (n * 2 + k * 3) % 4;
      if (k == 1 && cell == (n * 2) % 4) continue;
      m(0, cls * 4 + cell) = 1.f;
      const double cx = 0.25 + 0.5 * (cell % 2), cy = 0.25 + 0.5 * (cell / 2);
      t.push_back({cls, {cx, cy, 0.3, 0.3}});
    }
    maps.push_back(m);
    targets.push_back(t);
  }
  auto params = CollectParams<float>(&det);
  AdamOptions ao;
  ao.lr = 1e-3, ao.eps = 1e-8, ao.amsgrad = false;
  Adam<float> adam(params, ao);
  SetLossWeights w;
  double ce_norm = 0, nb = 0;
  for (const auto& t : targets)
    ce_norm += double(t.size()) + w.no_object * double(c.queries - int(t.size())), nb += double(t.size());
  for (int step = 0; step < 400; ++step) {
    ZeroGrad<float>(&det);
    for (size_t n = 0; n < maps.size(); ++n) det.TrainImage(maps[n].data(), targets[n], w, ce_norm, nb);
    adam.Step();
  }
  std::vector<std::vector<Detection>> dets;
  std::vector<std::vector<GroundTruth>> gts;
  for (size_t n = 0; n < maps.size(); ++n) {
    Detector<float>::Output out;
    det.Forward(maps[n].data(), &out, nullptr);
    dets.push_back(Postprocess(out.logits.back(), out.boxes.back()));
    gts.emplace_back();
    for (const auto& t : targets[n]) gts.back().push_back({t.cls, CxcywhToXyxy(t.cxcywh)});
  }
  auto ap = AveragePrecision(dets, gts, 3, 0.5);
  EXPECT_GT(ap.mean, 0.95) << ap.ap[0] << " " << ap.ap[1] << " " << ap.ap[2];
}

}  // namespace
}  // namespace zsnav::models
