// libFuzzer target: every settings parser and the catalog on hostile JSON.
// Each must return a Status (never throw, crash or hang) whatever the text.
#include <cstddef>
#include <cstdint>
#include <string>

#include "data/catalog/catalog.h"
#include "data/world/world_config.h"
#include "pipeline/json_config.h"
#include "stages/nav/train_settings.h"
#include "stages/perception/perception_settings.h"
#include "stages/pretrain/crops_stage.h"
#include "stages/pretrain/tfg_stage.h"
#include "stages/pretrain/uoi_stage.h"

using namespace zsnav;

template <typename T>
void Merge(T s, const pipeline::Json& j) {
  if (s.MergeJson(j, "fuzz.json").ok()) (void)s.ToJson();
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  const pipeline::Json j = pipeline::Json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return 0;
  for (const char* profile : {"tiny", "default"}) {
    auto w = data::WorldConfig::ForProfile("thor", profile);
    if (w.ok()) Merge(w.value(), j);
    Merge(stages::CropsSettings::ForProfile(profile), j);
    Merge(stages::TfgSettings::ForProfile(profile), j);
    Merge(stages::UoiSettings::ForProfile(profile), j);
  }
  Merge(stages::BackboneSettings{}, j);
  Merge(stages::DetectorSettings{}, j);
  Merge(stages::TrainSettings{}, j);
  (void)data::Catalog::FromJson(j, "fuzz.json");
  return 0;
}
