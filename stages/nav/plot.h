// Line plots as PNG (OpenCV): each panel with a title, labelled axes with
// ticks at round values, and a legend; non-finite points are left out.
// Used by the training curves and by `zsnav table --curves`.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "pipeline/status.h"

namespace zsnav::stages {

struct Series {
  std::string name;
  std::vector<double> x, y;
  // The colour: the palette's `group`-th (its index when -1), lighter by a
  // quarter per `shade` (a row's seeds share a hue).
  int group = -1, shade = 0;
};

struct Panel {
  std::string title, xlabel, ylabel;
  std::vector<Series> series;
};

// Draws `p` into `box` of `img` (white background expected).
void DrawPanel(cv::Mat* img, cv::Rect box, const Panel& p);
// Panels stacked vertically, `height` pixels each, written atomically.
pipeline::Status WritePanels(const std::string& png, const std::vector<Panel>& panels, int width = 960,
                             int height = 300);
// A BGR image as PNG, written to a temporary name and renamed (its folder
// created when missing).
pipeline::Status WriteImage(const std::string& png, const cv::Mat& bgr);
// Round tick values covering [lo, hi] (about `n` of them; whole numbers
// only when `integer`, as epochs are).
std::vector<double> Ticks(double lo, double hi, int n = 5, bool integer = false);

}  // namespace zsnav::stages
