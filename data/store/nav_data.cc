#include "data/store/nav_data.h"

#include "pipeline/json_config.h"

namespace zsnav::data {

using pipeline::Dims;
using pipeline::H5File;
using pipeline::Status;

int NavData::TargetRow(int class_id) const {
  for (int t = 0; t < num_targets(); ++t)
    if (targets[size_t(2 * t)] == class_id) return t;
  return -1;
}

Status WriteNavData(H5File* f, const NavData& d) {
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "scene", d.scene));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "split", int64_t{d.split}));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "room_type", int64_t{d.room_type}));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "large", int64_t{d.large}));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "visibility_distance", d.visibility_distance));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "min_visible_pixels", d.min_visible_pixels));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "agent_y", d.agent_y));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "image_width", d.image_width));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "image_height", d.image_height));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "object_ids", pipeline::Json(d.object_ids).dump()));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "source_provenance", d.source_provenance));
  const hsize_t S = static_cast<hsize_t>(d.num_states()), T = static_cast<hsize_t>(d.num_targets());
  ZSNAV_RETURN_IF_ERROR(f->Write("/grid", Dims{5}, d.grid));
  ZSNAV_RETURN_IF_ERROR(f->Write("/states", Dims{S, 4}, d.states.data()));
  ZSNAV_RETURN_IF_ERROR(f->Write("/next", Dims{S, 5}, d.next.data()));
  ZSNAV_RETURN_IF_ERROR(f->Write("/visible_offsets", d.visible_offsets));
  ZSNAV_RETURN_IF_ERROR(f->Write("/visible_instances", d.visible_instances));
  ZSNAV_RETURN_IF_ERROR(f->Write("/visible_distance", d.visible_distance));
  ZSNAV_RETURN_IF_ERROR(f->Write("/visible_bbox", Dims{d.visible_instances.size(), 4}, d.visible_bbox.data()));
  ZSNAV_RETURN_IF_ERROR(f->Write("/visible15_offsets", d.visible15_offsets));
  ZSNAV_RETURN_IF_ERROR(f->Write("/visible15_instances", d.visible15_instances));
  ZSNAV_RETURN_IF_ERROR(f->Write("/instance_class", d.instance_class));
  ZSNAV_RETURN_IF_ERROR(f->Write("/instance_position", Dims{d.instance_class.size(), 3}, d.instance_position.data()));
  ZSNAV_RETURN_IF_ERROR(f->Write("/targets", Dims{T, 2}, d.targets.data()));
  ZSNAV_RETURN_IF_ERROR(f->Write("/dist", Dims{T, S}, d.dist.data()));
  ZSNAV_RETURN_IF_ERROR(f->Write("/optimal_action", Dims{T, S}, d.optimal_action.data()));
  return Status::Ok();
}

pipeline::StatusOr<NavData> ReadNavData(const H5File& f) {
  NavData d;
  auto scene = f.GetAttrString("/", "scene");
  if (!scene.ok()) return scene.status();
  d.scene = scene.value();
  auto split = f.GetAttrInt("/", "split");
  auto rt = f.GetAttrInt("/", "room_type");
  auto large = f.GetAttrInt("/", "large");
  auto vd = f.GetAttrDouble("/", "visibility_distance");
  auto mp = f.GetAttrInt("/", "min_visible_pixels");
  for (const Status* s : {&split.status(), &rt.status(), &large.status(), &vd.status(), &mp.status()})
    if (!s->ok()) return *s;
  d.split = int(split.value()), d.room_type = int(rt.value()), d.large = large.value() != 0;
  d.visibility_distance = vd.value(), d.min_visible_pixels = mp.value();
  std::vector<double> grid;
  Dims dims;
  ZSNAV_RETURN_IF_ERROR(f.Read("/grid", &grid, &dims, {5}));
  for (int k = 0; k < 5; ++k) d.grid[k] = grid[size_t(k)];
  ZSNAV_RETURN_IF_ERROR(f.Read("/states", &d.states, &dims, {-1, 4}));
  const long long S = static_cast<long long>(dims[0]);
  ZSNAV_RETURN_IF_ERROR(f.Read("/next", &d.next, &dims, {S, 5}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/visible_offsets", &d.visible_offsets, &dims, {S + 1}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/visible_instances", &d.visible_instances, &dims, {-1}));
  const long long V = static_cast<long long>(d.visible_instances.size());
  ZSNAV_RETURN_IF_ERROR(f.Read("/visible_distance", &d.visible_distance, &dims, {V}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/visible_bbox", &d.visible_bbox, &dims, {V, 4}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/visible15_offsets", &d.visible15_offsets, &dims, {S + 1}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/visible15_instances", &d.visible15_instances, &dims, {-1}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/instance_class", &d.instance_class, &dims, {-1}));
  const long long N1 = static_cast<long long>(d.instance_class.size());
  ZSNAV_RETURN_IF_ERROR(f.Read("/instance_position", &d.instance_position, &dims, {N1, 3}));
  auto ay = f.GetAttrDouble("/", "agent_y");
  auto iw = f.GetAttrInt("/", "image_width");
  auto ih = f.GetAttrInt("/", "image_height");
  auto ids = f.GetAttrString("/", "object_ids");
  for (const Status* st : {&ay.status(), &iw.status(), &ih.status(), &ids.status()})
    if (!st->ok()) return *st;
  d.agent_y = ay.value(), d.image_width = iw.value(), d.image_height = ih.value();
  auto sp = f.GetAttrString("/", "source_provenance");
  if (!sp.ok()) return sp.status();
  d.source_provenance = sp.value();
  auto idj = pipeline::Json::parse(ids.value(), nullptr, false);
  if (!idj.is_array() || static_cast<long long>(idj.size()) != N1)
    return Status::DataError(f.path() + ":/ attribute 'object_ids': expected a JSON list of " + std::to_string(N1) +
                             " strings");
  for (const auto& x : idj) d.object_ids.push_back(x.is_string() ? x.get<std::string>() : "");
  for (int32_t v : d.visible_instances)
    if (v <= 0 || v >= N1)
      return Status::DataError(f.path() + ":/visible_instances: instance id out of range 1.." + std::to_string(N1 - 1) +
                               ", got " + std::to_string(v));
  ZSNAV_RETURN_IF_ERROR(f.Read("/targets", &d.targets, &dims, {-1, 2}));
  const long long T = static_cast<long long>(dims[0]);
  ZSNAV_RETURN_IF_ERROR(f.Read("/dist", &d.dist, &dims, {T, S}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/optimal_action", &d.optimal_action, &dims, {T, S}));
  for (int32_t n : d.next)
    if (n < -1 || n >= S)
      return Status::DataError(f.path() + ":/next: successor out of range 0.." + std::to_string(S - 1) + ", got " +
                               std::to_string(n));
  return d;
}

Status WriteEpisodes(H5File* f, const EpisodeSet& e) {
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "scenes", pipeline::Json(e.scenes).dump()));
  for (int k = 0; k < 2; ++k) {
    const auto& list = k == 0 ? e.val : e.test;
    std::vector<int32_t> rows;
    for (const auto& ep : list)
      rows.insert(rows.end(), {ep.scene, ep.start, ep.target_class, ep.kind, ep.lstar, ep.room_type, ep.max_steps});
    ZSNAV_RETURN_IF_ERROR(f->Write(k == 0 ? "/val" : "/test", Dims{list.size(), kEpisodeInts}, rows.data()));
  }
  return Status::Ok();
}

pipeline::StatusOr<EpisodeSet> ReadEpisodes(const H5File& f) {
  EpisodeSet e;
  auto scenes = f.GetAttrString("/", "scenes");
  if (!scenes.ok()) return scenes.status();
  auto j = pipeline::Json::parse(scenes.value(), nullptr, false);
  if (!j.is_array()) return Status::DataError(f.path() + ":/ attribute 'scenes': expected a JSON list of names");
  for (const auto& s : j) e.scenes.push_back(s.get<std::string>());
  for (int k = 0; k < 2; ++k) {
    std::vector<int32_t> rows;
    Dims d;
    ZSNAV_RETURN_IF_ERROR(f.Read(k == 0 ? "/val" : "/test", &rows, &d, {-1, kEpisodeInts}));
    auto& list = k == 0 ? e.val : e.test;
    for (size_t i = 0; i < d[0]; ++i) {
      const int32_t* r = &rows[i * kEpisodeInts];
      if (r[0] < 0 || r[0] >= static_cast<int>(e.scenes.size()))
        return Status::DataError(f.path() + ":" + (k ? "/test" : "/val") + "[" + std::to_string(i) +
                                 "]: scene index out of range, got " + std::to_string(r[0]));
      list.push_back({r[0], r[1], r[2], r[3], r[4], r[5], r[6]});
    }
  }
  return e;
}

}  // namespace zsnav::data
