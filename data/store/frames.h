// The `render` stage's artifact per scene (frames/<scene>.h5, schema 1):
//   states          int32 (S,4)      cell i, j, rotation 0..7, horizon 0..1
//   grid            float64 (5)      nx, nz, x0, z0, step
//   rgb             uint8 (S,H,W,3)  row 0 = top
//   depth           uint16 (S,H,W)   planar depth in millimetres, 0 = none
//   instance        uint16 (S,H,W)   instance id, 0 = structure
//   inst_offsets    int32 (S+1)      CSR over states of the instances seen:
//   inst_ids        int32 (K)          instance id
//   inst_pixels     int32 (K)          pixels of it in the frame
//   inst_min_dist   float32 (K)        nearest visible point, metres (ray)
//   inst_bbox       int32 (K,4)        x1, y1, x2, y2 of its pixels (inclusive)
// Chunks are one frame; gzip when the world's gzip_level > 0.
#pragma once

#include <vector>

#include "pipeline/h5.h"

namespace zsnav::data {

struct FrameStats {
  double grid[5] = {0, 0, 0, 0, 0.25};
  std::vector<int32_t> states;  // S*4
  std::vector<int32_t> inst_offsets{0}, inst_ids, inst_pixels;
  std::vector<float> inst_min_dist;
  std::vector<int32_t> inst_bbox;  // K*4
  int num_states() const { return static_cast<int>(states.size() / 4); }
};

pipeline::Status WriteFrameStats(pipeline::H5File* f, const FrameStats& s);
pipeline::StatusOr<FrameStats> ReadFrameStats(const pipeline::H5File& f);

}  // namespace zsnav::data
