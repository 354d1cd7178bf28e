#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "data/catalog/catalog.h"
#include "data/store/nav_data.h"
#include "data/store/object_buffers.h"
#include "graph/state_graph.h"
#include "pipeline/artifact.h"
#include "pipeline/json_config.h"
#include "stages/formats/ai2thor.h"
#include "stages/perception/perception_stages.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

namespace fs = std::filesystem;
using pipeline::Dims;
using pipeline::H5File;
using pipeline::Json;
using pipeline::Status;

namespace {

Status WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  if (!out) return Status::IoError("ExportAi2thor(): cannot write '" + path + "'");
  return Status::Ok();
}

Status WriteJson(const std::string& path, const Json& j) { return WriteText(path, j.dump() + "\n"); }

std::vector<std::string> Keys(const data::NavData& d) {
  std::vector<std::string> k;
  for (int s = 0; s < d.num_states(); ++s) k.push_back(graph::StateKey(d.X(s), d.Z(s), d.Rotation(s), d.Horizon(s)));
  return k;
}

// objectId -> states it is visible from (CSR over states), non-empty only.
Json VisibleMap(const data::NavData& d, const std::vector<std::string>& keys, const std::vector<int32_t>& off,
                const std::vector<int32_t>& inst) {
  std::map<std::string, std::vector<std::string>> m;
  for (int s = 0; s < d.num_states(); ++s)
    for (int k = off[size_t(s)]; k < off[size_t(s) + 1]; ++k)
      m[d.object_ids[size_t(inst[size_t(k)])]].push_back(keys[size_t(s)]);
  Json j = Json::object();
  for (auto& [id, states] : m) j[id] = states;
  return j;
}

Status ExportScene(const WorldPaths& w, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                   const std::string& dir) {
  const data::Catalog& cat = data::Catalog::Embedded();
  auto info = pipeline::CheckArtifact(w.graph(spec.name), "graph", kGraphSchema);
  if (!info.ok()) return info.status();
  auto gf = H5File::Open(w.graph(spec.name));
  if (!gf.ok()) return gf.status();
  auto dr = data::ReadNavData(gf.value());
  if (!dr.ok()) return dr.status();
  const data::NavData& d = dr.value();
  const int S = d.num_states();
  const std::vector<std::string> keys = Keys(d);
  if (!fs::create_directories(dir)) return Status::IoError("ExportAi2thor(): cannot create '" + dir + "'");

  // grid.json: reachable positions, in state order, once each.
  Json grid = Json::array();
  for (int s = 0; s < S; s += graph::kRotations * graph::kHorizons)
    grid.push_back({{"x", d.X(s)}, {"y", d.agent_y}, {"z", d.Z(s)}});
  ZSNAV_RETURN_IF_ERROR(WriteJson(dir + "/grid.json", grid));

  // graph.json: networkx node_link_data of the DiGraph; "edges" duplicates
  // "links" for networkx >= 3.4, which reads that key.
  Json nodes = Json::array(), links = Json::array();
  for (int s = 0; s < S; ++s) {
    nodes.push_back({{"id", keys[size_t(s)]}});
    for (int a = 0; a < graph::kNumMoves; ++a) {
      int t = d.next[size_t(5 * s + a)];
      if (t >= 0) links.push_back({{"source", keys[size_t(s)]}, {"target", keys[size_t(t)]}});
    }
  }
  ZSNAV_RETURN_IF_ERROR(WriteJson(dir + "/graph.json", {{"directed", true},
                                                        {"multigraph", false},
                                                        {"graph", Json::object()},
                                                        {"nodes", nodes},
                                                        {"links", links},
                                                        {"edges", links}}));
  ZSNAV_RETURN_IF_ERROR(
      WriteJson(dir + "/visible_object_map.json", VisibleMap(d, keys, d.visible_offsets, d.visible_instances)));
  ZSNAV_RETURN_IF_ERROR(
      WriteJson(dir + "/visible_object_map_1.5.json", VisibleMap(d, keys, d.visible15_offsets, d.visible15_instances)));

  // optimal_action.json: state -> target class -> action (Done = 5 where visible).
  Json opt = Json::object();
  for (int s = 0; s < S; ++s) {
    Json row = Json::object();
    for (int t = 0; t < d.num_targets(); ++t) {
      int a = d.optimal_action[size_t(t) * size_t(S) + size_t(s)];
      if (a >= 0) row[cat.cls(d.targets[size_t(2 * t)]).name] = a;
    }
    opt[keys[size_t(s)]] = row;
  }
  ZSNAV_RETURN_IF_ERROR(WriteJson(dir + "/optimal_action.json", opt));

  // metadata.json: per state, the agent and the visible objects.
  bool have_meta = true;
  for (float v : d.visible_distance) have_meta &= v >= 0;
  if (have_meta) {
    Json meta = Json::object();
    for (int s = 0; s < S; ++s) {
      // Objects in objectId order, whatever the instance numbering.
      std::vector<int> order;
      for (int k = d.visible_offsets[size_t(s)]; k < d.visible_offsets[size_t(s) + 1]; ++k) order.push_back(k);
      std::sort(order.begin(), order.end(), [&](int a, int b) {
        return d.object_ids[size_t(d.visible_instances[size_t(a)])] <
               d.object_ids[size_t(d.visible_instances[size_t(b)])];
      });
      Json objs = Json::array();
      for (int k : order) {
        const int id = d.visible_instances[size_t(k)];
        const int cls = d.instance_class[size_t(id)];
        const std::string& oid = d.object_ids[size_t(id)];
        const int32_t* b = &d.visible_bbox[size_t(4 * k)];
        objs.push_back({{"objectId", oid},
                        {"objectType", cls >= 0 ? cat.cls(cls).name : oid.substr(0, oid.find('|'))},
                        {"visible", true},
                        {"distance", std::round(double(d.visible_distance[size_t(k)]) * 1e4) / 1e4},
                        {"bbox", {b[0], b[1], b[2], b[3]}}});
      }
      meta[keys[size_t(s)]] = {{"agent",
                                {{"position", {{"x", d.X(s)}, {"y", d.agent_y}, {"z", d.Z(s)}}},
                                 {"rotation", {{"x", 0}, {"y", d.Rotation(s)}, {"z", 0}}},
                                 {"cameraHorizon", d.Horizon(s)}}},
                               {"objects", objs}};
    }
    ZSNAV_RETURN_IF_ERROR(WriteJson(dir + "/metadata.json", meta));
  }

  // images.hdf5 and depth.hdf5 from the frames, one dataset per state key.
  std::vector<std::string> made = {"grid.json", "graph.json", "visible_object_map.json", "visible_object_map_1.5.json",
                                   "optimal_action.json"};
  if (have_meta) made.push_back("metadata.json");
  if (pipeline::FileExists(w.frames(spec.name))) {
    auto ff = H5File::Open(w.frames(spec.name));
    if (!ff.ok()) return ff.status();
    auto shape = ff.value().Shape<uint8_t>("/rgb");
    if (!shape.ok()) return shape.status();
    const Dims rs = shape.value();
    if (rs.size() != 4 || rs[0] != hsize_t(S))
      return Status::DataError(w.frames(spec.name) + ":/rgb: expected (" + std::to_string(S) + ",H,W,3), got " +
                               pipeline::DimsString(rs));
    const hsize_t H = rs[1], W = rs[2];
    auto img = H5File::Create(dir + "/images.hdf5");
    if (!img.ok()) return img.status();
    std::vector<uint8_t> rgb(H * W * 3);
    for (int s = 0; s < S; ++s) {
      ZSNAV_RETURN_IF_ERROR(ff.value().ReadBlock("/rgb", hsize_t(s), Dims{1, H, W, 3}, rgb.data()));
      ZSNAV_RETURN_IF_ERROR(img.value().Write("/" + keys[size_t(s)], Dims{H, W, 3}, rgb.data()));
    }
    ZSNAV_RETURN_IF_ERROR(img.value().Close());
    made.push_back("images.hdf5");
    if (ff.value().Exists("/depth")) {
      auto dep = H5File::Create(dir + "/depth.hdf5");
      if (!dep.ok()) return dep.status();
      std::vector<uint16_t> mm(H * W);
      std::vector<float> m(H * W);
      for (int s = 0; s < S; ++s) {
        ZSNAV_RETURN_IF_ERROR(ff.value().ReadBlock("/depth", hsize_t(s), Dims{1, H, W}, mm.data()));
        for (size_t q = 0; q < mm.size(); ++q) m[q] = static_cast<float>(mm[q]) / 1000.f;
        ZSNAV_RETURN_IF_ERROR(dep.value().Write("/" + keys[size_t(s)], Dims{H, W}, m.data()));
      }
      ZSNAV_RETURN_IF_ERROR(dep.value().Close());
      made.push_back("depth.hdf5");
    }
  }

  // Feature maps, when the perception stages ran: SAVN's name for a real
  // ResNet-18 (512x7x7), zsnav's for the smaller members.
  const std::string feat = FeaturesPath(w.dir, spec.name);
  if (pipeline::FileExists(feat)) {
    auto fd = OpenFeatures(w.dir, spec.name);
    if (!fd.ok()) return fd.status();
    const H5File& fh = fd.value().file;
    auto c = fh.GetAttrInt("/", "channels");
    auto side = fh.GetAttrInt("/", "map_side");
    if (!c.ok() || !side.ok()) return Status::DataError(feat + ": attributes channels/map_side missing");
    const hsize_t C = hsize_t(c.value()), hw = hsize_t(side.value());
    const std::string name = (C == 512 && hw == 7) ? "resnet18_featuremap.hdf5" : "zsnav_featuremap.hdf5";
    auto out = H5File::Create(dir + "/" + name);
    if (!out.ok()) return out.status();
    std::vector<float> row(C * hw * hw);
    for (int s = 0; s < S; ++s) {
      ZSNAV_RETURN_IF_ERROR(fh.ReadBlock("/features", hsize_t(s), Dims{1, C * hw * hw}, row.data()));
      ZSNAV_RETURN_IF_ERROR(out.value().Write("/" + keys[size_t(s)], Dims{1, C, hw, hw}, row.data()));
    }
    ZSNAV_RETURN_IF_ERROR(out.value().Close());
    made.push_back(name);
  }

  // Object buffers, when the detector ran: VTNet's DETR table and ORG/HOZ's
  // per-category table. Boxes go in 300-px coordinates whatever the frame
  // size, since both code lines divide by 300.
  const std::string buf = BuffersPath(w.dir, spec.name);
  if (pipeline::FileExists(buf)) {
    auto bh = OpenDerived(buf, "buffers", kBuffersSchema, DetectorPath(w.dir), "detector", kDetectorSchema);
    if (!bh.ok()) return bh.status();
    auto ob = data::ReadObjectBuffers(bh.value().file);
    if (!ob.ok()) return ob.status();
    const data::ObjectBuffers& b = ob.value();
    if (b.num_states() != S)
      return Status::DataError(buf + ": expected " + std::to_string(S) + " states (the graph's), found " +
                               std::to_string(b.num_states()));
    auto dq = pipeline::H5File::Open(DetectorPath(w.dir));
    if (!dq.ok()) return dq.status();
    auto queries = dq.value().GetAttrInt("/", "queries");
    if (!queries.ok()) return queries.status();
    const int K = b.classes, Q = std::max<int>(int(queries.value()), K);
    const std::string vt_name = "detr_features_" + std::to_string(K) + "cls.hdf5";
    const std::string hoz_name = "det_feature_" + std::to_string(K) + "_cates.hdf5";
    auto vt = H5File::Create(dir + "/" + vt_name);
    if (!vt.ok()) return vt.status();
    auto hz = H5File::Create(dir + "/" + hoz_name);
    if (!hz.ok()) return hz.status();
    const int fd = std::min(b.dim, 256), ad = std::min(b.app_dim, 512);
    std::vector<float> vrow, hrow;
    for (int s = 0; s < S; ++s) {
      vrow.assign(size_t(Q) * 264, 0.f);
      hrow.assign(size_t(K) * 517, 0.f);
      int r = 0;
      for (int n = b.offsets[size_t(s)]; n < b.offsets[size_t(s) + 1]; ++n, ++r) {
        const size_t nn = size_t(n), c = size_t(b.cls[nn]);
        float* v = &vrow[size_t(r) * 264];
        for (int k = 0; k < fd; ++k) v[k] = b.feature[nn * size_t(b.dim) + size_t(k)];
        v[256] = b.score[nn];
        v[257] = float(c + 1);  // 1-based target class; K + 1 would be no-object (zeroed, as --detr-padding)
        for (int k = 0; k < 4; ++k) v[260 + k] = 300.f * b.box[nn * 4 + size_t(k)];
        float* h = &hrow[c * 517];
        for (int k = 0; k < ad; ++k) h[k] = b.appearance[nn * size_t(b.app_dim) + size_t(k)];
        for (int k = 0; k < 4; ++k) h[512 + k] = 300.f * b.box[nn * 4 + size_t(k)];
        h[516] = b.score[nn];
      }
      ZSNAV_RETURN_IF_ERROR(vt.value().Write("/" + keys[size_t(s)], Dims{hsize_t(Q), 264}, vrow.data()));
      ZSNAV_RETURN_IF_ERROR(hz.value().Write("/" + keys[size_t(s)], Dims{hsize_t(K), 517}, hrow.data()));
    }
    ZSNAV_RETURN_IF_ERROR(vt.value().Close());
    ZSNAV_RETURN_IF_ERROR(hz.value().Close());
    made.push_back(vt_name);
    made.push_back(hoz_name);
  }

  Json files = {
      {"grid.json", "reachable agent positions {x, y, z} on the 0.25 m grid (y: the agent's base height)"},
      {"graph.json",
       "networkx node_link_data of the directed state graph: an edge per successful MoveAhead "
       "(8-connected), RotateLeft/Right (45 deg), LookUp/LookDown (horizons 0, 30)"},
      {"visible_object_map.json",
       "objectId -> states where at least min_visible_pixels of it are in the frame and "
       "its nearest visible point is within visibility_distance"},
      {"visible_object_map_1.5.json", "the same with a 1.5 m distance"},
      {"optimal_action.json",
       "state -> target class -> first action (0..4 in index order) of a shortest path "
       "to a state where the class is visible; 5 (Done) there"},
      {"metadata.json",
       "state -> agent pose and the visible objects (objectId, objectType, distance in metres, "
       "bbox x1,y1,x2,y2 inclusive pixel coordinates)"},
      {"images.hdf5", "state -> uint8 (H, W, 3) RGB rendered with OSMesa (llvmpipe)"},
      {"depth.hdf5", "state -> float32 (H, W) planar depth in metres (1 mm resolution), 0 = nothing"},
      {"resnet18_featuremap.hdf5",
       "state -> float32 (1, 512, 7, 7): zsnav's ResNet-18, pretrained on the known "
       "classes of the training scenes (multi-label BCE), frames resized to 224, "
       "normalised (v/255-0.5)/0.25, BatchNorm in inference mode"},
      {"zsnav_featuremap.hdf5", "state -> float32 (1, C, h, w): the same for a smaller ResNet-18-family member"}};
  const std::string K = std::to_string(cat.Targets(cfg.family, data::TargetKind::kKnown).size());
  files["detr_features_" + K + "cls.hdf5"] =
      "state -> float32 (Q, 264), VTNet's DETR layout: a row per detected known class (its best query; "
      "the other rows zero, as --detr-padding): [0:256] decoder feature (zero-padded when d < 256), [256] score, "
      "[257] class 1.." + K + " in the catalog's known order, [258:260] 0, [260:264] x1,y1,x2,y2 in 300-px "
      "coordinates";
  files["det_feature_" + K + "_cates.hdf5"] =
      "state -> float32 (" + K + ", 517), ORG/HOZ's layout: a row per known class in the catalog's known "
      "order, zeros when not detected: [0:512] backbone map mean-pooled over the box (zero-padded when C < 512), "
      "[512:516] x1,y1,x2,y2 in 300-px coordinates, [516] score";
  Json made_j = Json::object();
  for (const auto& m : made) made_j[m] = files[m];
  Json prov = {{"zsnav_version", pipeline::kZsnavVersion},
               {"catalog_hash", cat.hash()},
               {"scene", spec.name},
               {"split", data::kSplits[spec.split]},
               {"world", cfg.ToJson()},
               {"renderer",
                {{"library", "OSMesa (Mesa llvmpipe), OpenGL 3.3 core"},
                 {"image_width", d.image_width},
                 {"image_height", d.image_height},
                 {"fov_deg", cfg.fov_deg},
                 {"camera_height", cfg.camera_height}}},
               {"visibility_distance", d.visibility_distance},
               {"min_visible_pixels", d.min_visible_pixels},
               {"graph_fingerprint", info.value().fingerprint},
               {"files", made_j}};
  // An imported world re-exports its source's provenance: the files were
  // made by that process, not by the import.
  if (!d.source_provenance.empty()) return WriteText(dir + "/zsnav_provenance.json", d.source_provenance);
  return WriteText(dir + "/zsnav_provenance.json", prov.dump(2) + "\n");
}

}  // namespace

Status ExportAi2thor(const std::string& world_dir, const std::string& out_dir, pipeline::Progress* progress) {
  auto cfg = LoadWorld(world_dir);
  if (!cfg.ok()) return cfg.status();
  const std::string partial = out_dir + ".partial";
  std::error_code ec;
  fs::remove_all(partial, ec);
  if (!fs::create_directories(partial, ec))
    return Status::IoError("ExportAi2thor(): cannot create '" + partial + "': " + ec.message());
  const auto specs = data::ListScenes(cfg.value());
  WorldPaths w{world_dir};
  for (size_t i = 0; i < specs.size(); ++i) {
    Status s = ExportScene(w, cfg.value(), specs[i], partial + "/" + specs[i].name);
    if (!s.ok()) {
      fs::remove_all(partial, ec);
      return s;
    }
    if (progress) progress->Update(int64_t(i + 1), int64_t(specs.size()));
  }
  // Replace any earlier export only once the new one is whole.
  Status moved = pipeline::ReplaceDir(partial, out_dir);
  if (!moved.ok()) fs::remove_all(partial, ec);
  return moved;
}

}  // namespace zsnav::stages
