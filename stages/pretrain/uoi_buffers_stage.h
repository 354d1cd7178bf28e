// The uoi-buffers stage (issue 28 item 7), per navigation scene:
//
//   uoi.h5 + tfg_images.h5 + features/<scene>.h5 (+ graph/<scene>.h5) -> uoi_buffers/<scene>.h5
//
// For each state and each unlabeled class of the scene's split (training
// scenes: the unknown classes; val and test: unknown, then unseen, catalog
// order), the UOI's CLS probability and f_t, one class at a time (N = 1)
// with the class's mean generated map g_t: `classes` int32 (U), `kinds`
// int32 (U; 1 unknown, 2 unseen), `cls` float32 (S, U), `ft` float32 or
// float16 like the maps (S, U·F) (data/store/uoi_buffers.h reads it). With UoiSettings::ground_truth_cls the
// CLS is 1 where an instance of the class is visible (the success rule) and
// 0 elsewhere; the root attribute `cls_source` says "uoi" or "ground_truth".
// The ground-truth buffers live beside the UOI's, in uoi_buffers_gt/, so
// one world evaluates an agent both ways (supplementary Table 2).
#pragma once

#include <string>
#include <vector>

#include "data/store/uoi_buffers.h"
#include "stages/pretrain/uoi_stage.h"

namespace zsnav::stages {

constexpr int64_t kUoiBuffersSchema = 1;

std::string UoiBuffersPath(const std::string& dir, const std::string& scene, bool ground_truth_cls = false);

// Refuses a perception-only scene (no graph, no episodes).
Status RunUoiBuffersStage(const std::string& dir, const data::WorldConfig& cfg, const data::SceneSpec& spec,
                          const UoiSettings& us, const StageOptions& opt, bool* skipped);

}  // namespace zsnav::stages
