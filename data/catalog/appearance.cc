#include "data/catalog/appearance.h"

#include <algorithm>
#include <cmath>

namespace zsnav::data {

namespace {

struct Material {
  const char* name;
  float rgb[3];
  float jitter;    // per-instance colour jitter
  float hue_free;  // 1: hue drawn per instance (plastic, fabric)
  Pattern pattern;
  float shininess;
};

// Colour families of the material attributes.
const Material kMaterials[] = {
    {"metal", {0.62f, 0.63f, 0.66f}, 0.06f, 0, Pattern::kBrushed, 0.85f},
    {"wood", {0.52f, 0.33f, 0.17f}, 0.08f, 0, Pattern::kGrain, 0.2f},
    {"plastic", {0.70f, 0.30f, 0.25f}, 0.05f, 1, Pattern::kSolid, 0.5f},
    {"glass", {0.70f, 0.85f, 0.92f}, 0.04f, 0, Pattern::kSolid, 0.95f},
    {"ceramic", {0.93f, 0.93f, 0.89f}, 0.03f, 0, Pattern::kSolid, 0.7f},
    {"fabric", {0.45f, 0.50f, 0.62f}, 0.06f, 1, Pattern::kWeave, 0.05f},
    {"paper", {0.90f, 0.87f, 0.78f}, 0.04f, 0, Pattern::kLines, 0.1f},
    {"rubber", {0.20f, 0.18f, 0.17f}, 0.04f, 0, Pattern::kSolid, 0.25f},
    {"leather", {0.36f, 0.21f, 0.12f}, 0.05f, 0, Pattern::kSpeckle, 0.35f},
    {"stone", {0.58f, 0.58f, 0.55f}, 0.06f, 0, Pattern::kSpeckle, 0.3f},
    {"organic", {0.72f, 0.36f, 0.14f}, 0.10f, 0, Pattern::kSpeckle, 0.3f},
};

std::array<float, 3> HsvToRgb(float h, float s, float v) {
  float c = v * s, hp = std::fmod(h * 6.f, 6.f), x = c * (1 - std::fabs(std::fmod(hp, 2.f) - 1));
  float r = 0, g = 0, b = 0;
  if (hp < 1)
    r = c, g = x;
  else if (hp < 2)
    r = x, g = c;
  else if (hp < 3)
    g = c, b = x;
  else if (hp < 4)
    g = x, b = c;
  else if (hp < 5)
    r = x, b = c;
  else
    r = c, b = x;
  float m = v - c;
  return {r + m, g + m, b + m};
}

std::array<float, 3> MaterialColor(const Material& m, pipeline::Rng* rng) {
  std::array<float, 3> c;
  if (m.hue_free > 0) {
    // Hue free, but saturation and value are the material's signature.
    float sat = m.name[0] == 'p' ? 0.65f : 0.35f, val = m.name[0] == 'p' ? 0.75f : 0.55f;
    c = HsvToRgb(static_cast<float>(rng->Uniform()), sat, val);
  } else {
    for (int k = 0; k < 3; ++k) c[k] = m.rgb[k];
  }
  float shade = static_cast<float>(rng->Uniform(-m.jitter, m.jitter));
  for (int k = 0; k < 3; ++k)
    c[k] = std::clamp(c[k] + shade + static_cast<float>(rng->Uniform(-0.3, 0.3)) * m.jitter, 0.f, 1.f);
  return c;
}

}  // namespace

Appearance DeriveAppearance(const Catalog& cat, const ClassDef& c, pipeline::Rng* rng) {
  Appearance a;
  auto has = [&](const char* attr) { return c.Has(cat.FindAttribute(attr)); };
  // Materials in the catalog's order; the first is primary.
  std::vector<const Material*> mats;
  for (const auto& m : kMaterials)
    if (has(m.name)) mats.push_back(&m);
  static const Material kDefault = {"none", {0.6f, 0.6f, 0.6f}, 0.05f, 0, Pattern::kSolid, 0.2f};
  if (mats.empty()) mats.push_back(&kDefault);
  const Material& p = *mats[0];
  const Material& s = mats.size() > 1 ? *mats[1] : *mats[0];
  a.color_a = MaterialColor(p, rng);
  a.color_b = MaterialColor(s, rng);
  if (mats.size() == 1)  // a single material: its pattern uses a darker shade
    for (auto& v : a.color_b) v *= 0.7f;
  a.pattern = p.pattern;
  a.shininess = 0.5f * (p.shininess + s.shininess);
  a.pattern_scale = static_cast<float>(rng->Uniform(8.0, 14.0));
  if (has("light_source")) a.emissive = 0.6f;
  a.screen = has("screen");
  // Geometry from shape and affordance attributes.
  if (has("seat") && has("has_legs"))
    a.shape = Shape::kTable;  // chair: legs + seat (+ back in mesh)
  else if (has("seat"))
    a.shape = Shape::kSeat;
  else if (has("has_legs"))
    a.shape = Shape::kTable;
  else if (has("open_top") && (has("round") || has("cylindrical")))
    a.shape = Shape::kOpenCylinder;
  else if (has("open_top"))
    a.shape = Shape::kOpenBox;
  else if (has("screen") || (has("flat") && has("wall_mounted")))
    a.shape = Shape::kFlatPanel;
  else if (has("round") && !has("flat"))
    a.shape = Shape::kSphere;
  else if (has("cylindrical") || (has("round") && has("flat")))
    a.shape = Shape::kCylinder;
  else
    a.shape = Shape::kBox;
  for (int k = 0; k < 3; ++k) a.scale[k] = static_cast<float>(rng->Uniform(0.9, 1.1));
  if (a.shape == Shape::kSphere || a.shape == Shape::kCylinder || a.shape == Shape::kOpenCylinder)
    a.scale[1] = a.scale[0];  // keep round things round in plan
  return a;
}

void PackAppearance(const Appearance& a, float* o) {
  for (int k = 0; k < 3; ++k) o[k] = a.color_a[k], o[3 + k] = a.color_b[k];
  o[6] = static_cast<float>(a.pattern);
  o[7] = a.pattern_scale;
  o[8] = a.shininess;
  o[9] = a.emissive;
  o[10] = static_cast<float>(a.shape);
  o[11] = a.screen ? 1.f : 0.f;
  for (int k = 0; k < 3; ++k) o[12 + k] = a.scale[k];
}

Appearance UnpackAppearance(const float* o) {
  Appearance a;
  for (int k = 0; k < 3; ++k) a.color_a[k] = o[k], a.color_b[k] = o[3 + k];
  a.pattern = static_cast<Pattern>(static_cast<int>(o[6]));
  a.pattern_scale = o[7];
  a.shininess = o[8];
  a.emissive = o[9];
  a.shape = static_cast<Shape>(static_cast<int>(o[10]));
  a.screen = o[11] > 0.5f;
  for (int k = 0; k < 3; ++k) a.scale[k] = o[12 + k];
  return a;
}

}  // namespace zsnav::data
