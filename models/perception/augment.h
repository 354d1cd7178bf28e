// Training-time augmentation of perception inputs: frames (mirror, random
// resized crop, photometric jitter) and frozen feature maps (channel drop).
// Every draw comes from the caller's seeded Rng.
#pragma once

#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "pipeline/rng.h"

namespace zsnav::models {

// Mirrors an H × W image of `channels` interleaved values per pixel left to
// right, in place (a frame and its instance mask flip together).
template <typename T>
void MirrorImage(T* px, int H, int W, int channels) {
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W / 2; ++x)
      for (int c = 0; c < channels; ++c)
        std::swap(px[(size_t(y) * W + x) * channels + c], px[(size_t(y) * W + W - 1 - x) * channels + c]);
}

// Scales an RGB frame's values by b·g_c, clamped to 0..255: b uniform in
// [1 − jitter, 1 + jitter] (brightness), g_c uniform in [1 − jitter/2,
// 1 + jitter/2] per channel (tint).
void JitterFrame(uint8_t* rgb, int H, int W, double jitter, pipeline::Rng* rng);

// A labelled instance of a frame: its instance id and its class index.
using FrameInstance = std::pair<int, int>;

// A random resized crop, in place: the square [x0, x0 + c) × [y0, y0 + c)
// of the (H, W) RGB frame (bilinear) and of its instance mask (nearest),
// resized back to (H, W). `kept` gets the `instances` that keep at least
// min_pixels in the zoomed frame and `labels` (K) their classes' presence.
void CropTrainingFrame(uint8_t* rgb, uint16_t* mask, int H, int W, int x0, int y0, int c,
                       const std::vector<FrameInstance>& instances, int min_pixels, int K, float* labels,
                       std::vector<FrameInstance>* kept);

// Zeroes each of the `channels` planes of `plane` values in `row` with
// probability p (draws from `rng`, in channel order) and scales the others
// by 1 / (1 − p).
void DropChannels(float* row, int channels, int plane, double p, pipeline::Rng* rng);

}  // namespace zsnav::models
