#include "data/world/world_config.h"

#include "pipeline/rng.h"

namespace zsnav::data {

using pipeline::Json;
using pipeline::Status;

int SplitIndex(const std::string& s) {
  for (int i = 0; i < 3; ++i)
    if (s == kSplits[i]) return i;
  return -1;
}

pipeline::StatusOr<WorldConfig> WorldConfig::ForProfile(const std::string& family, const std::string& profile) {
  if (family != "thor" && family != "robothor")
    return Status::InvalidArgument("WorldConfig::ForProfile(): family: expected thor|robothor, got '" + family + "'");
  WorldConfig c;
  c.family = family;
  c.profile = profile;
  bool robo = family == "robothor";
  if (profile == "tiny") {
    c.train_scenes = robo ? 2 : 1, c.val_scenes = 1, c.test_scenes = 1;
    c.room_min = 2.5, c.room_max = 3.0;
    c.rooms_min = 2, c.rooms_max = 2;
    c.image_width = c.image_height = 64;
    c.min_visible_pixels = 3;
    c.episodes_per_room_type = 8;
    c.perception_scenes = 1, c.perception_views = 48;
  } else if (profile == "default") {
    // robothor: RoboTHOR's 60 training apartments (8 -> 16 -> 40 gave test
    // known SR 17.1 -> 18.3 -> 21.9, 2026-12-22-robothor.md) and 5 val ones,
    // so two apartments no longer choose the snapshot (2026-12-24-robothor-60.md).
    c.train_scenes = robo ? 60 : 4, c.val_scenes = robo ? 5 : 2, c.test_scenes = robo ? 3 : 2;
    c.room_min = 3.0, c.room_max = 4.5;
    c.image_width = c.image_height = 96;
    c.min_visible_pixels = 6;
    // The paper's count: with 40, one SR per target kind rested on about
    // 53 episodes and moved by about ±7 points by chance alone.
    c.episodes_per_room_type = 250;
    // Twice the perception-only scenes of before (thor 16 per room type):
    // the detector's val mAP@0.5 0.366 → 0.437 (0.450 → 0.510 over the 14
    // classes with ≥ 50 boxes), backbone and detector on the doubled set;
    // the detector alone on it, over the old backbone, 0.405. 64 per room
    // type gave 0.445 (0.514), within one setting's spread, for twice the
    // frames (2026-12-18, one run each). robothor: 32, since its 40
    // training apartments' full renders join the perception training set
    // (detector val mAP@0.5 0.497 against 0.487 with 8 + 64; the pipeline
    // stays within the hour).
    c.perception_scenes = 32, c.perception_views = 300;
  } else if (profile == "paper") {
    c.train_scenes = robo ? 60 : 20, c.val_scenes = 5, c.test_scenes = robo ? 10 : 5;
    c.room_min = 3.5, c.room_max = 6.5;
    c.rooms_min = 2, c.rooms_max = 4;
    c.image_width = c.image_height = 300;
    c.min_visible_pixels = 40;
    c.gzip_level = 1;
    c.episodes_per_room_type = 250;
  } else if (profile == "imported") {
    // Settings of a world read from AI2-THOR offline data (zsnav import).
  } else {
    return Status::InvalidArgument("WorldConfig::ForProfile(): profile: expected tiny|default|paper, got '" + profile +
                                   "'");
  }
  return c;
}

Status WorldConfig::MergeJson(const Json& j, const std::string& where) {
  pipeline::JsonFields f(j, where);
  f.Get("family", &family);
  f.Get("profile", &profile);
  f.Get("seed", &seed);
  f.Get("train_scenes", &train_scenes);
  f.Get("val_scenes", &val_scenes);
  f.Get("test_scenes", &test_scenes);
  f.Get("perception_scenes", &perception_scenes);
  f.Get("perception_views", &perception_views);
  f.Get("room_min", &room_min);
  f.Get("room_max", &room_max);
  f.Get("rooms_min", &rooms_min);
  f.Get("rooms_max", &rooms_max);
  f.Get("image_width", &image_width);
  f.Get("image_height", &image_height);
  f.Get("fov_deg", &fov_deg);
  f.Get("camera_height", &camera_height);
  f.Get("grid", &grid);
  f.Get("agent_radius", &agent_radius);
  f.Get("visibility_distance", &visibility_distance);
  f.Get("min_visible_pixels", &min_visible_pixels);
  f.Get("gzip_level", &gzip_level);
  f.Get("perception_float16", &perception_float16);
  f.Get("episodes_per_room_type", &episodes_per_room_type);
  f.Get("max_steps_train", &max_steps_train);
  f.Get("max_steps_eval", &max_steps_eval);
  f.Get("max_steps_eval_large", &max_steps_eval_large);
  f.Get("source", &source);
  f.Get("scene_names", &scene_names);
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  std::string err;
  if (!Validate(&err)) return Status::InvalidArgument(where + ": " + err);
  return Status::Ok();
}

Json WorldConfig::ToJson() const {
  return Json{{"family", family},
              {"profile", profile},
              {"seed", seed},
              {"train_scenes", train_scenes},
              {"val_scenes", val_scenes},
              {"test_scenes", test_scenes},
              {"perception_scenes", perception_scenes},
              {"perception_views", perception_views},
              {"room_min", room_min},
              {"room_max", room_max},
              {"rooms_min", rooms_min},
              {"rooms_max", rooms_max},
              {"image_width", image_width},
              {"image_height", image_height},
              {"fov_deg", fov_deg},
              {"camera_height", camera_height},
              {"grid", grid},
              {"agent_radius", agent_radius},
              {"visibility_distance", visibility_distance},
              {"min_visible_pixels", min_visible_pixels},
              {"gzip_level", gzip_level},
              {"perception_float16", perception_float16},
              {"episodes_per_room_type", episodes_per_room_type},
              {"max_steps_train", max_steps_train},
              {"max_steps_eval", max_steps_eval},
              {"max_steps_eval_large", max_steps_eval_large},
              {"source", source},
              {"scene_names", scene_names}};
}

bool WorldConfig::Validate(std::string* e) const {
  auto fail = [&](const std::string& m) {
    *e = m;
    return false;
  };
  if (family != "thor" && family != "robothor") return fail("family: expected thor|robothor, got '" + family + "'");
  bool robo = family == "robothor";
  int max_train = robo ? 60 : 20, max_val = 5, max_test = robo ? 10 : 5;
  if (!scene_names.empty()) {
    for (const auto& n : scene_names) {
      SceneSpec sp;
      if (!SceneSpecFromName(n, &sp)) return fail("scene_names: '" + n + "' is not an AI2-THOR scene name");
    }
  } else if (train_scenes < 1 || train_scenes > max_train)
    return fail("train_scenes: expected 1.." + std::to_string(max_train) + ", got " + std::to_string(train_scenes));
  if (val_scenes < 1 || val_scenes > max_val)
    return fail("val_scenes: expected 1.." + std::to_string(max_val) + ", got " + std::to_string(val_scenes));
  if (test_scenes < 1 || test_scenes > max_test)
    return fail("test_scenes: expected 1.." + std::to_string(max_test) + ", got " + std::to_string(test_scenes));
  if (perception_scenes < 0 || perception_scenes > 100)
    return fail("perception_scenes: expected 0..100, got " + std::to_string(perception_scenes));
  if (perception_views < 1) return fail("perception_views: expected >= 1, got " + std::to_string(perception_views));
  if (!(room_min >= 2.0 && room_max >= room_min && room_max <= 12.0))
    return fail("room_min/room_max: expected 2 <= room_min <= room_max <= 12 metres, got " + std::to_string(room_min) +
                "/" + std::to_string(room_max));
  if (rooms_min < 2 || rooms_max < rooms_min || rooms_max > 4)
    return fail("rooms_min/rooms_max: expected 2 <= min <= max <= 4");
  if (image_width < 16 || image_height < 16 || image_width > 1024 || image_height > 1024)
    return fail("image_width/image_height: expected 16..1024, got " + std::to_string(image_width) + "x" +
                std::to_string(image_height));
  if (!(fov_deg > 10 && fov_deg < 170)) return fail("fov_deg: expected 10..170, got " + std::to_string(fov_deg));
  if (grid != 0.25) return fail("grid: expected 0.25 (the AI2-THOR offline grid), got " + std::to_string(grid));
  if (!(agent_radius >= 0 && agent_radius < 0.5)) return fail("agent_radius: expected 0..0.5 metres");
  if (!(camera_height > 0.3 && camera_height < 2.4)) return fail("camera_height: expected 0.3..2.4 metres");
  if (!(visibility_distance > 0)) return fail("visibility_distance: expected > 0 metres");
  if (min_visible_pixels < 1) return fail("min_visible_pixels: expected >= 1");
  if (gzip_level < 0 || gzip_level > 9) return fail("gzip_level: expected 0..9");
  if (episodes_per_room_type < 1) return fail("episodes_per_room_type: expected >= 1");
  if (max_steps_train < 1 || max_steps_eval < 1 || max_steps_eval_large < max_steps_eval)
    return fail("max_steps_*: expected >= 1 and max_steps_eval_large >= max_steps_eval");
  return true;
}

bool SceneSpecFromName(const std::string& name, SceneSpec* sp) {
  sp->name = name;
  if (name.rfind("FloorPlan_", 0) == 0) {
    sp->room_type = -1;
    if (name.rfind("FloorPlan_Train", 0) == 0)
      sp->split = 0;
    else if (name.rfind("FloorPlan_Val1_", 0) == 0)
      sp->split = 1;
    else if (name.rfind("FloorPlan_Val", 0) == 0)
      sp->split = 2;
    else
      return false;
    return true;
  }
  if (name.rfind("FloorPlan", 0) != 0 || name.size() <= 9) return false;
  for (size_t i = 9; i < name.size(); ++i)
    if (name[i] < '0' || name[i] > '9') return false;
  int n = std::stoi(name.substr(9));
  int type = n / 100, k = n % 100;
  if (type == 1 || type > 4 || k < 1 || k > 30) return false;
  sp->room_type = type == 0 ? 0 : type - 1;
  sp->split = k <= 20 ? 0 : k <= 25 ? 1 : 2;
  return true;
}

std::vector<SceneSpec> ListScenes(const WorldConfig& cfg) {
  std::vector<SceneSpec> out;
  if (!cfg.scene_names.empty()) {
    for (const auto& n : cfg.scene_names) {
      SceneSpec sp;
      if (SceneSpecFromName(n, &sp)) {
        sp.seed = pipeline::SplitSeed(cfg.seed, "scene", pipeline::Fnv1a(n));
        out.push_back(sp);
      }
    }
    return out;
  }
  const int counts[3] = {cfg.train_scenes, cfg.val_scenes, cfg.test_scenes};
  if (cfg.family == "thor") {
    // SAVN's protocol: scenes 1-20 train, 21-25 val, 26-30 test per type.
    const int base[4] = {0, 200, 300, 400};
    const int first[3] = {1, 21, 26};
    for (int t = 0; t < 4; ++t)
      for (int s = 0; s < 3; ++s)
        for (int i = 0; i < counts[s]; ++i) {
          SceneSpec sp;
          int n = base[t] + first[s] + i;
          sp.name = "FloorPlan" + std::to_string(n);
          sp.split = s, sp.room_type = t;
          sp.seed = pipeline::SplitSeed(cfg.seed, "scene", static_cast<uint64_t>(n));
          out.push_back(sp);
        }
  } else {
    // RoboTHOR names: Train1_1..Train12_5 (60); Val1_* val, Val2_*/Val3_* test.
    for (int s = 0; s < 3; ++s)
      for (int i = 0; i < counts[s]; ++i) {
        SceneSpec sp;
        int block = i / 5 + 1, sub = i % 5 + 1;
        if (s == 0)
          sp.name = "FloorPlan_Train" + std::to_string(block) + "_" + std::to_string(sub);
        else if (s == 1)
          sp.name = "FloorPlan_Val1_" + std::to_string(sub);
        else
          sp.name = "FloorPlan_Val" + std::to_string(block + 1) + "_" + std::to_string(sub);
        sp.split = s, sp.room_type = -1;
        sp.seed = pipeline::SplitSeed(cfg.seed, "scene", pipeline::Fnv1a(sp.name));
        out.push_back(sp);
      }
  }
  return out;
}

std::vector<SceneSpec> ListPerceptionScenes(const WorldConfig& cfg) {
  std::vector<SceneSpec> out;
  if (!cfg.scene_names.empty() || !cfg.source.empty()) return out;
  const bool thor = cfg.family == "thor";
  const int base[4] = {0, 200, 300, 400};
  for (int t = 0; t < (thor ? 4 : 1); ++t)
    for (int i = 0; i < cfg.perception_scenes; ++i) {
      SceneSpec sp;
      sp.name = thor ? "Perception" + std::to_string(base[t] + i + 1) : "Perception_Train" + std::to_string(i + 1);
      sp.split = 0, sp.room_type = thor ? t : -1, sp.perception = true;
      sp.seed = pipeline::SplitSeed(cfg.seed, "perception-scene", pipeline::Fnv1a(sp.name));
      out.push_back(sp);
    }
  return out;
}

std::vector<SceneSpec> ListAllScenes(const WorldConfig& cfg) {
  std::vector<SceneSpec> out = ListScenes(cfg);
  for (const auto& s : ListPerceptionScenes(cfg)) out.push_back(s);
  return out;
}

std::vector<SceneSpec> ListPerceptionTrainingScenes(const WorldConfig& cfg) {
  std::vector<SceneSpec> out;
  for (const auto& s : ListScenes(cfg))
    if (s.split == 0) out.push_back(s);
  for (const auto& s : ListPerceptionScenes(cfg)) out.push_back(s);
  return out;
}

}  // namespace zsnav::data
