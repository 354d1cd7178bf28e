#include "stages/nav/train_settings.h"

#include <algorithm>

#include "data/catalog/catalog.h"
#include "data/env/reward_shaping.h"
#include "models/nav/registry.h"

namespace zsnav::stages {

using pipeline::Json;
using pipeline::Status;

pipeline::StatusOr<TrainSettings> TrainSettings::ForProfile(const std::string& profile, const std::string& model,
                                                            const std::string& family) {
  const models::NavNetEntry* e = models::FindNavNet(model);
  if (!e) return Status::InvalidArgument("--model: expected " + models::NavNetNames() + ", got '" + model + "'");
  TrainSettings s;
  s.model = model;
  s.net = e->defaults(profile);
  s.targets = e->targets;
  s.reward = e->reward;
  // A greedy agent in the apartments walks into a wall to the step limit in
  // 413 of 1,000 test episodes (docs/notebook/2026-12-24-robothor-reward.md).
  if (family == "robothor") s.collision_penalty = 0.1;
  if (profile == "tiny") {
    s.steps = 300000, s.envs = 8, s.rollout = 10, s.lr = 3e-3;
  } else if (profile == "default") {
    // The apartments' Baseline still rose on val at 2M steps and searched
    // only its first few steps; 6M lifts its test known SR from 23.8 to 28.6 (3
    // seeds, docs/notebook/2026-12-24-robothor-search.md); thor is unchanged.
    s.steps = family == "robothor" ? 6000000 : 2000000, s.envs = 8, s.rollout = 20, s.lr = 3e-4;
  } else {  // paper, and worlds imported from AI2-THOR dumps
    s.steps = 120000000, s.envs = 64, s.rollout = 20, s.lr = 1e-4;
  }
  return s;
}

Status TrainSettings::MergeJson(const Json& j, const std::string& where) {
  if (!j.is_object()) return Status::InvalidArgument(where + ": expected a JSON object of train settings");
  if (j.contains("model") && j["model"] != model)
    return Status::InvalidArgument(where + ": model: the settings are " + model + "'s; choose the model with --model");
  pipeline::JsonFields f(j, where);
  f.Allow("model");
  if (const Json* n = f.Sub("net")) {
    if (!n->is_object()) return Status::InvalidArgument(where + ": net: expected an object, got " + n->dump());
    net = models::MergeSettings(net, *n);
  }
  f.Get("steps", &steps);
  f.Get("envs", &envs);
  f.Get("rollout", &rollout);
  f.Get("lr", &lr);
  f.Get("clip", &clip);
  f.Get("checkpoints", &checkpoints);
  f.Get("log_points", &log_points);
  f.Get("targets", &targets);
  f.Get("gemm", &gemm);
  f.Get("sync_every", &sync_every);
  f.Get("scenes_per_room_type", &scenes_per_room_type);
  f.Get("max_steps", &max_steps);
  f.Get("starts", &starts);
  f.Get("reward", &reward);
  f.Get("collision_penalty", &collision_penalty);
  f.Get("new_place_bonus", &new_place_bonus);
  ZSNAV_RETURN_IF_ERROR(f.Finish());
  std::string err;
  if (!Validate(&err)) return Status::InvalidArgument(where + ": " + err);
  return Status::Ok();
}

Json TrainSettings::ToJson() const {
  return {{"model", model},       {"net", net},
          {"steps", steps},       {"envs", envs},
          {"rollout", rollout},   {"lr", lr},
          {"clip", clip},         {"checkpoints", checkpoints},
          {"log_points", log_points}, {"targets", targets},
          {"gemm", gemm},         {"sync_every", sync_every}, {"scenes_per_room_type", scenes_per_room_type},
          {"max_steps", max_steps}, {"starts", starts}, {"reward", reward},
          {"collision_penalty", collision_penalty}, {"new_place_bonus", new_place_bonus}};
}

Json TrainSettings::EpisodeJson() const {
  Json j = Json::object();
  if (scenes_per_room_type) j["scenes_per_room_type"] = scenes_per_room_type;
  if (max_steps) j["max_steps"] = max_steps;
  if (starts != "reachable") j["starts"] = starts;
  const models::NavNetEntry* e = models::FindNavNet(model);
  if (e && reward != e->reward) j["reward"] = reward;
  if (collision_penalty != 0) j["collision_penalty"] = collision_penalty;
  if (new_place_bonus != 0) j["new_place_bonus"] = new_place_bonus;
  return j;
}

bool TrainSettings::Validate(std::string* e) const {
  auto fail = [&](const std::string& m) {
    *e = m;
    return false;
  };
  if (!models::FindNavNet(model)) return fail("model: expected " + models::NavNetNames() + ", got '" + model + "'");
  if (!net.is_object()) return fail("net: expected an object of the model's settings, got " + net.dump());
  if (steps < 1) return fail("steps: expected >= 1, got " + std::to_string(steps));
  if (envs < 1 || envs > 4096) return fail("envs: expected 1..4096, got " + std::to_string(envs));
  if (rollout < 1 || rollout > 10000) return fail("rollout: expected 1..10000, got " + std::to_string(rollout));
  if (!(lr > 0 && lr < 1)) return fail("lr: expected in (0, 1), got " + std::to_string(lr));
  if (!(clip > 0)) return fail("clip: expected > 0, got " + std::to_string(clip));
  if (checkpoints < 1) return fail("checkpoints: expected >= 1, got " + std::to_string(checkpoints));
  if (log_points < 1) return fail("log_points: expected >= 1, got " + std::to_string(log_points));
  if (targets != "known" && targets != "known+unknown")
    return fail("targets: expected known | known+unknown, got '" + targets + "'");
  if (gemm != "fp32" && gemm != "bf16") return fail("gemm: expected fp32 | bf16, got '" + gemm + "'");
  if (sync_every < 0) return fail("sync_every: expected >= 0 (0: every 8 updates), got " + std::to_string(sync_every));
  if (scenes_per_room_type < 0)
    return fail("scenes_per_room_type: expected >= 0 (0: all), got " + std::to_string(scenes_per_room_type));
  if (max_steps < 0 || max_steps > 100000)
    return fail("max_steps: expected 0..100000 (0: the world's), got " + std::to_string(max_steps));
  if (starts != "reachable" && starts != "within_limit")
    return fail("starts: expected reachable | within_limit, got '" + starts + "'");
  if (!data::IsRewardName(reward))
    return fail(std::string("reward: expected ") + data::kRewardNames + ", got '" + reward + "'");
  if (!(collision_penalty >= 0 && collision_penalty <= 5))
    return fail("collision_penalty: expected 0..5, got " + std::to_string(collision_penalty));
  if (!(new_place_bonus >= 0 && new_place_bonus <= 1))
    return fail("new_place_bonus: expected 0..1, got " + std::to_string(new_place_bonus));
  return true;
}

int64_t TrainSettings::checkpoint_every() const { return std::max<int64_t>(1, steps / checkpoints); }
int64_t TrainSettings::log_every() const { return std::max<int64_t>(1, steps / log_points); }

std::vector<int> TrainSettings::kinds() const { return KindsOf(targets); }

std::vector<int> KindsOf(const std::string& targets) {
  if (targets == "known+unknown") return {int(data::TargetKind::kKnown), int(data::TargetKind::kUnknown)};
  return {int(data::TargetKind::kKnown)};
}

}  // namespace zsnav::stages
