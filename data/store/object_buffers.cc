#include "data/store/object_buffers.h"

#include <cmath>

namespace zsnav::data {

using pipeline::Dims;
using pipeline::Status;

void ObjectBuffers::Dense(int state, DenseObjects* out) const {
  const size_t K = size_t(classes), d = size_t(dim), C = size_t(app_dim);
  out->feature.assign(K * d, 0.f);
  out->box.assign(K * 4, 0.f);
  out->score.assign(K, 0.f);
  out->position.assign(K * 3, 0.f);
  out->appearance.assign(K * C, 0.f);
  out->present.assign(K, 0);
  for (int r = offsets[size_t(state)]; r < offsets[size_t(state) + 1]; ++r) {
    const size_t c = size_t(cls[size_t(r)]), rr = size_t(r);
    out->present[c] = 1;
    out->score[c] = score[rr];
    for (size_t k = 0; k < 4; ++k) out->box[c * 4 + k] = box[rr * 4 + k];
    for (size_t k = 0; k < 3; ++k) out->position[c * 3 + k] = position[rr * 3 + k];
    for (size_t k = 0; k < d; ++k) out->feature[c * d + k] = feature[rr * d + k];
    for (size_t k = 0; k < C; ++k) out->appearance[c * C + k] = appearance[rr * C + k];
  }
}

Status WriteObjectBuffers(pipeline::H5File* f, const ObjectBuffers& b, bool float16) {
  const hsize_t S = hsize_t(b.num_states()), N = hsize_t(b.rows());
  ZSNAV_RETURN_IF_ERROR(f->Write("/pose", Dims{S, 4}, b.pose.data()));
  ZSNAV_RETURN_IF_ERROR(f->Write("/offsets", b.offsets));
  ZSNAV_RETURN_IF_ERROR(f->Write("/cls", b.cls));
  ZSNAV_RETURN_IF_ERROR(f->Write("/query", b.query));
  ZSNAV_RETURN_IF_ERROR(f->Write("/score", b.score));
  ZSNAV_RETURN_IF_ERROR(f->Write("/box", Dims{N, 4}, b.box.data()));
  pipeline::DatasetOptions o;
  o.float16 = float16;
  ZSNAV_RETURN_IF_ERROR(f->Write("/feature", Dims{N, hsize_t(b.dim)}, b.feature.data(), o));
  ZSNAV_RETURN_IF_ERROR(f->Write("/appearance", Dims{N, hsize_t(b.app_dim)}, b.appearance.data(), o));
  ZSNAV_RETURN_IF_ERROR(f->Write("/position", Dims{N, 3}, b.position.data()));
  ZSNAV_RETURN_IF_ERROR(f->Write("/distance", b.distance));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "classes", int64_t{b.classes}));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "dim", int64_t{b.dim}));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "app_dim", int64_t{b.app_dim}));
  ZSNAV_RETURN_IF_ERROR(f->SetAttr("/", "present_threshold", b.present_threshold));
  return Status::Ok();
}

pipeline::StatusOr<ObjectBuffers> ReadObjectBuffers(const pipeline::H5File& f, bool vectors) {
  ObjectBuffers b;
  auto K = f.GetAttrInt("/", "classes");
  auto d = f.GetAttrInt("/", "dim");
  auto C = f.GetAttrInt("/", "app_dim");
  auto t = f.GetAttrDouble("/", "present_threshold");
  for (const Status* s : {&K.status(), &d.status(), &C.status(), &t.status()})
    if (!s->ok()) return *s;
  b.classes = int(K.value()), b.dim = int(d.value()), b.app_dim = int(C.value()), b.present_threshold = t.value();
  Dims dims;
  ZSNAV_RETURN_IF_ERROR(f.Read("/pose", &b.pose, &dims, {-1, 4}));
  const long long S = static_cast<long long>(dims[0]);
  ZSNAV_RETURN_IF_ERROR(f.Read("/offsets", &b.offsets, &dims, {S + 1}));
  const long long N = b.offsets.back();
  ZSNAV_RETURN_IF_ERROR(f.Read("/cls", &b.cls, &dims, {N}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/query", &b.query, &dims, {N}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/score", &b.score, &dims, {N}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/box", &b.box, &dims, {N, 4}));
  if (vectors) {
    ZSNAV_RETURN_IF_ERROR(f.Read("/feature", &b.feature, &dims, {N, b.dim}));
    ZSNAV_RETURN_IF_ERROR(f.Read("/appearance", &b.appearance, &dims, {N, b.app_dim}));
  } else {
    for (const auto& [name, cols] :
         {std::pair<const char*, long long>{"/feature", b.dim}, {"/appearance", b.app_dim}}) {
      auto shape = f.Shape<float>(name);
      if (!shape.ok()) return shape.status();
      ZSNAV_RETURN_IF_ERROR(f.CheckShape(name, shape.value(), {N, cols}));
    }
  }
  ZSNAV_RETURN_IF_ERROR(f.Read("/position", &b.position, &dims, {N, 3}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/distance", &b.distance, &dims, {N}));
  for (long long s = 0; s < S; ++s)
    if (b.offsets[size_t(s)] > b.offsets[size_t(s) + 1])
      return Status::DataError(f.path() + ": /offsets: expected non-decreasing, found a decrease at state " +
                               std::to_string(s));
  for (int32_t c : b.cls)
    if (c < 0 || c >= b.classes)
      return Status::DataError(f.path() + ": /cls: expected 0.." + std::to_string(b.classes - 1) + ", found " +
                               std::to_string(c));
  return b;
}

namespace {
constexpr double kDeg = M_PI / 180.0;
}

std::array<float, 6> DatCoordinates(const AgentPose& seen, const AgentPose& now) {
  const double dy = (seen.yaw_deg - now.yaw_deg) * kDeg, dh = (seen.horizon_deg - now.horizon_deg) * kDeg;
  return {seen.x - now.x, seen.z - now.z, float(std::sin(dy)), float(std::cos(dy)), float(std::sin(dh)),
          float(std::cos(dh))};
}

std::array<float, 6> DepthCoordinates(const float o[3], const AgentPose& now, float camera_height) {
  const double dx = o[0] - now.x, dz = o[2] - now.z;
  const double bearing = std::atan2(dx, dz) - now.yaw_deg * kDeg;
  const double elev = std::atan2(camera_height - o[1], std::hypot(dx, dz)) - now.horizon_deg * kDeg;
  return {float(dx), float(dz), float(std::sin(bearing)), float(std::cos(bearing)), float(std::sin(elev)),
          float(std::cos(elev))};
}

}  // namespace zsnav::data
