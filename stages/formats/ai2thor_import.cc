#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <set>

#include "data/catalog/catalog.h"
#include "data/store/frames.h"
#include "data/store/nav_data.h"
#include "graph/state_graph.h"
#include "pipeline/artifact.h"
#include "pipeline/hash.h"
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

struct ParsedKey {
  double x, z;
  int rotation, horizon;
};

// "x|z|rotation|horizon" exactly as the offline format writes it.
bool ParseKey(const std::string& key, ParsedKey* k) {
  char tail;
  if (std::sscanf(key.c_str(), "%lf|%lf|%d|%d%c", &k->x, &k->z, &k->rotation, &k->horizon, &tail) != 4) return false;
  return graph::StateKey(k->x, k->z, k->rotation, k->horizon) == key;
}

std::string KeyFormError(const std::string& file, const std::string& key) {
  return file + ": state key '" + key + "' is not of the form \"%.2f|%.2f|%d|%d\" (x|z|rotation|horizon)";
}

// The scene-folder reader: everything a NavData (and frames) needs.
class SceneImport {
 public:
  SceneImport(std::string dir, std::string name, std::string family)
      : dir_(std::move(dir)), name_(std::move(name)), family_(std::move(family)) {}

  Status Run(data::NavData* out, bool* has_images, bool* has_depth, bool* has_meta) {
    for (const char* req : {"graph.json"})
      if (!fs::exists(dir_ + "/" + req))
        return Status::DataError(
            dir_ + ": " + req +
            " missing; expected the AI2-THOR offline layout (graph.json, "
            "visible_object_map.json or visible_object_map_1.5.json, grid.json, images.hdf5, ...)");
    const std::string vis_plain = dir_ + "/visible_object_map.json", vis15 = dir_ + "/visible_object_map_1.5.json";
    if (!fs::exists(vis_plain) && !fs::exists(vis15))
      return Status::DataError(dir_ + ": visible_object_map.json missing (and no visible_object_map_1.5.json)");
    ZSNAV_RETURN_IF_ERROR(ReadGraph());
    Json vp, v15;
    if (fs::exists(vis_plain)) {
      auto j = pipeline::ReadJsonFile(vis_plain);
      if (!j.ok()) return j.status();
      vp = j.take();
    }
    if (fs::exists(vis15)) {
      auto j = pipeline::ReadJsonFile(vis15);
      if (!j.ok()) return j.status();
      v15 = j.take();
    }
    if (vp.is_null()) vp = v15;
    if (v15.is_null()) v15 = vp;  // the plain map's (undocumented) distance stands in
    ZSNAV_RETURN_IF_ERROR(CollectObjects(vp, fs::exists(vis_plain) ? vis_plain : vis15));
    ZSNAV_RETURN_IF_ERROR(CollectObjects(v15, fs::exists(vis15) ? vis15 : vis_plain));
    data::NavData& d = *out;
    d.scene = name_;
    data::SceneSpec spec;
    data::SceneSpecFromName(name_, &spec);
    d.split = spec.split;
    d.room_type = spec.room_type;
    d.large = family_ == "robothor" || spec.room_type == 1;
    d.grid[0] = nx_, d.grid[1] = nz_, d.grid[2] = x0_, d.grid[3] = z0_, d.grid[4] = 0.25;
    for (const auto& st : states_) d.states.insert(d.states.end(), {st.i, st.j, st.rotation, st.horizon});
    for (const auto& n : next_) d.next.insert(d.next.end(), n.begin(), n.end());
    // Instances: object ids in sorted order, numbered from 1.
    const data::Catalog& cat = data::Catalog::Embedded();
    d.object_ids.push_back("");
    d.instance_class.push_back(-1);
    d.instance_position.insert(d.instance_position.end(), {0, 0, 0});
    std::map<std::string, int> inst;
    for (const auto& [oid, pos] : objects_) {
      inst[oid] = static_cast<int>(d.object_ids.size());
      d.object_ids.push_back(oid);
      d.instance_class.push_back(cat.FindClass(oid.substr(0, oid.find('|'))));
      d.instance_position.insert(d.instance_position.end(), pos.begin(), pos.end());
    }
    ZSNAV_RETURN_IF_ERROR(ToCsr(vp, inst, &d.visible_offsets, &d.visible_instances));
    ZSNAV_RETURN_IF_ERROR(ToCsr(v15, inst, &d.visible15_offsets, &d.visible15_instances));
    d.visible_distance.assign(d.visible_instances.size(), -1.f);
    d.visible_bbox.assign(4 * d.visible_instances.size(), -1);
    *has_meta = fs::exists(dir_ + "/metadata.json");
    if (*has_meta) ZSNAV_RETURN_IF_ERROR(ReadMetadata(&d));
    if (fs::exists(dir_ + "/grid.json")) {
      auto g = pipeline::ReadJsonFile(dir_ + "/grid.json");
      if (!g.ok()) return g.status();
      if (!g.value().is_array()) return Status::DataError(dir_ + "/grid.json: expected a list of {x, y, z}");
      if (!g.value().empty() && g.value()[0].contains("y") && g.value()[0]["y"].is_number())
        d.agent_y = g.value()[0]["y"].get<double>();
    }
    // Targets: catalog targets of the family present; BFS to visible states.
    graph::GridMap gm;
    gm.nx = nx_, gm.nz = nz_, gm.x0 = x0_, gm.z0 = z0_;
    gm.free.assign(size_t(nx_ * nz_), 0);
    for (const auto& st : states_) gm.free[size_t(st.j * nx_ + st.i)] = 1;
    graph::StateGraph g = graph::StateGraph::FromTables(gm, states_, next_);
    std::set<int> present;
    for (size_t i = 1; i < d.instance_class.size(); ++i)
      if (d.instance_class[i] >= 0 && cat.Kind(family_, d.instance_class[i]) != data::TargetKind::kNone)
        present.insert(d.instance_class[i]);
    for (int c : present) {
      std::vector<int> goals;
      for (int s = 0; s < d.num_states(); ++s)
        for (int k = d.visible_offsets[size_t(s)]; k < d.visible_offsets[size_t(s) + 1]; ++k)
          if (d.instance_class[size_t(d.visible_instances[size_t(k)])] == c) {
            goals.push_back(s);
            break;
          }
      auto dist = g.DistancesTo(goals);
      auto act = g.OptimalActions(dist);
      d.targets.insert(d.targets.end(), {c, static_cast<int32_t>(cat.Kind(family_, c))});
      d.dist.insert(d.dist.end(), dist.begin(), dist.end());
      d.optimal_action.insert(d.optimal_action.end(), act.begin(), act.end());
    }
    if (fs::exists(dir_ + "/zsnav_provenance.json")) {
      std::ifstream in(dir_ + "/zsnav_provenance.json", std::ios::binary);
      d.source_provenance.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }
    *has_images = fs::exists(dir_ + "/images.hdf5");
    *has_depth = fs::exists(dir_ + "/depth.hdf5");
    return Status::Ok();
  }

  // Checks images.hdf5 / depth.hdf5 keys against the graph and writes the
  // frames artifact (rgb, depth when present) in zsnav's state order.
  Status WriteFrames(H5File* f, bool has_depth, int64_t* width, int64_t* height) {
    auto img = H5File::Open(dir_ + "/images.hdf5");
    if (!img.ok()) return img.status();
    auto keys = img.value().List("/");
    if (!keys.ok()) return keys.status();
    std::set<std::string> have(keys.value().begin(), keys.value().end());
    for (const auto& k : keys.value())
      if (!index_.count(k)) {
        ParsedKey pk;
        if (!ParseKey(k, &pk)) return Status::DataError(KeyFormError(dir_ + "/images.hdf5", k));
        return Status::DataError(dir_ + "/images.hdf5: key '" + k + "' is not a state of graph.json");
      }
    const int S = static_cast<int>(states_.size());
    for (int s = 0; s < S; ++s)
      if (!have.count(keys_[size_t(s)]))
        return Status::DataError(dir_ + "/images.hdf5: state '" + keys_[size_t(s)] + "' of graph.json has no image");
    auto shape = img.value().Shape<uint8_t>("/" + keys_[0]);
    if (!shape.ok()) return shape.status();
    const Dims d0 = shape.value();
    if (d0.size() != 3 || d0[2] != 3)
      return Status::DataError(dir_ + "/images.hdf5:/" + keys_[0] + ": expected uint8 (H,W,3), got " +
                               pipeline::DimsString(d0));
    const hsize_t H = d0[0], W = d0[1];
    *width = static_cast<int64_t>(W), *height = static_cast<int64_t>(H);
    pipeline::DatasetOptions o;
    o.chunk = {1, H, W, 3};
    o.gzip_level = 1;
    o.shuffle = true;
    ZSNAV_RETURN_IF_ERROR(f->Create<uint8_t>("/rgb", Dims{hsize_t(S), H, W, 3}, o));
    std::vector<uint8_t> rgb;
    for (int s = 0; s < S; ++s) {
      ZSNAV_RETURN_IF_ERROR(img.value().Read("/" + keys_[size_t(s)], &rgb, nullptr,
                                             {static_cast<long long>(H), static_cast<long long>(W), 3}));
      ZSNAV_RETURN_IF_ERROR(f->WriteBlock("/rgb", hsize_t(s), Dims{1, H, W, 3}, rgb.data()));
    }
    if (has_depth) {
      auto dep = H5File::Open(dir_ + "/depth.hdf5");
      if (!dep.ok()) return dep.status();
      o.chunk = {1, H, W};
      ZSNAV_RETURN_IF_ERROR(f->Create<uint16_t>("/depth", Dims{hsize_t(S), H, W}, o));
      std::vector<float> m;
      std::vector<uint16_t> mm(H * W);
      for (int s = 0; s < S; ++s) {
        if (!dep.value().Exists("/" + keys_[size_t(s)]))
          return Status::DataError(dir_ + "/depth.hdf5: state '" + keys_[size_t(s)] + "' of graph.json has no depth");
        ZSNAV_RETURN_IF_ERROR(dep.value().Read("/" + keys_[size_t(s)], &m, nullptr,
                                               {static_cast<long long>(H), static_cast<long long>(W)}));
        for (size_t q = 0; q < mm.size(); ++q)
          mm[q] = static_cast<uint16_t>(std::clamp(std::round(m[q] * 1000.f), 0.f, 65535.f));
        ZSNAV_RETURN_IF_ERROR(f->WriteBlock("/depth", hsize_t(s), Dims{1, H, W}, mm.data()));
      }
    }
    data::FrameStats st;
    st.grid[0] = nx_, st.grid[1] = nz_, st.grid[2] = x0_, st.grid[3] = z0_, st.grid[4] = 0.25;
    for (const auto& x : states_) st.states.insert(st.states.end(), {x.i, x.j, x.rotation, x.horizon});
    st.inst_offsets.assign(states_.size() + 1, 0);  // no instance masks in this format
    return data::WriteFrameStats(f, st);
  }

  // A feature-map file (resnet18_featuremap.hdf5 or ours) into the
  // features artifact: (S, C*h*w) in zsnav's state order.
  Status WriteFeatures(H5File* f, const std::string& file) {
    auto in = H5File::Open(file);
    if (!in.ok()) return in.status();
    const int S = static_cast<int>(states_.size());
    auto shape = in.value().Shape<float>("/" + keys_[0]);
    if (!shape.ok()) return shape.status();
    const Dims d0 = shape.value();
    if (d0.size() != 4 || d0[0] != 1)
      return Status::DataError(file + ":/" + keys_[0] + ": expected float32 (1, C, h, w), got " +
                               pipeline::DimsString(d0));
    const hsize_t n = d0[1] * d0[2] * d0[3];
    ZSNAV_RETURN_IF_ERROR(f->Create<float>("/features", Dims{hsize_t(S), n}, {{1, n}, 0, false}));
    ZSNAV_RETURN_IF_ERROR(f->SetAttr("/features", "layout", std::string("(S, C*h*w) channel-major")));
    ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "channels", int64_t(d0[1])));
    ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "map_side", int64_t(d0[2])));
    std::vector<float> v;
    for (int s = 0; s < S; ++s) {
      if (!in.value().Exists("/" + keys_[size_t(s)]))
        return Status::DataError(file + ": state '" + keys_[size_t(s)] + "' of graph.json has no feature map");
      ZSNAV_RETURN_IF_ERROR(in.value().Read("/" + keys_[size_t(s)], &v, nullptr,
                                            {1, (long long)d0[1], (long long)d0[2], (long long)d0[3]}));
      ZSNAV_RETURN_IF_ERROR(f->WriteBlock("/features", hsize_t(s), Dims{1, n}, v.data()));
    }
    return Status::Ok();
  }

 private:
  Status ReadGraph() {
    const std::string file = dir_ + "/graph.json";
    auto jr = pipeline::ReadJsonFile(file);
    if (!jr.ok()) return jr.status();
    const Json& j = jr.value();
    if (!j.is_object() || !j.contains("nodes") || !j["nodes"].is_array())
      return Status::DataError(file + ": expected networkx node_link_data with a 'nodes' list");
    const char* lk = j.contains("links") ? "links" : j.contains("edges") ? "edges" : nullptr;
    if (!lk || !j[lk].is_array()) return Status::DataError(file + ": expected a 'links' (or 'edges') list");
    std::map<std::pair<int, int>, int> pos;  // (x, z) in 0.25 units -> count
    std::vector<std::pair<std::string, ParsedKey>> parsed;
    for (const auto& n : j["nodes"]) {
      if (!n.is_object() || !n.contains("id") || !n["id"].is_string())
        return Status::DataError(file + ": nodes: expected {\"id\": \"x|z|rotation|horizon\"}, got " + n.dump());
      const std::string key = n["id"].get<std::string>();
      ParsedKey k;
      if (!ParseKey(key, &k)) return Status::DataError(KeyFormError(file, key));
      if (k.rotation % 45 != 0 || k.rotation < 0 || k.rotation >= 360 || (k.horizon != 0 && k.horizon != 30))
        return Status::DataError(file + ": state '" + key + "': expected rotation in 0,45,..,315 and horizon 0 or 30");
      parsed.push_back({key, k});
    }
    if (parsed.empty()) return Status::DataError(file + ": no nodes");
    double xmin = 1e9, zmin = 1e9, xmax = -1e9, zmax = -1e9;
    for (const auto& [key, k] : parsed)
      xmin = std::min(xmin, k.x), zmin = std::min(zmin, k.z), xmax = std::max(xmax, k.x), zmax = std::max(zmax, k.z);
    x0_ = xmin, z0_ = zmin;
    nx_ = static_cast<int>(std::lround((xmax - xmin) / 0.25)) + 1;
    nz_ = static_cast<int>(std::lround((zmax - zmin) / 0.25)) + 1;
    std::map<std::tuple<int, int, int, int>, std::string> by_state;
    for (const auto& [key, k] : parsed) {
      double fi = (k.x - xmin) / 0.25, fj = (k.z - zmin) / 0.25;
      if (std::fabs(fi - std::round(fi)) > 1e-3 || std::fabs(fj - std::round(fj)) > 1e-3)
        return Status::DataError(file + ": state '" + key + "' is not on the 0.25 m grid");
      by_state[{int(std::lround(fj)), int(std::lround(fi)), k.rotation / 45, k.horizon / 30}] = key;
    }
    // zsnav's canonical order: cell (j, then i), rotation, horizon; 16 per cell.
    for (const auto& [t, key] : by_state) {
      auto [jj, ii, r, h] = t;
      index_[key] = static_cast<int>(states_.size());
      states_.push_back({ii, jj, r, h});
      keys_.push_back(key);
    }
    if (states_.size() % 16 != 0)
      return Status::DataError(file + ": expected all 16 states (8 rotations x 2 horizons) of every position, got " +
                               std::to_string(states_.size()) + " states");
    for (size_t s = 0; s < states_.size(); ++s) {
      const auto& st = states_[s];
      const auto& first = states_[s - s % 16];
      if (st.i != first.i || st.j != first.j || st.rotation != int(s % 16) / 2 || st.horizon != int(s % 2))
        return Status::DataError(file + ": position of state '" + keys_[s] + "' lacks some of its 16 states");
    }
    next_.assign(states_.size(), {-1, -1, -1, -1, -1});
    static const int kDi[8] = {0, 1, 1, 1, 0, -1, -1, -1}, kDj[8] = {1, 1, 0, -1, -1, -1, 0, 1};
    for (const auto& l : j[lk]) {
      if (!l.is_object() || !l.contains("source") || !l.contains("target") || !l["source"].is_string() ||
          !l["target"].is_string())
        return Status::DataError(file + ": " + lk + ": expected {\"source\": key, \"target\": key}, got " + l.dump());
      const std::string a = l["source"].get<std::string>(), b = l["target"].get<std::string>();
      auto ia = index_.find(a), ib = index_.find(b);
      if (ia == index_.end() || ib == index_.end())
        return Status::DataError(file + ": link " + a + " -> " + b + " names a state that is not a node");
      const graph::State &s = states_[size_t(ia->second)], &t = states_[size_t(ib->second)];
      int action = -1;
      if (s.i == t.i && s.j == t.j && s.horizon == t.horizon) {
        if (t.rotation == (s.rotation + 7) % 8)
          action = graph::kRotateLeft;
        else if (t.rotation == (s.rotation + 1) % 8)
          action = graph::kRotateRight;
      } else if (s.i == t.i && s.j == t.j && s.rotation == t.rotation) {
        action = t.horizon > s.horizon ? graph::kLookDown : graph::kLookUp;
      } else if (s.rotation == t.rotation && s.horizon == t.horizon && t.i - s.i == kDi[s.rotation] &&
                 t.j - s.j == kDj[s.rotation]) {
        action = graph::kMoveAhead;
      }
      if (action < 0)
        return Status::DataError(file + ": link " + a + " -> " + b +
                                 " is none of MoveAhead, RotateLeft/Right (45 deg), LookUp/Down");
      next_[size_t(ia->second)][size_t(action)] = ib->second;
    }
    return Status::Ok();
  }

  Status CollectObjects(const Json& vis, const std::string& file) {
    if (!vis.is_object()) return Status::DataError(file + ": expected an object: objectId -> [state keys]");
    for (auto it = vis.begin(); it != vis.end(); ++it) {
      const std::string& oid = it.key();
      // A raw per-state metadata dump (the savn controller's other form)
      // has state keys here: not supported, say so.
      ParsedKey pk;
      if (ParseKey(oid, &pk))
        return Status::DataError(file +
                                 ": keys are states, not objectIds (a raw metadata dump); expected the "
                                 "inverted map objectId -> [states]");
      if (!it.value().is_array()) return Status::DataError(file + ": '" + oid + "': expected a list of state keys");
      std::array<float, 3> p{0, 0, 0};
      double x, y, z;
      size_t bar = oid.find('|');
      if (bar != std::string::npos && std::sscanf(oid.c_str() + bar, "|%lf|%lf|%lf", &x, &y, &z) == 3)
        p = {float(x), float(y), float(z)};
      objects_[oid] = p;
    }
    return Status::Ok();
  }

  Status ToCsr(const Json& vis, const std::map<std::string, int>& inst, std::vector<int32_t>* off,
               std::vector<int32_t>* ids) {
    std::vector<std::vector<int32_t>> per(states_.size());
    for (auto it = vis.begin(); it != vis.end(); ++it)
      for (const auto& k : it.value()) {
        if (!k.is_string()) return Status::DataError(dir_ + ": visible map '" + it.key() + "': expected state keys");
        const std::string key = k.get<std::string>();
        auto f = index_.find(key);
        if (f == index_.end()) {
          ParsedKey pk;
          if (!ParseKey(key, &pk)) return Status::DataError(KeyFormError(dir_ + "/visible_object_map.json", key));
          return Status::DataError(dir_ + "/visible_object_map.json: '" + it.key() + "' lists state '" + key +
                                   "', which is not in graph.json");
        }
        per[size_t(f->second)].push_back(inst.at(it.key()));
      }
    off->assign(1, 0);
    ids->clear();
    for (auto& v : per) {
      std::sort(v.begin(), v.end());
      v.erase(std::unique(v.begin(), v.end()), v.end());
      ids->insert(ids->end(), v.begin(), v.end());
      off->push_back(static_cast<int32_t>(ids->size()));
    }
    return Status::Ok();
  }

  Status ReadMetadata(data::NavData* d) {
    const std::string file = dir_ + "/metadata.json";
    auto jr = pipeline::ReadJsonFile(file);
    if (!jr.ok()) return jr.status();
    const Json& j = jr.value();
    if (!j.is_object()) return Status::DataError(file + ": expected state -> {agent, objects}");
    for (auto it = j.begin(); it != j.end(); ++it) {
      auto f = index_.find(it.key());
      if (f == index_.end()) {
        ParsedKey pk;
        if (!ParseKey(it.key(), &pk)) return Status::DataError(KeyFormError(file, it.key()));
        return Status::DataError(file + ": state '" + it.key() + "' is not in graph.json");
      }
      const int s = f->second;
      if (!it.value().contains("objects") || !it.value()["objects"].is_array()) continue;
      for (const auto& o : it.value()["objects"]) {
        if (!o.is_object() || !o.contains("objectId") || !o["objectId"].is_string()) continue;
        if (o.contains("visible") && o["visible"].is_boolean() && !o["visible"].get<bool>()) continue;
        const std::string oid = o["objectId"].get<std::string>();
        for (int k = d->visible_offsets[size_t(s)]; k < d->visible_offsets[size_t(s) + 1]; ++k) {
          if (d->object_ids[size_t(d->visible_instances[size_t(k)])] != oid) continue;
          if (o.contains("distance") && o["distance"].is_number())
            d->visible_distance[size_t(k)] = o["distance"].get<float>();
          if (o.contains("bbox") && o["bbox"].is_array() && o["bbox"].size() == 4)
            for (int q = 0; q < 4; ++q) d->visible_bbox[size_t(4 * k + q)] = o["bbox"][size_t(q)].get<int32_t>();
        }
      }
    }
    return Status::Ok();
  }

  std::string dir_, name_, family_;
  double x0_ = 0, z0_ = 0;
  int nx_ = 0, nz_ = 0;
  std::vector<graph::State> states_;
  std::vector<std::string> keys_;
  std::map<std::string, int> index_;
  std::vector<std::array<int32_t, graph::kNumMoves>> next_;
  std::map<std::string, std::array<float, 3>> objects_;
};

}  // namespace

Status ImportAi2thor(const std::string& in_dir, const std::string& world_dir, std::string* not_recovered) {
  std::error_code ec;
  if (!fs::is_directory(in_dir)) return Status::NotFound("ImportAi2thor(): '" + in_dir + "' is not a folder");
  // Scene folders: those holding graph.json (or named like a scene).
  std::vector<std::pair<std::string, std::string>> scenes;  // folder, zsnav name
  for (const auto& e : fs::directory_iterator(in_dir)) {
    if (!e.is_directory()) continue;
    std::string folder = e.path().filename().string();
    std::string name = folder;
    // savn names kitchens and living rooms FloorPlanN_physics.
    const std::string suffix = "_physics";
    if (name.size() > suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0)
      name = name.substr(0, name.size() - suffix.size());
    data::SceneSpec sp;
    if (!data::SceneSpecFromName(name, &sp)) continue;
    scenes.push_back({folder, name});
  }
  std::sort(scenes.begin(), scenes.end(), [](const auto& a, const auto& b) { return a.second < b.second; });
  if (scenes.empty())
    return Status::DataError(in_dir +
                             ": no scene folder (FloorPlan<N>, FloorPlan<N>_physics, FloorPlan_Train*_*, "
                             "FloorPlan_Val*_*) found");
  bool robo = scenes[0].second.rfind("FloorPlan_", 0) == 0;
  for (const auto& s : scenes)
    if ((s.second.rfind("FloorPlan_", 0) == 0) != robo)
      return Status::DataError(in_dir + ": mixes AI2-THOR and RoboTHOR scene names ('" + scenes[0].second + "', '" +
                               s.second + "')");
  auto c = data::WorldConfig::ForProfile(robo ? "robothor" : "thor", "imported");
  if (!c.ok()) return c.status();
  data::WorldConfig cfg = c.value();
  cfg.source = fs::absolute(in_dir).lexically_normal().string();
  for (const auto& s : scenes) cfg.scene_names.push_back(s.second);

  const std::string partial = world_dir + ".partial";
  fs::remove_all(partial, ec);
  auto fail = [&](const Status& s) {
    fs::remove_all(partial, ec);
    return s;
  };
  ZSNAV_RETURN_IF_ERROR(InitWorld(partial, cfg, true));
  WorldPaths w{partial};
  bool all_images = true, all_depth = true, all_meta = true;
  for (const auto& [folder, name] : scenes) {
    const std::string dir = in_dir + "/" + folder;
    SceneImport imp(dir, name, cfg.family);
    data::NavData d;
    bool has_images = false, has_depth = false, has_meta = false;
    Status s = imp.Run(&d, &has_images, &has_depth, &has_meta);
    if (!s.ok()) return fail(s);
    all_images &= has_images, all_depth &= has_depth, all_meta &= has_meta;
    uint64_t h = 0;
    pipeline::HashFile(dir + "/graph.json", &h);
    pipeline::Provenance pf;
    pf.stage = "render";
    pf.schema_version = kFramesSchema;
    pf.config_json = Json{{"imported_from", dir}}.dump();
    pf.inputs["graph.json"] = pipeline::HashHex(h);
    if (has_images) {
      pipeline::ArtifactWriter fw;
      if (!(s = fw.Open(w.frames(name), pf)).ok()) return fail(s);
      if (!(s = imp.WriteFrames(&fw.file(), has_depth, &d.image_width, &d.image_height)).ok()) return fail(s);
      if (!(s = fw.Commit()).ok()) return fail(s);
    }
    for (const char* fm : {"resnet18_featuremap.hdf5", "zsnav_featuremap.hdf5"}) {
      if (!fs::exists(dir + "/" + fm)) continue;
      pipeline::Provenance pe = pf;
      pe.stage = "features";
      pe.schema_version = kFeaturesSchema;
      pipeline::ArtifactWriter ew;
      if (!(s = ew.Open(FeaturesPath(partial, name), pe)).ok()) return fail(s);
      if (!(s = imp.WriteFeatures(&ew.file(), dir + "/" + fm)).ok()) return fail(s);
      if (!(s = ew.Commit()).ok()) return fail(s);
      break;
    }
    pipeline::Provenance pg = pf;
    pg.stage = "graph";
    pg.schema_version = kGraphSchema;
    pipeline::ArtifactWriter gw;
    if (!(s = gw.Open(w.graph(name), pg)).ok()) return fail(s);
    if (!(s = data::WriteNavData(&gw.file(), d)).ok()) return fail(s);
    if (!(s = gw.Commit()).ok()) return fail(s);
  }
  bool skipped = false;
  Status s = RunEpisodesStage(partial, cfg, {}, &skipped);
  if (!s.ok()) return fail(s);
  std::string lost = "scene geometry, instance masks (per-pixel instance ids), the source's visibility thresholds";
  if (!all_images) lost += ", images (some scenes)";
  if (!all_depth) lost += ", depth (some scenes)";
  if (!all_meta) lost += ", object distances and boxes (no metadata.json)";
  if (not_recovered)
    *not_recovered = "not recoverable from AI2-THOR offline data: " + lost +
                     "; the stages scenes, render and graph refuse this world";
  Status moved = pipeline::ReplaceDir(partial, world_dir);
  if (!moved.ok()) fs::remove_all(partial, ec);
  return moved;
}

}  // namespace zsnav::stages
