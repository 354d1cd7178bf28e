// Offscreen rendering of scenes with OSMesa (Mesa's llvmpipe, no GPU, no X).
//
// One pass draws three render targets: RGB (lit, procedurally textured),
// instance ids (uint16, 0 = structure) and planar eye depth (float, metres;
// 0 = nothing hit). A Renderer owns one OSMesa context, current on the
// thread that created it: use it from that thread only; make one per
// thread to render scenes in parallel.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "data/catalog/catalog.h"
#include "data/world/scene.h"
#include "pipeline/status.h"

namespace zsnav::data {

struct CameraPose {
  float x = 0, z = 0;  // metres
  int rotation = 0;    // degrees, 0 faces +z, 90 faces +x
  int horizon = 0;     // degrees down (0 level, 30 looking down)
};

struct Frame {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;        // H*W*3, row 0 = top
  std::vector<float> depth;        // H*W planar depth, metres; 0 = none
  std::vector<uint16_t> instance;  // H*W instance id; 0 = structure
};

struct RenderOptions {
  int width = 96, height = 96;
  double fov_deg = 100.0;  // vertical
  double camera_height = 1.5;
  // Views drawn in one pass into a tile atlas (one flush and one read-back
  // per batch, so llvmpipe's rasteriser threads share a large frame).
  int max_batch = 16;
};

// The camera of a pose, as Render() draws it: unit vectors right (s), up
// (u) and forward (f) in the world; the eye is at (x, camera_height, z).
struct CameraAxes {
  Eigen::Vector3f s, u, f;
};
CameraAxes AxesOf(const CameraPose& pose);
// The inverse of Render()'s projection: the world point at planar depth
// `depth` (metres) through the image point (cx, cy) in [0, 1] of the frame
// (row 0 at the top).
Eigen::Vector3f BackProject(const RenderOptions& o, const CameraPose& pose, double cx, double cy, double depth);

class Renderer {
 public:
  ~Renderer();
  // Creates the OSMesa context and the GL program; the error names the
  // cause (library missing, core profile unavailable, shader log).
  static pipeline::StatusOr<std::unique_ptr<Renderer>> Create(const RenderOptions& opt);
  // Uploads a scene's geometry (replaces the previous one).
  pipeline::Status LoadScene(const Scene& scene, const Catalog& catalog);
  void Render(const CameraPose& pose, Frame* out);
  // Renders up to options().max_batch views in one pass; out[i] is pose[i].
  // Matches Render() per view but for rare edge pixels (a view's tile
  // offset changes the rasteriser's sub-pixel snapping; tested).
  void RenderBatch(const CameraPose* poses, int n, Frame* out);
  int triangles() const { return triangles_; }
  const RenderOptions& options() const { return opt_; }
  // The renderer string of the GL driver ("llvmpipe (LLVM 15.0.6, 256 bits)").
  std::string gl_renderer() const;

 private:
  Renderer() = default;
  struct Impl;
  std::unique_ptr<Impl> impl_;
  RenderOptions opt_;
  int triangles_ = 0;
};

// Geometry of a scene as interleaved vertices (what the renderer uploads);
// exposed for tests. Layout per vertex, 20 floats: position 3, normal 3,
// local (object-space) position 3, colour A 3, colour B 3, pattern,
// pattern scale, shininess, emissive, instance id.
constexpr int kVertexFloats = 20;
std::vector<float> BuildSceneMesh(const Scene& scene, const Catalog& catalog);

}  // namespace zsnav::data
