// The uoi-buffers stage's artifact per navigation scene
// (uoi_buffers/<scene>.h5, schema 1; stages/pretrain/uoi_buffers_stage.h):
//   classes  int32 (U)        the split's unlabeled classes (catalog ids)
//   kinds    int32 (U)        1 unknown, 2 unseen
//   cls      float32 (S, U)   the CLS probability of class u at state s
//   ft       float (S, U·F)   f_t of class u at [u·F, (u+1)·F) (float16 optional)
// Attributes: cls_source (uoi | ground_truth), feature (F), kept_epoch.
#pragma once

#include <string>
#include <vector>

#include "pipeline/h5.h"

namespace zsnav::data {

struct UoiBuffers {
  std::vector<int32_t> classes, kinds;
  int states = 0, feature = 0;
  std::vector<float> cls, ft;  // (S, U), (S, U·F); ft empty when not read
  std::string cls_source;      // uoi | ground_truth
  int columns() const { return int(classes.size()); }
  int Column(int class_id) const;  // -1 when the class is not in the buffers
};

// vectors = false leaves `ft` unread (its shape is still checked): a
// streaming reader reads its rows per state.
pipeline::StatusOr<UoiBuffers> ReadUoiBuffers(const pipeline::H5File& f, bool vectors = true);

}  // namespace zsnav::data
