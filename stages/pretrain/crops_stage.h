// The crops stage (issue 28 item 1): object crops of KNOWN classes cut from
// the training scenes' frames (navigation training scenes and
// perception-only ones) by their instance masks, for the target feature
// generator (TFG) to learn what each attribute looks like.
//
//   frames/ + scenes/ of the training scenes -> crops.h5, crops/<Class>.png
//
// crops.h5: images uint8 (N, s, s, 3), the instance's pixels on a neutral
// background; class int32 (N) catalog ids; attributes uint8 (N, A);
// source int32 (N, 3) (scene index into the `scenes` attribute, state,
// instance id); pixels int32 (N). One PNG contact sheet per class, for
// people (no stage reads them). Strict zero-shot: only known-class
// instances are cut, and training scenes hold no unseen class.
#pragma once

#include <string>
#include <vector>

#include "data/world/world_config.h"
#include "pipeline/json_config.h"
#include "stages/world/world_stages.h"

namespace zsnav::stages {

constexpr int64_t kCropsSchema = 1;

struct CropsSettings {
  int side = 16;             // crops are side × side
  int min_pixels = 40;       // an instance needs this many visible pixels in the frame
  int max_per_class = 400;   // at most this many crops of a class (a seeded draw among its candidates)
  int background = 128;      // the neutral grey outside the instance's mask
  double margin = 0.1;       // the square around the box grows by this fraction of its side
  int sheet_columns = 16;    // contact sheets: crops per row, at most 8 rows

  static CropsSettings ForProfile(const std::string& profile);
  Status MergeJson(const pipeline::Json& j, const std::string& where);
  pipeline::Json ToJson() const;
  bool Validate(std::string* error) const;
};
inline CropsSettings CropsFor(const data::WorldConfig& cfg) { return CropsSettings::ForProfile(cfg.profile); }

// Crops cut in memory: N images (side, side, 3) with their class, source
// (scene index into `scenes`, state, instance id) and visible pixels.
struct CropSet {
  std::vector<std::string> scenes;
  std::vector<uint8_t> images;
  std::vector<int32_t> cls, source, pixels;
  size_t size() const { return cls.size(); }
  const uint8_t* image(size_t i, int side) const { return &images[i * size_t(side) * size_t(side) * 3]; }
};
// The crops of instances of `classes` seen with at least min_pixels in the
// frames of split's scenes (training with with_perception: the perception-
// only scenes too), at most max_per_class of each (a draw seeded by
// `tag` and the class), in reading order. The crops stage cuts known
// classes of the training scenes; evaluation cuts any class of val scenes.
Status CutCrops(const std::string& dir, const data::WorldConfig& cfg, const CropsSettings& cs, int split,
                bool with_perception, const std::vector<int>& classes, const std::string& tag,
                pipeline::Progress* progress, CropSet* out);

// A PNG of images (side, side, 3) RGB in rows of `columns` (at most
// max_rows; a null image leaves its cell `background`), written atomically.
Status WriteImageSheet(const std::string& path, const std::vector<const uint8_t*>& images, int side, int columns,
                       int max_rows, int background);

std::string CropsPath(const std::string& dir);
std::string CropSheetPath(const std::string& dir, const std::string& class_name);

Status RunCropsStage(const std::string& dir, const data::WorldConfig& cfg, const CropsSettings& cs,
                     const StageOptions& opt, bool* skipped);

}  // namespace zsnav::stages
