#include "data/store/frames.h"

namespace zsnav::data {

using pipeline::Dims;
using pipeline::Status;

Status WriteFrameStats(pipeline::H5File* f, const FrameStats& s) {
  ZSNAV_RETURN_IF_ERROR(f->Write("/grid", Dims{5}, s.grid));
  ZSNAV_RETURN_IF_ERROR(f->Write("/states", Dims{static_cast<hsize_t>(s.num_states()), 4}, s.states.data()));
  ZSNAV_RETURN_IF_ERROR(f->Write("/inst_offsets", s.inst_offsets));
  ZSNAV_RETURN_IF_ERROR(f->Write("/inst_ids", s.inst_ids));
  ZSNAV_RETURN_IF_ERROR(f->Write("/inst_pixels", s.inst_pixels));
  ZSNAV_RETURN_IF_ERROR(f->Write("/inst_min_dist", s.inst_min_dist));
  ZSNAV_RETURN_IF_ERROR(f->Write("/inst_bbox", Dims{s.inst_ids.size(), 4}, s.inst_bbox.data()));
  return Status::Ok();
}

pipeline::StatusOr<FrameStats> ReadFrameStats(const pipeline::H5File& f) {
  FrameStats s;
  std::vector<double> grid;
  Dims d;
  ZSNAV_RETURN_IF_ERROR(f.Read("/grid", &grid, &d, {5}));
  for (int k = 0; k < 5; ++k) s.grid[k] = grid[size_t(k)];
  ZSNAV_RETURN_IF_ERROR(f.Read("/states", &s.states, &d, {-1, 4}));
  const long long S = static_cast<long long>(d[0]);
  ZSNAV_RETURN_IF_ERROR(f.Read("/inst_offsets", &s.inst_offsets, &d, {S + 1}));
  const long long K = s.inst_offsets.back();
  ZSNAV_RETURN_IF_ERROR(f.Read("/inst_ids", &s.inst_ids, &d, {K}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/inst_pixels", &s.inst_pixels, &d, {K}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/inst_min_dist", &s.inst_min_dist, &d, {K}));
  ZSNAV_RETURN_IF_ERROR(f.Read("/inst_bbox", &s.inst_bbox, &d, {K, 4}));
  return s;
}

}  // namespace zsnav::data
