// The `buffers` stage's artifact per scene (buffers/<scene>.h5, schema 1):
// the detector's known objects per state, stored sparsely (CSR over states;
// a class absent from a state has no row, which the dense view turns into a
// zero row with present = 0).
//   pose        float32 (S,4)   agent x, z (m), yaw (deg; 0 faces +z, 90 +x),
//                               horizon (deg down) of each state
//   offsets     int32 (S+1)     rows of state s: [offsets[s], offsets[s+1])
//   cls         int32 (N)       known-class index (the catalog's known order)
//   query       int32 (N)       the decoder query it is the best of
//   score       float32 (N)     p(class) of that query
//   box         float32 (N,4)   x1, y1, x2, y2 in [0, 1] of the frame
//   feature     float (N,d)     the query's decoder feature f_k^c (float16 optional)
//   appearance  float (N,C)     the backbone map mean-pooled over the box (float16 optional)
//   position    float32 (N,3)   world x, y, z of the box centre at its depth
//   distance    float32 (N)     median planar depth in the box's centre, m (0: no depth)
// Attributes: classes (K), dim (d), app_dim (C), present_threshold.
#pragma once

#include <array>
#include <vector>

#include "pipeline/h5.h"

namespace zsnav::data {

struct AgentPose {
  float x = 0, z = 0, yaw_deg = 0, horizon_deg = 0;
};

struct DenseObjects {
  std::vector<float> feature, box, score, position, appearance;  // K*d, K*4, K, K*3, K*C
  std::vector<uint8_t> present;                                  // K
};

struct ObjectBuffers {
  int classes = 0, dim = 0, app_dim = 0;
  double present_threshold = 0.5;
  std::vector<float> pose;  // S*4
  std::vector<int32_t> offsets{0}, cls, query;
  std::vector<float> score, box, feature, appearance, position, distance;
  int num_states() const { return static_cast<int>(pose.size() / 4); }
  int rows() const { return static_cast<int>(cls.size()); }
  AgentPose Pose(int s) const {
    return {pose[size_t(s) * 4], pose[size_t(s) * 4 + 1], pose[size_t(s) * 4 + 2], pose[size_t(s) * 4 + 3]};
  }
  // One state, a row per known class, zeros where absent.
  void Dense(int state, DenseObjects* out) const;
};

pipeline::Status WriteObjectBuffers(pipeline::H5File* f, const ObjectBuffers& b, bool float16);
// vectors = false leaves `feature` and `appearance` unread (their shapes
// are still checked): a streaming reader reads those rows per state.
pipeline::StatusOr<ObjectBuffers> ReadObjectBuffers(const pipeline::H5File& f, bool vectors = true);

// MCFM's egocentric coordinates p ∈ R^6 (DAT, Rh-Dang/DAT models/DAT.py):
//   p = [x_i − x_t, z_i − z_t, sin Δyaw, cos Δyaw, sin Δhorizon, cos Δhorizon]
// with (x_i, z_i, yaw_i, horizon_i) the agent's pose when object i was seen
// and (x_t, z_t, ...) its pose now, Δ = seen − now (radians); an object of
// the current frame has [0, 0, 0, 1, 0, 1]. (DAT's code takes y, the
// constant agent height, where z is meant; we use z.)
std::array<float, 6> DatCoordinates(const AgentPose& seen, const AgentPose& now);
// The depth-based variant: the object's own estimated world position
// (x_o, z_o) in place of the seeing pose, and the bearing and elevation of
// the object from the current camera in place of the pose differences:
//   [x_o − x_t, z_o − z_t, sin β, cos β, sin ε, cos ε]
// β = atan2(x_o − x_t, z_o − z_t) − yaw_t (yaw 0 faces +z), ε = the angle
// below the current horizon of the line from the camera (height cam_y).
std::array<float, 6> DepthCoordinates(const float object_xyz[3], const AgentPose& now, float camera_height);

}  // namespace zsnav::data
