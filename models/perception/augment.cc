#include "models/perception/augment.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

namespace zsnav::models {

void JitterFrame(uint8_t* rgb, int H, int W, double jitter, pipeline::Rng* rng) {
  const double b = rng->Uniform(1 - jitter, 1 + jitter);
  float gain[3];
  for (float& g : gain) g = float(b * rng->Uniform(1 - jitter / 2, 1 + jitter / 2));
  for (size_t i = 0, n = size_t(H) * size_t(W); i < n; ++i)
    for (int c = 0; c < 3; ++c) {
      const float v = std::round(float(rgb[3 * i + size_t(c)]) * gain[c]);
      rgb[3 * i + size_t(c)] = uint8_t(std::min(255.f, std::max(0.f, v)));
    }
}

void CropTrainingFrame(uint8_t* rgb, uint16_t* mask, int H, int W, int x0, int y0, int c,
                       const std::vector<FrameInstance>& instances, int min_pixels, int K, float* labels,
                       std::vector<FrameInstance>* kept) {
  const cv::Rect roi(x0, y0, c, c);
  cv::Mat frame(H, W, CV_8UC3, rgb), ids(H, W, CV_16UC1, mask), f2, m2;
  cv::resize(frame(roi), f2, cv::Size(W, H), 0, 0, cv::INTER_LINEAR);
  cv::resize(ids(roi), m2, cv::Size(W, H), 0, 0, cv::INTER_NEAREST);
  f2.copyTo(frame), m2.copyTo(ids);
  std::vector<int> pixels(instances.size(), 0);
  for (size_t i = 0; i < size_t(H) * W; ++i)
    if (mask[i] != 0)
      for (size_t k = 0; k < instances.size(); ++k)
        if (instances[k].first == mask[i]) {
          ++pixels[k];
          break;
        }
  kept->clear();
  std::fill(labels, labels + K, 0.f);
  for (size_t k = 0; k < instances.size(); ++k)
    if (pixels[k] >= min_pixels) labels[instances[k].second] = 1.f, kept->push_back(instances[k]);
}

void DropChannels(float* row, int channels, int plane, double p, pipeline::Rng* rng) {
  const float keep = float(1 / (1 - p));
  for (int c = 0; c < channels; ++c) {
    const float m = rng->Uniform() < p ? 0.f : keep;
    for (int i = 0; i < plane; ++i) row[int64_t(c) * plane + i] *= m;
  }
}

}  // namespace zsnav::models
