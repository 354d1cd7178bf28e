// Scene geometry: boxes, cylinders, spheres and composites built from the
// appearance recipe (legs and top for tables, base, back and arms for seats,
// an open top for receptacles, a dark front panel for screens).
#include <cmath>

#include "data/render/renderer.h"

namespace zsnav::data {

namespace {

struct V3 {
  float x, y, z;
};

class MeshBuilder {
 public:
  explicit MeshBuilder(std::vector<float>* out) : out_(out) {}

  // Current material and instance.
  void SetMaterial(const Appearance& a, float id, float ox, float oy, float oz) {
    look_ = a;
    id_ = id;
    origin_ = {ox, oy, oz};
  }

  void Vertex(V3 p, V3 n) {
    const float v[kVertexFloats] = {p.x,
                                    p.y,
                                    p.z,
                                    n.x,
                                    n.y,
                                    n.z,
                                    p.x - origin_.x,
                                    p.y - origin_.y,
                                    p.z - origin_.z,
                                    look_.color_a[0],
                                    look_.color_a[1],
                                    look_.color_a[2],
                                    look_.color_b[0],
                                    look_.color_b[1],
                                    look_.color_b[2],
                                    static_cast<float>(look_.pattern),
                                    look_.pattern_scale,
                                    look_.shininess,
                                    look_.emissive,
                                    id_};
    out_->insert(out_->end(), v, v + kVertexFloats);
  }
  void Quad(V3 a, V3 b, V3 c, V3 d, V3 n) {
    Vertex(a, n), Vertex(b, n), Vertex(c, n);
    Vertex(a, n), Vertex(c, n), Vertex(d, n);
  }

  // Axis-aligned box; `skip_top` leaves it open; `screen_face` (0..3 as
  // Instance::facing, -1 none) gets a dark glossy panel.
  void Box(float x0, float y0, float z0, float x1, float y1, float z1, bool skip_top = false, int screen_face = -1) {
    const V3 p000{x0, y0, z0}, p100{x1, y0, z0}, p010{x0, y1, z0}, p110{x1, y1, z0};
    const V3 p001{x0, y0, z1}, p101{x1, y0, z1}, p011{x0, y1, z1}, p111{x1, y1, z1};
    Quad(p000, p100, p101, p001, {0, -1, 0});
    if (!skip_top) Quad(p010, p011, p111, p110, {0, 1, 0});
    Face(p001, p101, p111, p011, {0, 0, 1}, screen_face == 0);
    Face(p100, p101, p111, p110, {1, 0, 0}, screen_face == 1);
    Face(p000, p100, p110, p010, {0, 0, -1}, screen_face == 2);
    Face(p000, p001, p011, p010, {-1, 0, 0}, screen_face == 3);
  }

  void Cylinder(float cx, float cz, float rx, float rz, float y0, float y1, bool skip_top, int segs = 12) {
    for (int i = 0; i < segs; ++i) {
      float a0 = 6.2831853f * i / segs, a1 = 6.2831853f * (i + 1) / segs;
      V3 n0{std::sin(a0), 0, std::cos(a0)}, n1{std::sin(a1), 0, std::cos(a1)};
      V3 b0{cx + rx * n0.x, y0, cz + rz * n0.z}, b1{cx + rx * n1.x, y0, cz + rz * n1.z};
      V3 t0{b0.x, y1, b0.z}, t1{b1.x, y1, b1.z};
      Vertex(b0, n0), Vertex(b1, n1), Vertex(t1, n1);
      Vertex(b0, n0), Vertex(t1, n1), Vertex(t0, n0);
      if (!skip_top) Vertex({cx, y1, cz}, {0, 1, 0}), Vertex(t0, {0, 1, 0}), Vertex(t1, {0, 1, 0});
      Vertex({cx, y0, cz}, {0, -1, 0}), Vertex(b1, {0, -1, 0}), Vertex(b0, {0, -1, 0});
    }
  }

  void Sphere(float cx, float cy, float cz, float rx, float ry, float rz, int segs = 10, int rings = 6) {
    auto P = [&](int i, int j, V3* n) {
      float th = 3.14159265f * j / rings, ph = 6.2831853f * i / segs;
      *n = {std::sin(th) * std::sin(ph), std::cos(th), std::sin(th) * std::cos(ph)};
      return V3{cx + rx * n->x, cy + ry * n->y, cz + rz * n->z};
    };
    for (int j = 0; j < rings; ++j)
      for (int i = 0; i < segs; ++i) {
        V3 na, nb, nc, nd;
        V3 a = P(i, j, &na), b = P(i + 1, j, &nb), c = P(i + 1, j + 1, &nc), d = P(i, j + 1, &nd);
        Vertex(a, na), Vertex(b, nb), Vertex(c, nc);
        Vertex(a, na), Vertex(c, nc), Vertex(d, nd);
      }
  }

 private:
  void Face(V3 a, V3 b, V3 c, V3 d, V3 n, bool screen) {
    if (!screen) return Quad(a, b, c, d, n);
    Appearance keep = look_;
    look_.color_a = {0.04f, 0.05f, 0.07f};
    look_.color_b = {0.08f, 0.10f, 0.14f};
    look_.pattern = Pattern::kSolid;
    look_.shininess = 0.9f;
    Quad(a, b, c, d, n);
    look_ = keep;
  }

  std::vector<float>* out_;
  Appearance look_;
  float id_ = 0;
  V3 origin_{0, 0, 0};
};

void AddInstance(MeshBuilder* mb, const Instance& in) {
  const float x0 = in.cx - in.ex / 2, x1 = in.cx + in.ex / 2, z0 = in.cz - in.ez / 2, z1 = in.cz + in.ez / 2;
  // Floor objects start 1 mm up so their bottoms do not z-fight the floor.
  const float y0 = in.y > 0 ? in.y : 0.001f, y1 = in.y + in.ey;
  mb->SetMaterial(in.look, static_cast<float>(in.id), in.cx, in.y, in.cz);
  const Appearance& a = in.look;
  // The back of an object is opposite its front (facing).
  auto back_box = [&](float frac, float top) {
    switch (in.facing) {
      case 0:
        mb->Box(x0, y0, z0, x1, top, z0 + frac * in.ez);
        break;
      case 2:
        mb->Box(x0, y0, z1 - frac * in.ez, x1, top, z1);
        break;
      case 1:
        mb->Box(x0, y0, z0, x0 + frac * in.ex, top, z1);
        break;
      default:
        mb->Box(x1 - frac * in.ex, y0, z0, x1, top, z1);
        break;
    }
  };
  switch (a.shape) {
    case Shape::kBox:
      mb->Box(x0, y0, z0, x1, y1, z1, false, a.screen ? in.facing : -1);
      break;
    case Shape::kFlatPanel:
      mb->Box(x0, y0, z0, x1, y1, z1, false, a.screen ? in.facing : -1);
      break;
    case Shape::kOpenBox:
      mb->Box(x0, y0, z0, x1, y1, z1, /*skip_top=*/true);
      break;
    case Shape::kCylinder:
      mb->Cylinder(in.cx, in.cz, in.ex / 2, in.ez / 2, y0, y1, false);
      break;
    case Shape::kOpenCylinder:
      mb->Cylinder(in.cx, in.cz, in.ex / 2, in.ez / 2, y0, y1, true);
      break;
    case Shape::kSphere:
      mb->Sphere(in.cx, (y0 + y1) / 2, in.cz, in.ex / 2, in.ey / 2, in.ez / 2);
      break;
    case Shape::kTable: {
      // A chair (a seat with legs): legs to half height, seat, back rest.
      bool chair = in.ey > 0.8f && std::max(in.ex, in.ez) < 0.6f;
      float top = chair ? y0 + 0.5f * in.ey : y1;
      float leg = std::min(0.05f, 0.15f * std::min(in.ex, in.ez));
      mb->Box(x0, top - 0.04f, z0, x1, top, z1);
      mb->Box(x0, y0, z0, x0 + leg, top - 0.04f, z0 + leg);
      mb->Box(x1 - leg, y0, z0, x1, top - 0.04f, z0 + leg);
      mb->Box(x0, y0, z1 - leg, x0 + leg, top - 0.04f, z1);
      mb->Box(x1 - leg, y0, z1 - leg, x1, top - 0.04f, z1);
      if (chair) back_box(0.12f, y1);
      break;
    }
    case Shape::kSeat: {
      float seat = y0 + 0.5f * in.ey;
      mb->Box(x0, y0, z0, x1, seat, z1);
      back_box(0.3f, y1);
      // Arms along the two sides perpendicular to the back.
      float arm_top = y0 + 0.7f * in.ey;
      if (in.facing == 0 || in.facing == 2) {
        mb->Box(x0, seat, z0, x0 + 0.12f * in.ex, arm_top, z1);
        mb->Box(x1 - 0.12f * in.ex, seat, z0, x1, arm_top, z1);
      } else {
        mb->Box(x0, seat, z0, x1, arm_top, z0 + 0.12f * in.ez);
        mb->Box(x0, seat, z1 - 0.12f * in.ez, x1, arm_top, z1);
      }
      break;
    }
  }
}

}  // namespace

std::vector<float> BuildSceneMesh(const Scene& s, const Catalog& cat) {
  std::vector<float> v;
  MeshBuilder mb(&v);
  pipeline::Rng rng(pipeline::SplitSeed(pipeline::Fnv1a(s.name), "structure", 0));
  // Floors by room type: tiles in kitchens and bathrooms, wood in living
  // rooms, carpet in bedrooms. Walls painted, one colour per room.
  int floor_cls = cat.FindClass("Floor"), wall_cls = cat.FindClass("Wall"), door_cls = cat.FindClass("Door");
  for (const auto& r : s.rooms) {
    Appearance f = DeriveAppearance(cat, cat.cls(floor_cls), &rng);
    const std::string& rt = cat.room_types()[static_cast<size_t>(r.type)];
    if (rt == "kitchen" || rt == "bathroom") {
      f.color_a = {0.80f, 0.80f, 0.78f}, f.color_b = {0.55f, 0.56f, 0.58f}, f.pattern = Pattern::kWeave;
      f.pattern_scale = 2.0f, f.shininess = 0.5f;
    } else if (rt == "bedroom") {
      f.color_a = {0.55f, 0.47f, 0.42f}, f.color_b = {0.50f, 0.43f, 0.38f}, f.pattern = Pattern::kSpeckle;
      f.shininess = 0.0f;
    }
    mb.SetMaterial(f, 0, r.rect.x0, 0, r.rect.z0);
    mb.Quad({r.rect.x0, 0, r.rect.z0}, {r.rect.x1, 0, r.rect.z0}, {r.rect.x1, 0, r.rect.z1}, {r.rect.x0, 0, r.rect.z1},
            {0, 1, 0});
    Appearance c;
    c.color_a = c.color_b = {0.95f, 0.95f, 0.93f};
    mb.SetMaterial(c, 0, 0, 0, 0);
    mb.Quad({r.rect.x0, s.ceiling, r.rect.z0}, {r.rect.x1, s.ceiling, r.rect.z0}, {r.rect.x1, s.ceiling, r.rect.z1},
            {r.rect.x0, s.ceiling, r.rect.z1}, {0, -1, 0});
  }
  Appearance wall = DeriveAppearance(cat, cat.cls(wall_cls), &rng);
  wall.color_a = {0.86f, 0.83f, 0.76f};
  wall.color_b = {0.80f, 0.78f, 0.72f};
  wall.pattern = Pattern::kSolid;
  for (auto& c : wall.color_a) c += static_cast<float>(rng.Uniform(-0.06, 0.06));
  Appearance door = DeriveAppearance(cat, cat.cls(door_cls), &rng);
  for (const auto& w : s.walls) {
    mb.SetMaterial(w.kind == 1 ? door : wall, 0, w.rect.x0, w.y0, w.rect.z0);
    mb.Box(w.rect.x0, w.y0, w.rect.z0, w.rect.x1, w.y1, w.rect.z1);
  }
  for (const auto& in : s.instances) AddInstance(&mb, in);
  return v;
}

}  // namespace zsnav::data
