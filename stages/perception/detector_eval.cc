#include "stages/perception/detector_eval.h"

#include <cmath>
#include <cstdio>
#include <limits>

#include "data/catalog/catalog.h"
#include "pipeline/json_config.h"
#include "stages/perception/backbone_stage.h"
#include "stages/perception/detector_stage.h"

namespace zsnav::stages {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;

Status CheckIou(double iou, const std::string& what) {
  if (iou > 0 && iou <= 1) return Status::Ok();
  char got[32];
  std::snprintf(got, sizeof(got), "%g", iou);
  return Status::InvalidArgument(what + ": expected in (0, 1], got " + got);
}

StatusOr<DetectorEvaluation> EvaluateDetector(const std::string& dir, const data::WorldConfig& cfg, int split,
                                              int max_states_per_scene, double iou) {
  ZSNAV_RETURN_IF_ERROR(CheckIou(iou, "EvaluateDetector(): iou"));
  const data::Catalog& cat = data::Catalog::Embedded();
  auto net = LoadDetector(dir);
  if (!net.ok()) return net.status();
  auto trained = TrainedDetectorSettings(dir, cfg);
  if (!trained.ok()) return trained.status();
  const DetectorSettings& ds = trained.value();
  std::vector<std::string> names;
  auto samples = BuildDetectorSamples(dir, cfg, ds, split, false, &names);
  if (!samples.ok()) return samples.status();
  std::vector<H5File> feats;
  for (const auto& n : names) {
    auto f = OpenFeatures(dir, n);
    if (!f.ok()) return f.status();
    ZSNAV_RETURN_IF_ERROR(CheckDetectorInputs(f.value().file, net.value().config()));
    feats.push_back(std::move(f.value().file));
  }
  std::vector<std::string> bnames;
  auto bsamples = BuildBackboneSamples(dir, cfg, split, false, &bnames);
  if (!bsamples.ok()) return bsamples.status();
  ZSNAV_CHECK(bnames == names && bsamples.value().size() == samples.value().size())
      << "EvaluateDetector(): backbone and detector samples differ";
  auto backbone = LoadBackbone(dir);
  if (!backbone.ok()) return backbone.status();
  DetectorEvaluation e;
  e.has_cell_head = backbone.value()->config().cell_head;
  std::vector<H5File> frames;  // the instance masks, for the cell head's targets
  for (const auto& n : e.has_cell_head ? names : std::vector<std::string>{}) {
    auto f = H5File::Open(WorldPaths{dir}.frames(n));
    if (!f.ok()) return f.status();
    frames.push_back(std::move(f.value()));
  }
  e.split = data::kSplits[split];
  for (int c : cat.Targets(cfg.family, data::TargetKind::kKnown)) e.names.push_back(cat.classes()[size_t(c)].name);
  const auto& dc = net.value().config();
  const int64_t row = int64_t(dc.channels) * dc.map_side * dc.map_side;
  std::vector<float> input(size_t(net.value().input_size()));
  std::vector<std::vector<models::Detection>> dets, dets1;
  std::vector<std::vector<models::GroundTruth>> gts, gts_unseen, gts_others;
  int64_t tp = 0, fp = 0, fn = 0;
  constexpr int kSweep = 9;  // thresholds 0.1 .. 0.9
  int64_t stp[kSweep] = {}, sfp[kSweep] = {}, sfn[kSweep] = {};
  std::vector<int> per_scene(names.size(), 0);
  const int K = dc.classes;
  std::vector<std::vector<float>> pscore(static_cast<size_t>(K));
  std::vector<std::vector<uint8_t>> plabel(static_cast<size_t>(K));
  models::Mat<float> map(1, row), plogits, clogits;
  const int cells = dc.map_side * dc.map_side;
  std::vector<std::vector<float>> cscore(static_cast<size_t>(K));
  std::vector<std::vector<uint8_t>> clabel(static_cast<size_t>(K));
  std::vector<uint16_t> mask(size_t(cfg.image_height) * cfg.image_width);
  std::vector<float> ctarget(size_t(K) * cells);
  for (size_t i = 0; i < samples.value().size(); ++i) {
    const auto& s = samples.value()[i];
    const auto& b = bsamples.value()[i];
    ZSNAV_CHECK(b.scene == s.scene && b.state == s.state) << "EvaluateDetector(): sample " << i << " differs";
    if (max_states_per_scene > 0 && per_scene[size_t(s.scene)]++ >= max_states_per_scene) continue;
    ZSNAV_RETURN_IF_ERROR(ReadDetectorInput(feats[size_t(s.scene)], s.state, dc, input.data()));
    map = Eigen::Map<const models::Mat<float>>(input.data(), 1, row);
    backbone.value()->LogitsOfMaps(map, &plogits);
    for (int c = 0; c < K; ++c)
      pscore[size_t(c)].push_back(plogits(0, c)), plabel[size_t(c)].push_back(b.labels[size_t(c)] > 0);
    if (e.has_cell_head) {
      ZSNAV_RETURN_IF_ERROR(frames[size_t(s.scene)].ReadBlock(
          "/instance", hsize_t(s.state), Dims{1, hsize_t(cfg.image_height), hsize_t(cfg.image_width)}, mask.data()));
      CellTargets(mask.data(), cfg.image_height, cfg.image_width, dc.map_side, b, K, ctarget.data());
      backbone.value()->CellLogitsOfMaps(map, &clogits);
      for (int c = 0; c < K; ++c)
        for (int j = 0; j < cells; ++j)
          cscore[size_t(c)].push_back(clogits(0, c * cells + j)),
              clabel[size_t(c)].push_back(ctarget[size_t(c) * cells + j] > 0);
    }
    models::Detector<float>::Output out;
    net.value().Forward(input.data(), &out, nullptr);
    dets.push_back(models::PostprocessTopK(out.logits.back(), out.boxes.back(), kDetectionsPerImage, dc.focal));
    dets1.push_back(models::Postprocess(out.logits.back(), out.boxes.back(), dc.focal));
    gts.push_back(s.truths);
    // The diagnostics: each other object's box, ignored for every known class.
    auto with_ignored = [&](const std::vector<models::Box>& boxes, std::vector<models::GroundTruth> g) {
      for (const auto& box : boxes)
        for (int c = 0; c < K; ++c) g.push_back({c, box, true});
      return g;
    };
    gts_unseen.push_back(with_ignored(s.unseen_boxes, s.truths));
    e.images_with_unseen += !s.unseen_boxes.empty();
    gts_others.push_back(with_ignored(s.unknown_boxes, gts_unseen.back()));
    // The buffers' present flags against the classes really there.
    const auto best = BestPerClass(out, dc);
    std::vector<char> there(best.size(), 0);
    for (const auto& t : s.targets) there[size_t(t.cls)] = 1;
    for (size_t c = 0; c < best.size(); ++c) {
      const bool said = best[c].score >= ds.present_threshold;
      tp += said && there[c], fp += said && !there[c], fn += !said && there[c];
      for (int k = 0; k < kSweep; ++k) {
        const bool at = best[c].score >= 0.1 * (k + 1);
        stp[k] += at && there[c], sfp[k] += at && !there[c], sfn[k] += !at && there[c];
      }
    }
  }
  e.images = int(dets.size());
  e.iou = iou;
  e.ap = models::AveragePrecision(dets, gts, dc.classes, iou);
  e.ap_one_per_query = models::AveragePrecision(dets1, gts, dc.classes, iou);
  const double cell = 1.0 / (double(dc.map_side) * dc.map_side);
  e.ap_within_cell = models::AveragePrecision(dets, gts, dc.classes, iou, {0, cell});
  e.ap_larger = models::AveragePrecision(dets, gts, dc.classes, iou, {cell, std::numeric_limits<double>::infinity()});
  double stable_sum = 0;
  for (int c = 0; c < K; ++c)
    if (e.ap.positives[size_t(c)] >= kStableApBoxes) stable_sum += e.ap.ap[size_t(c)], ++e.stable_classes;
  e.map_stable = e.stable_classes ? stable_sum / e.stable_classes : 0.0;
  e.ap_unseen_ignored = models::AveragePrecision(dets, gts_unseen, dc.classes, iou);
  e.ap_others_ignored = models::AveragePrecision(dets, gts_others, dc.classes, iou);
  e.precision = tp + fp ? double(tp) / double(tp + fp) : 0.0;
  e.recall = tp + fn ? double(tp) / double(tp + fn) : 0.0;
  for (int k = 0; k < kSweep; ++k) {
    e.sweep_threshold.push_back(0.1 * (k + 1));
    e.sweep_precision.push_back(stp[k] + sfp[k] ? double(stp[k]) / double(stp[k] + sfp[k]) : 0.0);
    e.sweep_recall.push_back(stp[k] + sfn[k] ? double(stp[k]) / double(stp[k] + sfn[k]) : 0.0);
  }
  auto mean = [](const std::vector<double>& v) {
    double sum = 0;
    int n = 0;
    for (double a : v)
      if (!std::isnan(a)) sum += a, ++n;
    return n ? sum / n : 0.0;
  };
  for (int c = 0; c < K; ++c) e.presence_ap.push_back(models::RankingAp(pscore[size_t(c)], plabel[size_t(c)]));
  e.presence_map = mean(e.presence_ap);
  if (e.has_cell_head) {
    for (int c = 0; c < K; ++c) e.cell_ap.push_back(models::RankingAp(cscore[size_t(c)], clabel[size_t(c)]));
    e.cell_map = mean(e.cell_ap);
  }
  return e;
}

std::string DetectorEvaluationMarkdown(const DetectorEvaluation& e) {
  char line[200];
  std::snprintf(line, sizeof(line), "| class | AP@%g | boxes | backbone presence AP |%s\n|---|---:|---:|---:|%s\n",
                e.iou, e.has_cell_head ? " backbone cell AP |" : "", e.has_cell_head ? "---:|" : "");
  std::string md = line;
  auto ap = [](double v) {
    char b[16];
    if (std::isnan(v)) return std::string("n/a");
    std::snprintf(b, sizeof(b), "%.3f", v);
    return std::string(b);
  };
  for (size_t c = 0; c < e.names.size(); ++c) {
    std::snprintf(line, sizeof(line), "| %s | %s | %d | %s |%s\n", e.names[c].c_str(), ap(e.ap.ap[c]).c_str(),
                  e.ap.positives[c], ap(e.presence_ap[c]).c_str(),
                  e.has_cell_head ? (" " + ap(e.cell_ap[c]) + " |").c_str() : "");
    md += line;
  }
  std::snprintf(line, sizeof(line), "| **mean** | **%.3f** | | %.3f |%s\n\n", e.ap.mean, e.presence_map,
                e.has_cell_head ? (" " + ap(e.cell_map) + " |").c_str() : "");
  md += line;
  std::snprintf(line, sizeof(line), "%s split, %d images; object buffers' present flags: precision %.3f, recall %.3f\n",
                e.split.c_str(), e.images, e.precision, e.recall);
  md += line;
  md += "present flags by threshold (precision/recall):";
  for (size_t k = 0; k < e.sweep_threshold.size(); ++k) {
    std::snprintf(line, sizeof(line), " %.1f %.2f/%.2f", e.sweep_threshold[k], e.sweep_precision[k], e.sweep_recall[k]);
    md += line;
  }
  md += "\n";
  auto boxes = [](const models::ApResult& r) {
    int n = 0;
    for (int p : r.positives) n += p;
    return n;
  };
  std::snprintf(line, sizeof(line), "by size: within one map cell %.4f (%d boxes), larger %.4f (%d boxes)\n",
                e.ap_within_cell.mean, boxes(e.ap_within_cell), e.ap_larger.mean, boxes(e.ap_larger));
  md += line;
  std::snprintf(line, sizeof(line),
                "detections on unseen objects not counted: %.4f; on unseen or unknown ones: %.4f (%d images with an "
                "unseen object)\n",
                e.ap_unseen_ignored.mean, e.ap_others_ignored.mean, e.images_with_unseen);
  md += line;
  std::snprintf(line, sizeof(line), "over the %d classes with at least %d boxes: %.4f\n", e.stable_classes,
                kStableApBoxes, e.map_stable);
  md += line;
  std::snprintf(line, sizeof(line), "one detection per query (DETR's PostProcess): mAP@%g %.4f\n", e.iou,
                e.ap_one_per_query.mean);
  md += line;
  std::snprintf(line, sizeof(line), "mAP@%g: %.4f\n", e.iou, e.ap.mean);
  return md + line;
}

std::string DetectorEvaluationJson(const DetectorEvaluation& e) {
  Json per = Json::object();
  auto num = [](double v) { return std::isnan(v) ? Json(nullptr) : Json(v); };
  for (size_t c = 0; c < e.names.size(); ++c) {
    per[e.names[c]] =
        Json{{"ap", num(e.ap.ap[c])}, {"boxes", e.ap.positives[c]}, {"backbone_presence_ap", num(e.presence_ap[c])}};
    if (e.has_cell_head) per[e.names[c]]["backbone_cell_ap"] = num(e.cell_ap[c]);
  }
  Json j{{"split", e.split},
         {"images", e.images},
         {"iou", e.iou},
         {"map", e.ap.mean},
         {"map_one_per_query", e.ap_one_per_query.mean},
         {"detections_per_image", kDetectionsPerImage},
         {"map_within_cell", e.ap_within_cell.mean},
         {"map_larger", e.ap_larger.mean},
         {"map_unseen_ignored", e.ap_unseen_ignored.mean},
         {"map_unseen_unknown_ignored", e.ap_others_ignored.mean},
         {"images_with_unseen", e.images_with_unseen},
         {"map_stable", e.map_stable},
         {"stable_classes", e.stable_classes},
         {"stable_min_boxes", kStableApBoxes},
         {"per_class", per},
         {"backbone_presence_map", e.presence_map},
         {"present_precision", e.precision},
         {"present_recall", e.recall},
         {"present_sweep",
          {{"threshold", e.sweep_threshold}, {"precision", e.sweep_precision}, {"recall", e.sweep_recall}}}};
  if (e.has_cell_head) j["backbone_cell_map"] = e.cell_map;
  return j.dump(2);
}

}  // namespace zsnav::stages
