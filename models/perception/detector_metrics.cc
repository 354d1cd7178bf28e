#include "models/perception/detector_metrics.h"

#include <limits>
#include <numeric>

namespace zsnav::models {

namespace {

// COCO's AP from a precision / recall curve in score order: the precision
// envelope, read at 101 recall points.
double InterpolatedAp(std::vector<double>* prec, const std::vector<double>& rec) {
  for (size_t k = prec->size(); k-- > 1;) (*prec)[k - 1] = std::max((*prec)[k - 1], (*prec)[k]);
  double ap = 0;
  size_t k = 0;
  for (int t = 0; t <= 100; ++t) {
    const double rt = t / 100.0;
    while (k < rec.size() && rec[k] < rt - 1e-12) ++k;
    ap += k < rec.size() ? (*prec)[k] : 0.0;
  }
  return ap / 101.0;
}

}  // namespace

ApResult AveragePrecision(const std::vector<std::vector<Detection>>& dets,
                          const std::vector<std::vector<GroundTruth>>& gts, int classes, double iou, AreaRange area) {
  ZSNAV_CHECK_EQ(dets.size(), gts.size()) << "AveragePrecision(): images";
  ApResult r;
  r.ap.assign(size_t(classes), std::numeric_limits<double>::quiet_NaN());
  r.positives.assign(size_t(classes), 0);
  int with_gt = 0;
  double sum = 0;
  for (int c = 0; c < classes; ++c) {
    struct Scored {
      double score;
      size_t image;
      Box box;
    };
    std::vector<Scored> all;
    int npos = 0;
    for (size_t i = 0; i < gts.size(); ++i) {
      for (const auto& g : gts[i]) npos += g.cls == c && !g.ignore && area.Contains(g.xyxy);
      for (const auto& d : dets[i])
        if (d.cls == c) all.push_back({d.score, i, d.xyxy});
    }
    r.positives[size_t(c)] = npos;
    if (npos == 0) continue;
    // Highest score first; ties by image then box for determinism.
    std::stable_sort(all.begin(), all.end(), [](const Scored& a, const Scored& b) { return a.score > b.score; });
    std::vector<std::vector<char>> used(gts.size());
    for (size_t i = 0; i < gts.size(); ++i) used[i].assign(gts[i].size(), 0);
    std::vector<double> prec, rec;
    int tp = 0, fp = 0;
    for (const auto& d : all) {
      // Best unmatched real ground truth first, then any ignored one.
      int best = -1;
      double best_iou = 0;
      bool best_ignore = false;
      const auto& g = gts[d.image];
      for (size_t k = 0; k < g.size(); ++k) {
        if (g[k].cls != c || used[d.image][k]) continue;
        const double o = Iou(d.box, g[k].xyxy);
        if (o < iou) continue;
        const bool ignore = g[k].ignore || !area.Contains(g[k].xyxy);
        // A real match beats an ignored one whatever their IoUs (COCO, which
        // sorts the ignored ground truths last); among equals the higher IoU.
        if (best >= 0 && !best_ignore && ignore) continue;
        if (best >= 0 && best_ignore == ignore && o < best_iou) continue;
        best = int(k), best_iou = o, best_ignore = ignore;
      }
      if (best >= 0 && best_ignore) continue;           // neither TP nor FP
      if (best < 0 && !area.Contains(d.box)) continue;  // outside the range, unmatched
      if (best >= 0) {
        used[d.image][size_t(best)] = 1;
        ++tp;
      } else {
        ++fp;
      }
      prec.push_back(double(tp) / double(tp + fp));
      rec.push_back(double(tp) / double(npos));
    }
    r.ap[size_t(c)] = InterpolatedAp(&prec, rec);
    sum += r.ap[size_t(c)];
    ++with_gt;
  }
  r.mean = with_gt ? sum / with_gt : 0.0;
  return r;
}

double RankingAp(const std::vector<float>& scores, const std::vector<uint8_t>& labels) {
  ZSNAV_CHECK_EQ(scores.size(), labels.size()) << "RankingAp(): scores and labels";
  std::vector<size_t> order(scores.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return scores[a] > scores[b]; });
  int npos = 0;
  for (uint8_t l : labels) npos += l != 0;
  if (npos == 0) return std::numeric_limits<double>::quiet_NaN();
  std::vector<double> prec, rec;
  int tp = 0, seen = 0;
  for (size_t i : order) {
    tp += labels[i] != 0, ++seen;
    prec.push_back(double(tp) / seen);
    rec.push_back(double(tp) / npos);
  }
  return InterpolatedAp(&prec, rec);
}

}  // namespace zsnav::models
