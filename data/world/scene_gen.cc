// Procedural scene generation: rooms and walls, furniture against walls or
// free-standing, objects on surfaces, then a Ceres refinement of positions
// (non-overlap, inside the room, against the wall, near co-occurring
// partners) that is kept only when it leaves the layout valid.
#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>
#include <set>

#include "data/world/scene.h"
#include "pipeline/check.h"

namespace zsnav::data {

using pipeline::Rng;

namespace {

constexpr float kWallHalf = 0.05f;  // walls are 0.1 m thick, centred on the room edge
constexpr float kDoorWidth = 1.0f;
// Objects rest 2 mm above surfaces and off walls: coplanar faces would
// z-fight, and their pixels would depend on rounding.
constexpr float kRestGap = 0.002f;

float Snap(double v, double step) { return static_cast<float>(std::round(v / step) * step); }

template <typename T>
T Relu(T v) {
  return v < T(0) ? T(0) : v;
}

// Penetration of two footprints: relu(ox) * relu(oz).
struct OverlapCost {
  double hx, hz, w;  // half-sum of extents (+margin), weight
  template <typename T>
  bool operator()(const T* a, const T* b, T* r) const {
    T ox = T(hx) - ceres::abs(a[0] - b[0]);
    T oz = T(hz) - ceres::abs(a[1] - b[1]);
    r[0] = T(w) * Relu(ox) * Relu(oz) * T(10.0);
    return true;
  }
};
// The footprint inside [lo, hi] per axis.
struct BoundsCost {
  double x0, z0, x1, z1, w;
  template <typename T>
  bool operator()(const T* a, T* r) const {
    r[0] = T(w) * Relu(T(x0) - a[0]);
    r[1] = T(w) * Relu(a[0] - T(x1));
    r[2] = T(w) * Relu(T(z0) - a[1]);
    r[3] = T(w) * Relu(a[1] - T(z1));
    return true;
  }
};
// Within `d0` of a partner (co-occurrence: a Chair at a table, a CellPhone
// by a Laptop, a Knife by the Bread).
struct NearCost {
  double d0, w;
  template <typename T>
  bool operator()(const T* a, const T* b, T* r) const {
    T dx = a[0] - b[0], dz = a[1] - b[1];
    r[0] = T(w) * Relu(ceres::sqrt(dx * dx + dz * dz + T(1e-9)) - T(d0));
    return true;
  }
};
// Back flush against the wall: one coordinate held at its value.
struct AxisCost {
  int axis;
  double target, w;
  template <typename T>
  bool operator()(const T* a, T* r) const {
    r[0] = T(w) * (a[axis] - T(target));
    return true;
  }
};
struct AnchorCost {
  double x, z, w;
  template <typename T>
  bool operator()(const T* a, T* r) const {
    r[0] = T(w) * (a[0] - T(x));
    r[1] = T(w) * (a[1] - T(z));
    return true;
  }
};

struct Support {
  int instance = 0;  // 0: the floor of `room`
  int room = 0;
  Box2 area;  // where centres of footprints may go (extent-adjusted later)
  float y = 0;
  std::string kind;  // surface kind ("floor" for the floor)
};

class Generator {
 public:
  Generator(const WorldConfig& cfg, const Catalog& cat, const SceneSpec& spec)
      : cfg_(cfg), cat_(cat), spec_(spec), rng_(spec.seed) {
    if (spec.split == 0)
      for (int c : cat.Targets(cfg.family, TargetKind::kUnseen)) excluded_.insert(c);
  }

  Scene Run(SceneGenStats* stats) {
    s_.name = spec_.name;
    s_.family = cfg_.family;
    s_.split = spec_.split;
    if (cfg_.family == "thor")
      LayoutSingleRoom();
    else
      LayoutApartment();
    BuildWalls();
    for (size_t r = 0; r < s_.rooms.size(); ++r) FurnishRoom(static_cast<int>(r));
    for (size_t r = 0; r < s_.rooms.size(); ++r) EnsureTargetKinds(static_cast<int>(r));
    if (stats) *stats = stats_;
    return std::move(s_);
  }

 private:
  float RandSide() { return Snap(rng_.Uniform(cfg_.room_min, cfg_.room_max), cfg_.grid * 2); }

  void LayoutSingleRoom() {
    float w = RandSide(), d = RandSide();
    s_.rooms.push_back({spec_.room_type, {-w / 2, -d / 2, w / 2, d / 2}});
    s_.large = cat_.room_types()[static_cast<size_t>(spec_.room_type)] == "living";
  }

  void LayoutApartment() {
    int n = cfg_.rooms_min + static_cast<int>(rng_.Below(static_cast<uint64_t>(cfg_.rooms_max - cfg_.rooms_min + 1)));
    std::vector<int> types;
    types.push_back(cat_.FindRoomType("living"));
    const char* others[] = {"kitchen", "bedroom", "living", "bedroom"};
    for (int i = 1; i < n; ++i) types.push_back(cat_.FindRoomType(others[(rng_.Below(4) + i) % 4]));
    if (n <= 3) {  // a row of rooms sharing walls
      float d = RandSide(), x = 0;
      for (int i = 0; i < n; ++i) {
        float w = RandSide();
        s_.rooms.push_back({types[static_cast<size_t>(i)], {x, 0, x + w, d}});
        if (i > 0) AddDoor(i - 1, i, /*vertical=*/true);
        x += w;
      }
    } else {  // 2x2
      float w0 = RandSide(), w1 = RandSide(), d0 = RandSide(), d1 = RandSide();
      s_.rooms.push_back({types[0], {0, 0, w0, d0}});
      s_.rooms.push_back({types[1], {w0, 0, w0 + w1, d0}});
      s_.rooms.push_back({types[2], {0, d0, w0, d0 + d1}});
      s_.rooms.push_back({types[3], {w0, d0, w0 + w1, d0 + d1}});
      // Rooms 0|1 and 2|3 may differ in depth; a shared wall exists anyway
      // along x = w0 over the overlap, and along z = d0.
      AddDoor(0, 1, true);
      AddDoor(0, 2, false);
      AddDoor(1, 3, false);
    }
    s_.large = true;
  }

  // A door between rooms a and b on their shared wall (vertical: x = const).
  void AddDoor(int a, int b, bool vertical) {
    const Box2& ra = s_.rooms[static_cast<size_t>(a)].rect;
    const Box2& rb = s_.rooms[static_cast<size_t>(b)].rect;
    float lo = vertical ? std::max(ra.z0, rb.z0) : std::max(ra.x0, rb.x0);
    float hi = vertical ? std::min(ra.z1, rb.z1) : std::min(ra.x1, rb.x1);
    float c = Snap(rng_.Uniform(lo + 0.3 + kDoorWidth / 2, hi - 0.3 - kDoorWidth / 2), cfg_.grid);
    float line = vertical ? ra.x1 : ra.z1;
    doors_.push_back({vertical, line, c - kDoorWidth / 2, c + kDoorWidth / 2, lo, hi});
  }

  struct Door {
    bool vertical;
    float line, g0, g1, lo, hi;  // gap [g0, g1] along the wall of span [lo, hi]
  };

  void AddWallBox(Box2 r, float y0, float y1, int kind) { s_.walls.push_back({r, y0, y1, kind}); }

  void BuildWalls() {
    Box2 b = s_.rooms[0].rect;
    for (const auto& r : s_.rooms) {
      b.x0 = std::min(b.x0, r.rect.x0), b.z0 = std::min(b.z0, r.rect.z0);
      b.x1 = std::max(b.x1, r.rect.x1), b.z1 = std::max(b.z1, r.rect.z1);
    }
    s_.bounds = b;
    const float t = kWallHalf, H = s_.ceiling;
    // Outer walls of each room (shared ones are emitted per door below).
    for (size_t i = 0; i < s_.rooms.size(); ++i) {
      const Box2& r = s_.rooms[i].rect;
      struct Edge {
        bool vertical;
        float line, lo, hi;
      } edges[4] = {
          {false, r.z0, r.x0, r.x1}, {false, r.z1, r.x0, r.x1}, {true, r.x0, r.z0, r.z1}, {true, r.x1, r.z0, r.z1}};
      for (const auto& e : edges) {
        // Split the edge at any door gap lying on it.
        std::vector<std::pair<float, float>> gaps;
        for (const auto& d : doors_)
          if (d.vertical == e.vertical && std::fabs(d.line - e.line) < 1e-4f && d.g0 >= e.lo - 1e-4f &&
              d.g1 <= e.hi + 1e-4f)
            gaps.push_back({d.g0, d.g1});
        std::sort(gaps.begin(), gaps.end());
        float cur = e.lo;
        auto emit = [&](float a0, float a1, float y0, float y1, int kind) {
          if (a1 - a0 < 1e-3f) return;
          if (e.vertical)
            AddWallBox({e.line - t, a0 - t, e.line + t, a1 + t}, y0, y1, kind);
          else
            AddWallBox({a0 - t, e.line - t, a1 + t, e.line + t}, y0, y1, kind);
        };
        for (const auto& g : gaps) {
          emit(cur, g.first, 0, H, 0);
          emit(g.first, g.first + 0.06f, 0, 2.1f, 1);  // door frame posts and lintel
          emit(g.second - 0.06f, g.second, 0, 2.1f, 1);
          emit(g.first, g.second, 2.1f, H, 1);
          cur = g.second;
        }
        emit(cur, e.hi, 0, H, 0);
      }
    }
  }

  // Inner free area of a room (inside the wall faces).
  Box2 Inner(int room) const {
    Box2 r = s_.rooms[static_cast<size_t>(room)].rect;
    return {r.x0 + kWallHalf, r.z0 + kWallHalf, r.x1 - kWallHalf, r.z1 - kWallHalf};
  }

  bool NearDoor(const Box2& fp) const {
    for (const auto& d : doors_) {
      Box2 keep = d.vertical ? Box2{d.line - 0.8f, d.g0 - 0.1f, d.line + 0.8f, d.g1 + 0.1f}
                             : Box2{d.g0 - 0.1f, d.line - 0.8f, d.g1 + 0.1f, d.line + 0.8f};
      if (fp.Overlaps(keep)) return true;
    }
    return false;
  }

  Instance MakeInstance(int class_id, int room) {
    const ClassDef& c = cat_.cls(class_id);
    Instance in;
    in.class_id = class_id;
    in.room = room;
    Rng look_rng(pipeline::SplitSeed(spec_.seed, "look", s_.instances.size() + 1));
    in.look = DeriveAppearance(cat_, c, &look_rng);
    return in;
  }

  static void SetExtents(Instance* in, const ClassDef& c) {
    float w = c.dims[0] * in->look.scale[0], d = c.dims[1] * in->look.scale[1], h = c.dims[2] * in->look.scale[2];
    bool swap = in->facing == 1 || in->facing == 3;
    in->ex = swap ? d : w;
    in->ez = swap ? w : d;
    in->ey = h;
  }

  // Footprints on the same support (floor of a room, or a parent).
  std::vector<int> SameSupport(int parent, int room) const {
    std::vector<int> out;
    for (const auto& o : s_.instances)
      if (o.parent == parent && (parent != 0 || o.room == room) &&
          cat_.cls(o.class_id).placement != Placement::kWallMount)
        out.push_back(o.id);
    return out;
  }

  bool Fits(const Instance& in, const Box2& area, const std::vector<int>& others, float margin) const {
    Box2 fp = in.footprint();
    if (fp.x0 < area.x0 - 1e-4f || fp.x1 > area.x1 + 1e-4f || fp.z0 < area.z0 - 1e-4f || fp.z1 > area.z1 + 1e-4f)
      return false;
    for (int id : others)
      if (fp.Overlaps(s_.instances[static_cast<size_t>(id - 1)].footprint(), margin)) return false;
    return true;
  }

  bool PlaceOnFloor(int class_id, int room) {
    const ClassDef& c = cat_.cls(class_id);
    Box2 inner = Inner(room);
    std::vector<int> others = SameSupport(0, room);
    for (int attempt = 0; attempt < 40; ++attempt) {
      Instance in = MakeInstance(class_id, room);
      if (c.placement == Placement::kWall) {
        int side = static_cast<int>(rng_.Below(4));
        in.facing = side;  // 0: against z0 facing +z, 1: x0 -> +x, 2: z1 -> -z, 3: x1 -> -x
        SetExtents(&in, c);
        if (side == 0 || side == 2) {
          in.cx = static_cast<float>(rng_.Uniform(inner.x0 + in.ex / 2, inner.x1 - in.ex / 2));
          in.cz = side == 0 ? inner.z0 + in.ez / 2 + 0.01f : inner.z1 - in.ez / 2 - 0.01f;
        } else {
          in.cz = static_cast<float>(rng_.Uniform(inner.z0 + in.ez / 2, inner.z1 - in.ez / 2));
          in.cx = side == 1 ? inner.x0 + in.ex / 2 + 0.01f : inner.x1 - in.ex / 2 - 0.01f;
        }
      } else {
        in.facing = static_cast<int>(rng_.Below(4));
        SetExtents(&in, c);
        in.cx = static_cast<float>(rng_.Uniform(inner.x0 + in.ex / 2 + 0.3, inner.x1 - in.ex / 2 - 0.3));
        in.cz = static_cast<float>(rng_.Uniform(inner.z0 + in.ez / 2 + 0.3, inner.z1 - in.ez / 2 - 0.3));
      }
      if (!std::isfinite(in.cx) || !std::isfinite(in.cz)) continue;
      if (NearDoor(in.footprint()) || !Fits(in, inner, others, 0.05f)) continue;
      in.y = 0;
      in.parent = 0;
      in.id = static_cast<int>(s_.instances.size()) + 1;
      s_.instances.push_back(in);
      ++stats_.placed;
      return true;
    }
    return false;
  }

  bool PlaceOnWall(int class_id, int room) {
    const ClassDef& c = cat_.cls(class_id);
    Box2 inner = Inner(room);
    for (int attempt = 0; attempt < 40; ++attempt) {
      Instance in = MakeInstance(class_id, room);
      int side = static_cast<int>(rng_.Below(4));
      in.facing = side;
      SetExtents(&in, c);
      if (side == 0 || side == 2) {
        in.cx = static_cast<float>(rng_.Uniform(inner.x0 + 0.2, inner.x1 - 0.2));
        in.cz = side == 0 ? inner.z0 + in.ez / 2 + kRestGap : inner.z1 - in.ez / 2 - kRestGap;
      } else {
        in.cz = static_cast<float>(rng_.Uniform(inner.z0 + 0.2, inner.z1 - 0.2));
        in.cx = side == 1 ? inner.x0 + in.ex / 2 + kRestGap : inner.x1 - in.ex / 2 - kRestGap;
      }
      in.y = 1.15f;
      Box2 fp = in.footprint();
      if (NearDoor(fp)) continue;
      bool hidden = false;  // not behind tall furniture
      for (const auto& o : s_.instances)
        if (o.room == room && o.parent == 0 && o.y + o.ey > 1.0f && fp.Overlaps(o.footprint(), 0.05f)) hidden = true;
      if (hidden) continue;
      in.id = static_cast<int>(s_.instances.size()) + 1;
      s_.instances.push_back(in);
      ++stats_.placed;
      return true;
    }
    return false;
  }

  // The top surfaces objects may rest on.
  std::vector<Support> Surfaces(int room) const {
    std::vector<Support> out;
    for (const auto& o : s_.instances) {
      const ClassDef& c = cat_.cls(o.class_id);
      if (o.room != room || c.surface.empty() || o.parent != 0) continue;
      Support sp;
      sp.instance = o.id;
      sp.room = room;
      sp.kind = c.surface;
      Box2 fp = o.footprint();
      float inset = 0.03f;
      sp.area = {fp.x0 + inset, fp.z0 + inset, fp.x1 - inset, fp.z1 - inset};
      sp.y = o.y + o.ey;
      if (o.look.shape == Shape::kSeat) {  // the seat, in front of the back rest
        sp.y = o.y + 0.5f * o.ey;
        float back = 0.3f;
        switch (o.facing) {
          case 0:
            sp.area.z0 = fp.z0 + back * o.ez;
            break;
          case 2:
            sp.area.z1 = fp.z1 - back * o.ez;
            break;
          case 1:
            sp.area.x0 = fp.x0 + back * o.ex;
            break;
          default:
            sp.area.x1 = fp.x1 - back * o.ex;
            break;
        }
      }
      out.push_back(sp);
    }
    return out;
  }

  bool PlaceOnSurface(int class_id, int room) {
    const ClassDef& c = cat_.cls(class_id);
    std::vector<Support> cands;
    for (const auto& sp : Surfaces(room))
      if (std::find(c.parents.begin(), c.parents.end(), sp.kind) != c.parents.end()) cands.push_back(sp);
    if (cands.empty()) return false;
    for (int attempt = 0; attempt < 30; ++attempt) {
      const Support& sp = cands[rng_.Below(cands.size())];
      const Instance& parent = s_.instances[static_cast<size_t>(sp.instance - 1)];
      Instance in = MakeInstance(class_id, room);
      in.facing = in.look.screen ? parent.facing : static_cast<int>(rng_.Below(4));
      SetExtents(&in, c);
      if (in.ex > sp.area.x1 - sp.area.x0 || in.ez > sp.area.z1 - sp.area.z0) continue;
      in.cx = static_cast<float>(rng_.Uniform(sp.area.x0 + in.ex / 2, sp.area.x1 - in.ex / 2));
      in.cz = static_cast<float>(rng_.Uniform(sp.area.z0 + in.ez / 2, sp.area.z1 - in.ez / 2));
      in.y = sp.y + kRestGap;  // resting on, not coplanar with, the surface
      in.parent = sp.instance;
      if (!Fits(in, sp.area, SameSupport(sp.instance, room), 0.02f)) continue;
      in.id = static_cast<int>(s_.instances.size()) + 1;
      s_.instances.push_back(in);
      ++stats_.placed;
      return true;
    }
    return false;
  }

  bool Place(int class_id, int room) {
    switch (cat_.cls(class_id).placement) {
      case Placement::kWall:
      case Placement::kFree:
        return PlaceOnFloor(class_id, room);
      case Placement::kWallMount:
        return PlaceOnWall(class_id, room);
      case Placement::kSurface:
        return PlaceOnSurface(class_id, room);
      default:
        return false;
    }
  }

  bool InRoom(const ClassDef& c, int room) const {
    const std::string& rt = cat_.room_types()[static_cast<size_t>(s_.rooms[static_cast<size_t>(room)].type)];
    return std::find(c.rooms.begin(), c.rooms.end(), rt) != c.rooms.end();
  }

  void FurnishRoom(int room) {
    const RoomRecipe& rec = cat_.recipe(s_.rooms[static_cast<size_t>(room)].type);
    for (const auto& item : rec.furniture) {
      if (excluded_.count(item.class_id)) continue;
      int n = item.min + static_cast<int>(rng_.Below(static_cast<uint64_t>(item.max - item.min + 1)));
      for (int k = 0; k < n; ++k)
        if (!Place(item.class_id, room)) ++stats_.dropped;
    }
    // Wall-mounted and surface objects of this room type.
    for (const auto& c : cat_.classes()) {
      if (excluded_.count(c.id) || !InRoom(c, room)) continue;
      if (c.placement != Placement::kSurface && c.placement != Placement::kWallMount) continue;
      double p = c.placement == Placement::kWallMount ? 0.9 : rec.object_probability;
      if (rng_.Bernoulli(p) && !Place(c.id, room)) ++stats_.dropped;
    }
    Refine(room);
  }

  // At least one target of each kind the split allows in every room, when
  // the room type has candidates for that kind.
  void EnsureTargetKinds(int room) {
    for (int k = 0; k < 3; ++k) {
      if (k == 2 && spec_.split == 0) continue;
      const auto& targets = cat_.Targets(cfg_.family, TargetKind(k));
      bool present = false;
      for (const auto& o : s_.instances)
        if (o.room == room && std::find(targets.begin(), targets.end(), o.class_id) != targets.end()) present = true;
      if (present) continue;
      std::vector<int> cands;
      for (int c : targets)
        if (InRoom(cat_.cls(c), room) && !excluded_.count(c)) cands.push_back(c);
      for (size_t i = cands.size(); i > 1; --i) std::swap(cands[i - 1], cands[rng_.Below(i)]);
      for (int c : cands)
        if (Place(c, room)) break;
    }
  }

  // Ceres refinement of one room's footprints, per support: soft
  // non-overlap, inside the support, against the wall, near the partner.
  void Refine(int room) {
    std::set<int> supports = {0};
    for (const auto& o : s_.instances)
      if (o.room == room && o.parent != 0) supports.insert(o.parent);
    for (int sup : supports) {
      std::vector<int> ids = SameSupport(sup, room);
      // Which items have a partner to be near?
      std::vector<std::pair<int, int>> near;
      for (int id : ids) {
        const Instance& a = s_.instances[static_cast<size_t>(id - 1)];
        float best = 1e9f;
        int partner = 0;
        for (int jd : ids) {
          if (jd == id) continue;
          const Instance& b = s_.instances[static_cast<size_t>(jd - 1)];
          const auto& nl = cat_.cls(a.class_id).near;
          if (std::find(nl.begin(), nl.end(), b.class_id) == nl.end()) continue;
          float d = std::hypot(a.cx - b.cx, a.cz - b.cz);
          if (d < best) best = d, partner = jd;
        }
        if (partner) near.push_back({id, partner});
      }
      if (near.empty()) continue;  // nothing to refine: sampling already valid
      Box2 area = sup == 0 ? Inner(room) : Box2{};
      if (sup != 0)
        for (const auto& sp : Surfaces(room))
          if (sp.instance == sup) area = sp.area;
      std::vector<std::array<double, 2>> pos(ids.size());
      ceres::Problem problem;
      for (size_t i = 0; i < ids.size(); ++i) {
        const Instance& a = s_.instances[static_cast<size_t>(ids[i] - 1)];
        pos[i] = {a.cx, a.cz};
        problem.AddParameterBlock(pos[i].data(), 2);
        problem.AddResidualBlock(new ceres::AutoDiffCostFunction<AnchorCost, 2, 2>(new AnchorCost{a.cx, a.cz, 0.05}),
                                 nullptr, pos[i].data());
        problem.AddResidualBlock(
            new ceres::AutoDiffCostFunction<BoundsCost, 4, 2>(
                new BoundsCost{area.x0 + a.ex / 2, area.z0 + a.ez / 2, area.x1 - a.ex / 2, area.z1 - a.ez / 2, 10}),
            nullptr, pos[i].data());
        if (sup == 0 && cat_.cls(a.class_id).placement == Placement::kWall) {
          int axis = (a.facing == 0 || a.facing == 2) ? 1 : 0;
          problem.AddResidualBlock(
              new ceres::AutoDiffCostFunction<AxisCost, 1, 2>(new AxisCost{axis, axis ? a.cz : a.cx, 10}), nullptr,
              pos[i].data());
        }
        for (size_t j = 0; j < i; ++j) {
          const Instance& b = s_.instances[static_cast<size_t>(ids[j] - 1)];
          problem.AddResidualBlock(new ceres::AutoDiffCostFunction<OverlapCost, 1, 2, 2>(
                                       new OverlapCost{(a.ex + b.ex) / 2 + 0.05, (a.ez + b.ez) / 2 + 0.05, 10}),
                                   nullptr, pos[i].data(), pos[j].data());
        }
      }
      auto index = [&](int id) { return static_cast<size_t>(std::find(ids.begin(), ids.end(), id) - ids.begin()); };
      for (auto [a, b] : near) {
        const Instance& ia = s_.instances[static_cast<size_t>(a - 1)];
        const Instance& ib = s_.instances[static_cast<size_t>(b - 1)];
        double d0 = 0.5 * (std::max(ia.ex, ia.ez) + std::max(ib.ex, ib.ez)) + 0.1;
        problem.AddResidualBlock(new ceres::AutoDiffCostFunction<NearCost, 1, 2, 2>(new NearCost{d0, 1.0}), nullptr,
                                 pos[index(a)].data(), pos[index(b)].data());
      }
      ceres::Solver::Options opt;
      opt.linear_solver_type = ceres::DENSE_QR;
      opt.max_num_iterations = 50;
      opt.num_threads = 1;
      opt.logging_type = ceres::SILENT;
      ceres::Solver::Summary summary;
      ceres::Solve(opt, &problem, &summary);
      stats_.ceres_iterations += static_cast<int>(summary.iterations.size());
      // Keep the refinement only if it is valid: inside, no overlap, no door.
      std::vector<Instance> backup;
      for (int id : ids) backup.push_back(s_.instances[static_cast<size_t>(id - 1)]);
      for (size_t i = 0; i < ids.size(); ++i) {
        Instance& a = s_.instances[static_cast<size_t>(ids[i] - 1)];
        a.cx = static_cast<float>(pos[i][0]);
        a.cz = static_cast<float>(pos[i][1]);
      }
      bool valid = true;
      for (size_t i = 0; i < ids.size() && valid; ++i) {
        const Instance& a = s_.instances[static_cast<size_t>(ids[i] - 1)];
        std::vector<int> rest;
        for (size_t j = 0; j < ids.size(); ++j)
          if (j != i) rest.push_back(ids[j]);
        valid = Fits(a, area, rest, 0.0f) && (sup != 0 || !NearDoor(a.footprint()));
      }
      if (!valid) {
        for (size_t i = 0; i < ids.size(); ++i) s_.instances[static_cast<size_t>(ids[i] - 1)] = backup[i];
        continue;
      }
      // Children ride along with a moved parent.
      for (size_t i = 0; i < ids.size(); ++i) {
        float dx = s_.instances[static_cast<size_t>(ids[i] - 1)].cx - backup[i].cx;
        float dz = s_.instances[static_cast<size_t>(ids[i] - 1)].cz - backup[i].cz;
        if (dx == 0 && dz == 0) continue;
        for (auto& ch : s_.instances)
          if (ch.parent == ids[i]) ch.cx += dx, ch.cz += dz;
      }
    }
  }

  const WorldConfig& cfg_;
  const Catalog& cat_;
  const SceneSpec& spec_;
  Rng rng_;
  Scene s_;
  SceneGenStats stats_;
  std::vector<Door> doors_;
  std::set<int> excluded_;  // unseen classes, in training scenes
};

}  // namespace

Scene GenerateScene(const WorldConfig& cfg, const Catalog& catalog, const SceneSpec& spec, SceneGenStats* stats) {
  Generator g(cfg, catalog, spec);
  return g.Run(stats);
}

}  // namespace zsnav::data
