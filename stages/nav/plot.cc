#include "stages/nav/plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "pipeline/artifact.h"

namespace zsnav::stages {

std::vector<double> Ticks(double lo, double hi, int n, bool integer) {
  if (!(hi > lo)) hi = lo + 1;
  const double raw = (hi - lo) / std::max(1, n);
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * mag >= raw) {
      step = m * mag;
      break;
    }
  if (integer) step = std::max(step, 1.0);
  std::vector<double> t;
  for (double v = std::ceil(lo / step) * step; v <= hi + 1e-9 * step; v += step) t.push_back(std::fabs(v) < 1e-12 * step ? 0 : v);
  return t;
}

namespace {

const cv::Scalar kPalette[] = {{180, 100, 30}, {40, 150, 40}, {30, 40, 200}, {150, 50, 150}, {20, 150, 200},
                               {110, 110, 110}, {200, 160, 40}, {80, 30, 120}, {40, 200, 150}, {0, 90, 180}};

std::string Num(double v) {
  char b[32];
  if (std::fabs(v) >= 1e5 && std::fmod(v, 1e5) == 0) {
    std::snprintf(b, sizeof(b), "%gM", v / 1e6);
  } else if (std::fabs(v) >= 1e4 && std::fmod(v, 1e3) == 0) {
    std::snprintf(b, sizeof(b), "%gk", v / 1e3);
  } else {
    std::snprintf(b, sizeof(b), "%g", v);
  }
  return b;
}

void Text(cv::Mat* img, const std::string& s, cv::Point at, double scale = 0.42, int thick = 1) {
  cv::putText(*img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(30, 30, 30), thick, cv::LINE_AA);
}

}  // namespace

void DrawPanel(cv::Mat* img, cv::Rect box, const Panel& p) {
  const int left = 70, right = 170, top = 44, bottom = 44;
  const cv::Rect plot(box.x + left, box.y + top, box.width - left - right, box.height - top - bottom);
  double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
  for (const Series& s : p.series)
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i)
      if (std::isfinite(s.x[i]) && std::isfinite(s.y[i]))
        x0 = std::min(x0, s.x[i]), x1 = std::max(x1, s.x[i]), y0 = std::min(y0, s.y[i]), y1 = std::max(y1, s.y[i]);
  if (x0 > x1) x0 = 0, x1 = 1, y0 = 0, y1 = 1;
  if (x1 - x0 < 1e-12) x1 = x0 + 1;
  if (y1 - y0 < 1e-12) y0 -= 0.5, y1 += 0.5;
  const double pad = 0.05 * (y1 - y0);
  y0 -= pad, y1 += pad;
  auto X = [&](double v) { return plot.x + int(std::lround((v - x0) / (x1 - x0) * plot.width)); };
  auto Y = [&](double v) { return plot.y + plot.height - int(std::lround((v - y0) / (y1 - y0) * plot.height)); };
  int base = 0;
  const cv::Size tw = cv::getTextSize(p.title, cv::FONT_HERSHEY_SIMPLEX, 0.55, 1, &base);
  Text(img, p.title, {plot.x + (plot.width - tw.width) / 2, box.y + 18}, 0.55, 1);
  for (double t : Ticks(y0, y1)) {
    cv::line(*img, {plot.x, Y(t)}, {plot.x + plot.width, Y(t)}, cv::Scalar(230, 230, 230), 1);
    cv::line(*img, {plot.x - 4, Y(t)}, {plot.x, Y(t)}, cv::Scalar(60, 60, 60), 1);
    Text(img, Num(t), {box.x + 8, Y(t) + 4});
  }
  bool whole = true;
  for (const Series& se : p.series)
    for (double v : se.x) whole = whole && std::isfinite(v) && v == std::floor(v);
  for (double t : Ticks(x0, x1, 6, whole)) {
    cv::line(*img, {X(t), plot.y + plot.height}, {X(t), plot.y + plot.height + 4}, cv::Scalar(60, 60, 60), 1);
    Text(img, Num(t), {X(t) - 12, plot.y + plot.height + 18});
  }
  cv::rectangle(*img, plot, cv::Scalar(60, 60, 60), 1);
  Text(img, p.xlabel, {plot.x + plot.width / 2 - 40, box.y + box.height - 8});
  Text(img, p.ylabel, {box.x + 8, plot.y - 12});
  for (size_t k = 0; k < p.series.size(); ++k) {
    const Series& s = p.series[k];
    const size_t np = sizeof(kPalette) / sizeof(kPalette[0]);
    const cv::Scalar base = kPalette[size_t(s.group >= 0 ? s.group : int(k)) % np];
    const double w = std::min(0.75, 0.25 * s.shade);
    const cv::Scalar c = base * (1 - w) + cv::Scalar(255, 255, 255) * w;
    std::vector<cv::Point> pts;
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i)
      if (std::isfinite(s.x[i]) && std::isfinite(s.y[i])) pts.emplace_back(X(s.x[i]), Y(s.y[i]));
    if (pts.size() > 1) cv::polylines(*img, pts, false, c, 2, cv::LINE_AA);
    if (pts.size() == 1) cv::circle(*img, pts[0], 3, c, -1);
    const int ly = plot.y + 12 + int(k) * 18;
    cv::line(*img, {plot.x + plot.width + 12, ly - 4}, {plot.x + plot.width + 34, ly - 4}, c, 2, cv::LINE_AA);
    Text(img, s.name.substr(0, 20), {plot.x + plot.width + 40, ly});
  }
}

pipeline::Status WriteImage(const std::string& png, const cv::Mat& bgr) {
  const size_t slash = png.rfind('/');
  if (slash != std::string::npos && !pipeline::MakeDirs(png.substr(0, slash)))
    return pipeline::Status::IoError("cannot create " + png.substr(0, slash));
  const std::string partial = png + ".partial.png";
  if (!cv::imwrite(partial, bgr)) return pipeline::Status::IoError("cannot write " + partial);
  if (std::rename(partial.c_str(), png.c_str()) != 0) return pipeline::Status::IoError("cannot rename to " + png);
  return pipeline::Status::Ok();
}

pipeline::Status WritePanels(const std::string& png, const std::vector<Panel>& panels, int width, int height) {
  cv::Mat img(std::max(1, int(panels.size())) * height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  for (size_t k = 0; k < panels.size(); ++k) DrawPanel(&img, {0, int(k) * height, width, height}, panels[k]);
  return WriteImage(png, img);
}

}  // namespace zsnav::stages
