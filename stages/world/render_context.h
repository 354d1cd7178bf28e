// Helpers shared by the world stages (internal to stages/world).
#pragma once

#include <string>
#include <vector>

#include "data/render/renderer.h"
#include "data/store/frames.h"
#include "data/world/scene.h"
#include "pipeline/status.h"

namespace zsnav::stages {

// Reads and checks scenes/<name>.h5; `fingerprint` receives its fingerprint.
pipeline::StatusOr<data::Scene> LoadSceneArtifact(const std::string& dir, const std::string& name,
                                                  std::string* fingerprint);
// Per-pixel factor from planar depth to distance along the pixel's ray.
std::vector<float> RayFactors(const data::WorldConfig& cfg);
// Appends one frame's per-instance pixel counts and nearest distances.
void AccumulateInstanceStats(const data::Frame& fr, const std::vector<float>& ray_factor, data::FrameStats* st);
// This thread's renderer for the world's camera settings (created once).
data::Renderer* ThreadRenderer(const data::WorldConfig& cfg, pipeline::Status* status);

}  // namespace zsnav::stages
