#include "stages/nav/nav_world.h"

#include <algorithm>
#include <cstring>

#include "data/catalog/catalog.h"
#include "data/store/class_prior.h"
#include "pipeline/artifact.h"
#include "stages/perception/perception_common.h"
#include "stages/perception/perception_stages.h"
#include "stages/pretrain/uoi_buffers_stage.h"
#include "stages/pretrain/uoi_stage.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

using pipeline::Json;
using pipeline::Status;

pipeline::StatusOr<ObsStore> ParseObsStore(const std::string& s) {
  if (s == "auto") return ObsStore::kAuto;
  if (s == "memory") return ObsStore::kMemory;
  if (s == "stream") return ObsStore::kStream;
  return Status::InvalidArgument("observation store: expected auto, memory or stream, got '" + s + "'");
}

pipeline::StatusOr<UoiSource> ParseUoiCls(const std::string& s) {
  if (s == "uoi") return UoiSource::kUoi;
  if (s == "ground_truth") return UoiSource::kGroundTruth;
  return Status::InvalidArgument("--uoi-cls: expected uoi or ground_truth, got '" + s + "'");
}

struct NavReader::Open {
  pipeline::H5File features, buffers, uoi;
  pipeline::H5Rows maps, feature, ft;
};

NavReader::NavReader(const NavWorld* world) : world_(world), open_(world->names.size()) {}
NavReader::~NavReader() = default;
NavReader::NavReader(NavReader&&) noexcept = default;
NavReader& NavReader::operator=(NavReader&&) noexcept = default;

Status NavReader::Opened(int scene, Open** out) {
  auto& o = open_[size_t(scene)];
  if (!o) {
    auto n = std::make_unique<Open>();
    auto ff = pipeline::H5File::Open(world_->feature_paths[size_t(scene)]);
    if (!ff.ok()) return ff.status();
    n->features = ff.take();
    auto fb = pipeline::H5File::Open(world_->buffer_paths[size_t(scene)]);
    if (!fb.ok()) return fb.status();
    n->buffers = fb.take();
    auto m = pipeline::H5Rows::Open(n->features, "/features");
    if (!m.ok()) return m.status();
    n->maps = m.take();
    auto f = pipeline::H5Rows::Open(n->buffers, "/feature");
    if (!f.ok()) return f.status();
    n->feature = f.take();
    if (!world_->uoi_paths.empty() && !world_->uoi_paths[size_t(scene)].empty()) {
      auto fu = pipeline::H5File::Open(world_->uoi_paths[size_t(scene)]);
      if (!fu.ok()) return fu.status();
      n->uoi = fu.take();
      auto ft = pipeline::H5Rows::Open(n->uoi, "/ft");
      if (!ft.ok()) return ft.status();
      n->ft = ft.take();
    }
    o = std::move(n);
  }
  *out = o.get();
  return Status::Ok();
}

Status NavReader::FillMap(int scene, int state, float* out) {
  if (!world_->streamed) {
    const auto& m = world_->maps[size_t(scene)];
    std::memcpy(out, m.row(state).data(), sizeof(float) * size_t(m.cols()));
    return Status::Ok();
  }
  Open* o = nullptr;
  ZSNAV_RETURN_IF_ERROR(Opened(scene, &o));
  return o->maps.Read(hsize_t(state), 1, out);
}

Status NavReader::FillDetections(int scene, int state, float* out) {
  const NavWorld& w = *world_;
  const data::ObjectBuffers& b = w.objects[size_t(scene)];
  const int row = w.det_dim + 5, r0 = b.offsets[size_t(state)], r1 = b.offsets[size_t(state) + 1];
  const float* feature = nullptr;  // rows r0..r1 of the detector features
  if (w.streamed) {
    Open* o = nullptr;
    ZSNAV_RETURN_IF_ERROR(Opened(scene, &o));
    rows_.resize(size_t(r1 - r0) * size_t(w.det_dim));
    ZSNAV_RETURN_IF_ERROR(o->feature.Read(hsize_t(r0), hsize_t(r1 - r0), rows_.data()));
    feature = rows_.data();
  } else if (r1 > r0) {
    feature = b.feature.data() + size_t(r0) * size_t(w.det_dim);
  }
  std::fill(out, out + size_t(w.classes) * size_t(row), 0.0f);
  for (int r = r0; r < r1; ++r) {
    float* o = out + size_t(b.cls[size_t(r)]) * size_t(row);
    std::memcpy(o, feature + size_t(r - r0) * size_t(w.det_dim), sizeof(float) * size_t(w.det_dim));
    std::memcpy(o + w.det_dim, &b.box[size_t(r) * 4], sizeof(float) * 4);
    o[w.det_dim + 4] = b.score[size_t(r)];
  }
  return Status::Ok();
}

Status NavReader::FillUoi(int scene, int state, int class_id, float* cls, float* ft) {
  const NavWorld& w = *world_;
  if (w.uoi_dim == 0 || w.uoi[size_t(scene)].states == 0)
    return Status::NotFound(w.dir + ": the navigation world was loaded without the UOI buffers of " +
                            w.names[size_t(scene)]);
  const data::UoiBuffers& b = w.uoi[size_t(scene)];
  const int u = b.Column(class_id), U = b.columns(), F = w.uoi_dim;
  if (u < 0)
    return Status::NotFound(w.uoi_paths[size_t(scene)] + ": no column for class " + std::to_string(class_id));
  *cls = b.cls[size_t(state) * size_t(U) + size_t(u)];
  if (!w.streamed) {
    std::memcpy(ft, &b.ft[(size_t(state) * size_t(U) + size_t(u)) * size_t(F)], sizeof(float) * size_t(F));
    return Status::Ok();
  }
  Open* o = nullptr;
  ZSNAV_RETURN_IF_ERROR(Opened(scene, &o));
  rows_.resize(size_t(U) * size_t(F));
  ZSNAV_RETURN_IF_ERROR(o->ft.Read(hsize_t(state), 1, rows_.data()));
  std::memcpy(ft, &rows_[size_t(u) * size_t(F)], sizeof(float) * size_t(F));
  return Status::Ok();
}

std::string NavWorld::PerceptionMismatch(const std::string& file, const std::string& backbone,
                                         const std::string& detector, const std::string& uoi) const {
  if (backbone != backbone_fingerprint || detector != detector_fingerprint)
    return file + ": trained on backbone " + backbone + " / detector " + detector + ", but the world " + dir +
           " has backbone " + backbone_fingerprint + " / detector " + detector_fingerprint;
  if (!uoi_fingerprint.empty() && uoi != uoi_fingerprint)
    return file + ": trained on the UOI buffers of uoi " + (uoi.empty() ? "(none)" : uoi) + ", but the world " + dir +
           " has uoi " + uoi_fingerprint;
  return "";
}

models::NavShape NavWorld::shape() const {
  models::NavShape s;
  s.channels = channels, s.side = side, s.classes = classes, s.attributes = attributes, s.det_dim = det_dim;
  return s;
}

pipeline::StatusOr<NavWorld> LoadNavWorld(const std::string& dir, const std::vector<std::string>& names,
                                          const std::vector<bool>& perceive, ObsStore store, UoiSource uoi) {
  auto cfg = LoadWorld(dir);
  if (!cfg.ok()) return cfg.status();
  const data::Catalog& cat = data::Catalog::Embedded();
  NavWorld w;
  w.dir = dir;
  w.max_steps_train = cfg.value().max_steps_train;
  w.names = names;
  w.known = cat.Targets(cfg.value().family, data::TargetKind::kKnown);
  w.classes = int(w.known.size());
  w.attributes = cat.num_attributes();
  // Target indicators: known classes by their index, every other target
  // class in the "unlabeled" slot; attributes appended.
  w.target.resize(cat.classes().size());
  for (int kind = 0; kind < 3; ++kind)
    for (int id : cat.Targets(cfg.value().family, data::TargetKind(kind))) {
      std::vector<float> v(size_t(w.target_dim()), 0.0f);
      const auto it = std::find(w.known.begin(), w.known.end(), id);
      v[size_t(kind == 0 ? int(it - w.known.begin()) : w.classes)] = 1.0f;
      for (int a = 0; a < w.attributes; ++a) v[size_t(w.classes + 1 + a)] = cat.cls(id).Has(a) ? 1.0f : 0.0f;
      w.target[size_t(id)] = std::move(v);
    }
  WorldPaths paths{dir};
  bool any = std::find(perceive.begin(), perceive.end(), true) != perceive.end();
  if (any) {
    if (pipeline::FileExists(BackbonePath(dir))) {
      auto bi = pipeline::CheckArtifact(BackbonePath(dir), "backbone", kBackboneSchema);
      if (!bi.ok()) return bi.status();
      w.backbone_fingerprint = bi.value().fingerprint;
    }
    auto di = pipeline::CheckArtifact(DetectorPath(dir), "detector", kDetectorSchema);
    if (!di.ok())
      return Status::NotFound(di.status().ToString() +
                              ". Hint: a learned agent needs the perception stages: make perception WORLD=" + dir);
    w.detector_fingerprint = di.value().fingerprint;
  }
  w.maps.resize(names.size());
  w.objects.resize(names.size());
  w.feature_paths.resize(names.size()), w.buffer_paths.resize(names.size());
  for (size_t i = 0; i < names.size(); ++i) {
    auto gi = pipeline::CheckArtifact(paths.graph(names[i]), "graph", kGraphSchema);
    if (!gi.ok()) return gi.status();
    auto gf = pipeline::H5File::Open(paths.graph(names[i]));
    if (!gf.ok()) return gf.status();
    auto d = data::ReadNavData(gf.value());
    if (!d.ok()) return d.status();
    w.scenes.push_back(d.take());
    if (!perceive[i]) continue;
    const int S = w.scenes.back().num_states();
    auto ff = OpenFeatures(dir, names[i]);
    if (!ff.ok()) return ff.status();
    const pipeline::H5File& f = ff.value().file;
    auto c = f.GetAttrInt("/", "channels");
    auto side = f.GetAttrInt("/", "map_side");
    if (!c.ok()) return c.status();
    if (!side.ok()) return side.status();
    if (w.channels == 0) w.channels = int(c.value()), w.side = int(side.value());
    if (c.value() != w.channels || side.value() != w.side)
      return Status::DataError(f.path() + ": channels/map_side " + std::to_string(c.value()) + "/" +
                               std::to_string(side.value()) + ", other scenes have " + std::to_string(w.channels) +
                               "/" + std::to_string(w.side));
    const long long dim = (long long)w.channels * w.side * w.side;
    auto shape = f.Shape<float>("/features");
    if (!shape.ok()) return shape.status();
    ZSNAV_RETURN_IF_ERROR(f.CheckShape("/features", shape.value(), {S, dim}));
    auto bh = OpenDerived(BuffersPath(dir, names[i]), "buffers", kBuffersSchema, DetectorPath(dir), "detector",
                          kDetectorSchema);
    if (!bh.ok()) return bh.status();
    auto ob = data::ReadObjectBuffers(bh.value().file, /*vectors=*/false);
    if (!ob.ok()) return ob.status();
    const data::ObjectBuffers& b = ob.value();
    if (b.num_states() != S || b.classes != w.classes)
      return Status::DataError(bh.value().file.path() + ": " + std::to_string(b.num_states()) + " states and " +
                               std::to_string(b.classes) + " classes, expected " + std::to_string(S) + " and " +
                               std::to_string(w.classes) + " (the graph's states, the family's known classes)");
    if (w.det_dim == 0) w.det_dim = b.dim;
    if (b.dim != w.det_dim)
      return Status::DataError(bh.value().file.path() + ": dim " + std::to_string(b.dim) + ", other scenes have " +
                               std::to_string(w.det_dim));
    w.objects[i] = ob.take();
    w.objects[i].query.clear(), w.objects[i].position.clear(), w.objects[i].distance.clear();
    w.objects[i].query.shrink_to_fit(), w.objects[i].position.shrink_to_fit(), w.objects[i].distance.shrink_to_fit();
    w.feature_paths[i] = f.path(), w.buffer_paths[i] = bh.value().file.path();
    const data::ObjectBuffers& kept = w.objects[i];
    const int64_t vectors = 4 * (int64_t(S) * dim + int64_t(kept.rows()) * w.det_dim);
    w.stream_bytes += vectors;
    w.memory_bytes += vectors + 4 * int64_t(kept.pose.size() + kept.offsets.size() + kept.rows() * 6);
    if (uoi == UoiSource::kNone) continue;
    w.uoi.resize(names.size()), w.uoi_paths.resize(names.size());
    const bool gt = uoi == UoiSource::kGroundTruth;
    const std::string up = UoiBuffersPath(dir, names[i], gt);
    if (!pipeline::FileExists(up))
      return Status::NotFound(up + ": missing. Hint: an agent of unlabeled objects needs the pretraining stages: " +
                              std::string(gt ? "make pretrain-gt WORLD=" : "make pretrain WORLD=") + dir);
    if (w.uoi_fingerprint.empty()) {
      auto ui = pipeline::CheckArtifact(UoiPath(dir), "uoi", kUoiSchema);
      if (!ui.ok()) return ui.status();
      w.uoi_fingerprint = ui.value().fingerprint;
    }
    auto ud = OpenDerived(up, "uoi-buffers", kUoiBuffersSchema, UoiPath(dir), "uoi", kUoiSchema);
    if (!ud.ok()) return ud.status();
    const pipeline::H5File* uf = &ud.value().file;
    auto ub = data::ReadUoiBuffers(*uf, /*vectors=*/false);
    if (!ub.ok()) return ub.status();
    if (ub.value().cls_source != (gt ? "ground_truth" : "uoi"))
      return Status::DataError(up + ": cls_source: expected '" + std::string(gt ? "ground_truth" : "uoi") +
                               "', found '" + ub.value().cls_source + "'");
    if (ub.value().states != S)
      return Status::DataError(up + ": " + std::to_string(ub.value().states) + " states, expected " +
                               std::to_string(S) + " (the graph's)");
    if (w.uoi_dim == 0) w.uoi_dim = ub.value().feature;
    if (ub.value().feature != w.uoi_dim)
      return Status::DataError(up + ": feature " + std::to_string(ub.value().feature) + ", other scenes have " +
                               std::to_string(w.uoi_dim));
    w.uoi[i] = ub.take();
    w.uoi_paths[i] = up;
    const int64_t ft = 4 * int64_t(S) * w.uoi[i].columns() * w.uoi_dim;
    w.stream_bytes += ft;
    w.memory_bytes += ft + 4 * int64_t(w.uoi[i].cls.size());
  }
  w.streamed = store == ObsStore::kStream || (store == ObsStore::kAuto && w.memory_bytes > kStreamAboveBytes);
  if (w.streamed) {
    w.memory_bytes -= w.stream_bytes;
    return w;
  }
  // In memory: the maps and the detector features, scene by scene.
  for (size_t i = 0; i < names.size(); ++i) {
    if (!perceive[i]) continue;
    auto ff = pipeline::H5File::Open(w.feature_paths[i]);
    if (!ff.ok()) return ff.status();
    std::vector<float> v;
    const long long S = w.scenes[i].num_states(), dim = (long long)w.channels * w.side * w.side;
    ZSNAV_RETURN_IF_ERROR(ff.value().Read("/features", &v, nullptr, {S, dim}));
    w.maps[i] = Eigen::Map<models::Mat<float>>(v.data(), S, dim);
    auto fb = pipeline::H5File::Open(w.buffer_paths[i]);
    if (!fb.ok()) return fb.status();
    ZSNAV_RETURN_IF_ERROR(
        fb.value().Read("/feature", &w.objects[i].feature, nullptr, {w.objects[i].rows(), w.det_dim}));
    if (w.uoi_dim == 0) continue;
    auto fu = pipeline::H5File::Open(w.uoi_paths[i]);
    if (!fu.ok()) return fu.status();
    const long long U = w.uoi[i].columns();
    ZSNAV_RETURN_IF_ERROR(fu.value().Read("/ft", &w.uoi[i].ft, nullptr, {S, U * w.uoi_dim}));
  }
  return w;
}

pipeline::StatusOr<NavWorld> LoadNavSplit(const std::string& dir, int split, bool perceive, ObsStore store,
                                          UoiSource uoi) {
  auto cfg = LoadWorld(dir);
  if (!cfg.ok()) return cfg.status();
  std::vector<std::string> names;
  for (const auto& s : data::ListScenes(cfg.value()))
    if (s.split == split) names.push_back(s.name);
  if (names.empty())
    return Status::NotFound(dir + ": no scene of split " + std::string(data::kSplits[split]));
  return LoadNavWorld(dir, names, std::vector<bool>(names.size(), perceive), store, uoi);
}

bool NavWorld::IsKnown(int class_id) const {
  for (int k : known)
    if (k == class_id) return true;
  return false;
}

void ObsBatch::Resize(int B, const models::NavShape& shape, const models::NavNeeds& n) {
  needs = n;
  maps.resize(B, shape.map_dim()), target.resize(B, shape.target_dim()), det.resize(B, shape.det_input());
  prev.resize(B, models::kNumActions);
  uoi.resize(n.uoi ? B : 0, 1 + shape.det_dim), pose.resize(n.pose ? B : 0, 4);
}

models::NavObs ObsBatch::obs() const {
  return {&maps, &target, &det, &prev, needs.uoi ? &uoi : nullptr, needs.pose ? &pose : nullptr};
}

Status ObsBatch::Fill(NavReader* reader, const NavWorld& world, int n, int scene, int state, int target_class,
                      int prev_action) {
  ZSNAV_RETURN_IF_ERROR(reader->FillMap(scene, state, maps.row(n).data()));
  ZSNAV_RETURN_IF_ERROR(reader->FillDetections(scene, state, det.row(n).data()));
  const auto& t = world.Target(target_class);
  std::memcpy(target.row(n).data(), t.data(), sizeof(float) * t.size());
  prev.row(n).setZero();
  if (prev_action >= 0) prev(n, prev_action) = 1.0f;
  if (needs.uoi) {
    if (world.uoi_dim + 1 != uoi.cols())
      return Status::DataError(world.dir + ": the UOI's f_t is " + std::to_string(world.uoi_dim) +
                               " wide, the net expects the detector's width " + std::to_string(uoi.cols() - 1));
    uoi.row(n).setZero();
    if (!world.IsKnown(target_class))
      ZSNAV_RETURN_IF_ERROR(reader->FillUoi(scene, state, target_class, &uoi(n, 0), uoi.row(n).data() + 1));
  }
  if (needs.pose) {
    const float* p = &world.objects[size_t(scene)].pose[size_t(state) * 4];
    for (int k = 0; k < 4; ++k) pose(n, k) = p[k];
  }
  return Status::Ok();
}

std::vector<float> NavWorld::Attributes(int class_id) const {
  const std::vector<float>& t = target[size_t(class_id)];
  if (t.size() != size_t(target_dim())) return {};
  return std::vector<float>(t.end() - attributes, t.end());
}

std::vector<std::vector<float>> NavWorld::AllAttributes() const {
  std::vector<std::vector<float>> out;
  for (size_t c = 0; c < target.size(); ++c) out.push_back(Attributes(int(c)));
  return out;
}

pipeline::StatusOr<std::unique_ptr<models::NavNet>> MakeNavNet(const models::NavNetEntry& entry, Json settings,
                                                               const NavWorld& world, pipeline::Rng* init,
                                                               const std::string& where) {
  if (entry.needs.class_prior && settings.is_object()) {
    if (settings.contains("prior"))
      return Status::InvalidArgument(where + ": 'prior' is the training scenes' co-visibility, not a setting");
    auto p = data::BuildClassPrior(world.scenes);
    if (!p.ok()) return p.status().WithContext(world.dir);
    Json attrs = Json::array();
    for (int c : p.value().classes) attrs.push_back(world.Attributes(c));
    settings["prior"] = {{"classes", p.value().classes}, {"attributes", attrs}, {"seen", p.value().seen},
                         {"co", p.value().co}};
  }
  return entry.make(settings, world.shape(), init, where);
}

models::NavPretrainData KnownClassFrames(const NavWorld& world) {
  models::NavPretrainData out;
  std::vector<std::vector<float>> feats, attrs;
  NavReader reader(&world);
  std::vector<float> map(size_t(world.channels) * size_t(world.side * world.side));
  const int P = world.side * world.side;
  for (size_t k = 0; k < world.scenes.size(); ++k) {
    if (!world.perceived(int(k))) continue;
    const data::NavData& d = world.scenes[k];
    if (d.visible15_offsets.size() != size_t(d.num_states()) + 1) continue;  // no visibility lists
    for (int s = 0; s < d.num_states(); ++s) {
      std::vector<int> classes;
      for (int32_t v = d.visible15_offsets[size_t(s)]; v < d.visible15_offsets[size_t(s) + 1]; ++v) {
        const int c = d.instance_class[size_t(d.visible15_instances[size_t(v)])];
        if (c >= 0 && world.IsKnown(c) && std::find(classes.begin(), classes.end(), c) == classes.end())
          classes.push_back(c);
      }
      if (classes.empty() || !reader.FillMap(int(k), s, map.data()).ok()) continue;
      std::vector<float> pooled(size_t(world.channels));
      for (int ch = 0; ch < world.channels; ++ch) {
        double sum = 0;
        for (int p = 0; p < P; ++p) sum += map[size_t(ch * P + p)];
        pooled[size_t(ch)] = float(sum / P);
      }
      for (int c : classes) feats.push_back(pooled), attrs.push_back(world.Attributes(c)), out.classes.push_back(c);
    }
  }
  out.features.resize(Eigen::Index(feats.size()), world.channels);
  out.attributes.resize(Eigen::Index(attrs.size()), world.attributes);
  for (size_t i = 0; i < feats.size(); ++i) {
    out.features.row(Eigen::Index(i)) = Eigen::Map<const models::Vec<float>>(feats[i].data(), world.channels);
    out.attributes.row(Eigen::Index(i)) = Eigen::Map<const models::Vec<float>>(attrs[i].data(), world.attributes);
  }
  return out;
}

}  // namespace zsnav::stages
