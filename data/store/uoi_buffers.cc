#include "data/store/uoi_buffers.h"

namespace zsnav::data {

int UoiBuffers::Column(int class_id) const {
  for (size_t u = 0; u < classes.size(); ++u)
    if (classes[u] == class_id) return int(u);
  return -1;
}

pipeline::StatusOr<UoiBuffers> ReadUoiBuffers(const pipeline::H5File& f, bool vectors) {
  UoiBuffers b;
  pipeline::Dims d;
  ZSNAV_RETURN_IF_ERROR(f.Read("/classes", &b.classes));
  const long long U = (long long)b.classes.size();
  ZSNAV_RETURN_IF_ERROR(f.Read("/kinds", &b.kinds, nullptr, {U}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/cls", &b.cls, &d, {-1, U}));
  b.states = int(d[0]);
  auto feature = f.GetAttrInt("/", "feature");
  if (!feature.ok()) return feature.status();
  b.feature = int(feature.value());
  auto shape = f.Shape<float>("/ft");
  if (!shape.ok()) return shape.status();
  ZSNAV_RETURN_IF_ERROR(f.CheckShape("/ft", shape.value(), {b.states, U * b.feature}));
  if (vectors) ZSNAV_RETURN_IF_ERROR(f.Read("/ft", &b.ft, nullptr, {b.states, U * b.feature}));
  auto src = f.GetAttrString("/", "cls_source");
  if (!src.ok()) return src.status();
  b.cls_source = src.value();
  return b;
}

}  // namespace zsnav::data
