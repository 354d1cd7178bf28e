// Appearance recipes: how an instance looks, composed only from its class's
// attributes (so an unseen class's look follows from its attribute vector,
// which is what makes zero-shot navigation possible in our world):
//   materials -> colour families, procedural texture pattern, shininess;
//   size      -> scale (the class dims, jittered per instance);
//   shape and affordance attributes -> geometry (legs, open top, a dark
//   screen panel, a seat back, a lamp's glow).
// Per-instance variation comes from the instance's own seed.
#pragma once

#include <array>

#include "data/catalog/catalog.h"
#include "pipeline/rng.h"

namespace zsnav::data {

enum class Shape : int { kBox = 0, kCylinder, kSphere, kOpenBox, kOpenCylinder, kTable, kSeat, kFlatPanel };
enum class Pattern : int { kSolid = 0, kBrushed, kGrain, kWeave, kLines, kSpeckle };

struct Appearance {
  std::array<float, 3> color_a{};  // primary material colour, linear RGB in [0,1]
  std::array<float, 3> color_b{};  // secondary colour (pattern, parts)
  Pattern pattern = Pattern::kSolid;
  float pattern_scale = 10.f;  // pattern cycles per metre
  float shininess = 0.f;       // 0 matte .. 1 mirror-like highlight
  float emissive = 0.f;        // light sources glow
  Shape shape = Shape::kBox;
  bool screen = false;         // a dark panel on the front face
  float scale[3] = {1, 1, 1};  // instance dims = class dims * scale
};

// Deterministic given the rng state.
Appearance DeriveAppearance(const Catalog& catalog, const ClassDef& c, pipeline::Rng* rng);

// Number of floats in Pack() and their meaning (HDF5 schema of scenes).
constexpr int kAppearanceFloats = 15;
void PackAppearance(const Appearance& a, float* out);
Appearance UnpackAppearance(const float* in);

}  // namespace zsnav::data
