#include "stages/nav/curves.h"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "pipeline/json_config.h"

namespace zsnav::stages {

using pipeline::Status;

namespace {

void Plot(cv::Mat* img, cv::Rect box, const std::vector<CurveRow>& rows, double CurveRow::*field, const char* name,
          cv::Scalar color) {
  cv::rectangle(*img, box, cv::Scalar(180, 180, 180), 1);
  double lo = 1e300, hi = -1e300;
  for (const auto& r : rows) lo = std::min(lo, r.*field), hi = std::max(hi, r.*field);
  if (rows.empty()) lo = 0, hi = 1;
  if (hi - lo < 1e-9) hi = lo + 1;
  const double x0 = rows.empty() ? 0 : double(rows.front().step), x1 = rows.empty() ? 1 : double(rows.back().step);
  std::vector<cv::Point> pts;
  for (const auto& r : rows) {
    const double fx = x1 > x0 ? (double(r.step) - x0) / (x1 - x0) : 0.5;
    const double fy = (r.*field - lo) / (hi - lo);
    pts.emplace_back(box.x + 6 + int(fx * (box.width - 12)), box.y + box.height - 6 - int(fy * (box.height - 24)));
  }
  if (pts.size() > 1) cv::polylines(*img, pts, false, color, 2, cv::LINE_AA);
  if (pts.size() == 1) cv::circle(*img, pts[0], 3, color, -1);
  char label[160];
  std::snprintf(label, sizeof(label), "%s  [%.3g, %.3g]   steps %.3g .. %.3g", name, lo, hi, x0, x1);
  cv::putText(*img, label, {box.x + 8, box.y + 16}, cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(40, 40, 40), 1,
              cv::LINE_AA);
}

}  // namespace

Status WriteCurves(const std::string& csv, const std::string& png, const std::vector<CurveRow>& rows) {
  std::string text = "step,episodes,reward,success_rate,episode_length,seconds\n";
  char line[256];
  for (const auto& r : rows) {
    std::snprintf(line, sizeof(line), "%lld,%lld,%.6f,%.4f,%.4f,%.2f\n", (long long)r.step, (long long)r.episodes,
                  r.reward, r.success, r.length, r.seconds);
    text += line;
  }
  ZSNAV_RETURN_IF_ERROR(pipeline::WriteFileAtomic(csv, text));
  cv::Mat img(720, 960, CV_8UC3, cv::Scalar(255, 255, 255));
  Plot(&img, {20, 10, 920, 225}, rows, &CurveRow::reward, "mean episode reward", cv::Scalar(200, 80, 20));
  Plot(&img, {20, 245, 920, 225}, rows, &CurveRow::success, "success rate (%)", cv::Scalar(30, 150, 30));
  Plot(&img, {20, 480, 920, 225}, rows, &CurveRow::length, "episode length", cv::Scalar(30, 30, 200));
  const std::string partial = png + ".partial.png";
  if (!cv::imwrite(partial, img)) return Status::IoError("cannot write " + partial);
  if (std::rename(partial.c_str(), png.c_str()) != 0) return Status::IoError("cannot rename to " + png);
  return Status::Ok();
}

pipeline::StatusOr<std::vector<CurveRow>> ReadCurves(const std::string& csv) {
  std::ifstream in(csv);
  if (!in) return Status::NotFound(csv + ": cannot open");
  std::string line;
  std::getline(in, line);
  if (line.rfind("step,episodes,reward,success_rate,episode_length", 0) != 0)
    return Status::DataError(csv + ": header: expected step,episodes,reward,..., got '" + line + "'");
  std::vector<CurveRow> rows;
  int n = 1;
  while (std::getline(in, line)) {
    ++n;
    CurveRow r;
    long long st = 0, ep = 0;
    if (std::sscanf(line.c_str(), "%lld,%lld,%lf,%lf,%lf,%lf", &st, &ep, &r.reward, &r.success, &r.length,
                    &r.seconds) != 6)
      return Status::DataError(csv + ":" + std::to_string(n) + ": expected 6 numbers, got '" + line + "'");
    r.step = st, r.episodes = ep;
    rows.push_back(r);
  }
  return rows;
}

}  // namespace zsnav::stages
