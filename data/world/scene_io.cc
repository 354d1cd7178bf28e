#include <algorithm>
#include <cmath>

#include "data/world/scene.h"

namespace zsnav::data {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Status;

Status WriteScene(H5File* f, const std::string& g, const Scene& s) {
  ZSNAV_RETURN_IF_ERROR(f->CreateGroup(g));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr(g, "name", s.name));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr(g, "family", s.family));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr(g, "split", int64_t{s.split}));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr(g, "large", int64_t{s.large ? 1 : 0}));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr(g, "ceiling", double{s.ceiling}));
  std::vector<int32_t> rtype;
  std::vector<float> rrect;
  for (const auto& r : s.rooms) {
    rtype.push_back(r.type);
    rrect.insert(rrect.end(), {r.rect.x0, r.rect.z0, r.rect.x1, r.rect.z1});
  }
  ZSNAV_RETURN_IF_ERROR(f->Write(g + "/room_type", rtype));
  ZSNAV_RETURN_IF_ERROR(f->Write(g + "/room_rect", Dims{s.rooms.size(), 4}, rrect.data()));
  std::vector<float> walls;
  for (const auto& w : s.walls)
    walls.insert(walls.end(), {w.rect.x0, w.rect.z0, w.rect.x1, w.rect.z1, w.y0, w.y1, float(w.kind)});
  ZSNAV_RETURN_IF_ERROR(f->Write(g + "/walls", Dims{s.walls.size(), 7}, walls.data()));
  std::vector<int32_t> ints;
  std::vector<float> geom, look;
  for (const auto& in : s.instances) {
    ints.insert(ints.end(), {in.id, in.class_id, in.facing, in.parent, in.room});
    geom.insert(geom.end(), {in.cx, in.cz, in.y, in.ex, in.ey, in.ez});
    float a[kAppearanceFloats];
    PackAppearance(in.look, a);
    look.insert(look.end(), a, a + kAppearanceFloats);
  }
  const hsize_t n = s.instances.size();
  ZSNAV_RETURN_IF_ERROR(f->Write(g + "/instance_ids", Dims{n, 5}, ints.data()));
  ZSNAV_RETURN_IF_ERROR(f->Write(g + "/instance_geometry", Dims{n, 6}, geom.data()));
  ZSNAV_RETURN_IF_ERROR(f->Write(g + "/instance_appearance", Dims{n, hsize_t(kAppearanceFloats)}, look.data()));
  return Status::Ok();
}

pipeline::StatusOr<Scene> ReadScene(const H5File& f, const std::string& g, const Catalog& cat) {
  Scene s;
  auto name = f.GetAttrString(g, "name");
  if (!name.ok()) return name.status();
  s.name = name.value();
  auto fam = f.GetAttrString(g, "family");
  if (!fam.ok()) return fam.status();
  s.family = fam.value();
  auto split = f.GetAttrInt(g, "split");
  if (!split.ok()) return split.status();
  s.split = static_cast<int>(split.value());
  auto large = f.GetAttrInt(g, "large");
  if (!large.ok()) return large.status();
  s.large = large.value() != 0;
  auto ceil = f.GetAttrDouble(g, "ceiling");
  if (ceil.ok()) s.ceiling = static_cast<float>(ceil.value());
  std::vector<int32_t> rtype, ints;
  std::vector<float> rrect, walls, geom, look;
  Dims d;
  ZSNAV_RETURN_IF_ERROR(f.Read(g + "/room_type", &rtype, &d, {-1}));
  ZSNAV_RETURN_IF_ERROR(f.Read(g + "/room_rect", &rrect, &d, {static_cast<long long>(rtype.size()), 4}));
  ZSNAV_RETURN_IF_ERROR(f.Read(g + "/walls", &walls, &d, {-1, 7}));
  ZSNAV_RETURN_IF_ERROR(f.Read(g + "/instance_ids", &ints, &d, {-1, 5}));
  const long long n = static_cast<long long>(d[0]);
  ZSNAV_RETURN_IF_ERROR(f.Read(g + "/instance_geometry", &geom, &d, {n, 6}));
  ZSNAV_RETURN_IF_ERROR(f.Read(g + "/instance_appearance", &look, &d, {n, kAppearanceFloats}));
  for (size_t i = 0; i < rtype.size(); ++i) {
    if (rtype[i] < 0 || rtype[i] >= static_cast<int>(cat.room_types().size()))
      return Status::DataError(f.path() + ":" + g + "/room_type[" + std::to_string(i) + "]: expected 0.." +
                               std::to_string(cat.room_types().size() - 1) + ", got " + std::to_string(rtype[i]));
    s.rooms.push_back({rtype[i], {rrect[4 * i], rrect[4 * i + 1], rrect[4 * i + 2], rrect[4 * i + 3]}});
  }
  for (size_t i = 0; i + 7 <= walls.size(); i += 7)
    s.walls.push_back(
        {{walls[i], walls[i + 1], walls[i + 2], walls[i + 3]}, walls[i + 4], walls[i + 5], int(walls[i + 6])});
  for (long long i = 0; i < n; ++i) {
    Instance in;
    const int32_t* p = &ints[static_cast<size_t>(5 * i)];
    in.id = p[0], in.class_id = p[1], in.facing = p[2], in.parent = p[3], in.room = p[4];
    if (in.id != i + 1)
      return Status::DataError(f.path() + ":" + g + "/instance_ids[" + std::to_string(i) + "]: expected id " +
                               std::to_string(i + 1) + ", got " + std::to_string(in.id));
    if (in.class_id < 0 || in.class_id >= static_cast<int>(cat.classes().size()))
      return Status::DataError(f.path() + ":" + g + "/instance_ids[" + std::to_string(i) +
                               "]: class id out of the catalog's range, got " + std::to_string(in.class_id));
    const float* q = &geom[static_cast<size_t>(6 * i)];
    in.cx = q[0], in.cz = q[1], in.y = q[2], in.ex = q[3], in.ey = q[4], in.ez = q[5];
    in.look = UnpackAppearance(&look[static_cast<size_t>(kAppearanceFloats * i)]);
    s.instances.push_back(in);
  }
  s.bounds = s.rooms.empty() ? Box2{0, 0, 0, 0} : s.rooms[0].rect;
  for (const auto& r : s.rooms) {
    s.bounds.x0 = std::min(s.bounds.x0, r.rect.x0), s.bounds.z0 = std::min(s.bounds.z0, r.rect.z0);
    s.bounds.x1 = std::max(s.bounds.x1, r.rect.x1), s.bounds.z1 = std::max(s.bounds.z1, r.rect.z1);
  }
  return s;
}

}  // namespace zsnav::data
