#include "data/env/reward_shaping.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace zsnav::data {

double AttributeJaccard(const std::vector<float>& a, const std::vector<float>& b) {
  if (a.empty() || a.size() != b.size()) return 0;
  double sim = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const double hi = std::max(a[i], b[i]), lo = std::min(a[i], b[i]);
    sim += hi == 0 ? 1.0 : lo / hi;
  }
  return sim / double(a.size());
}

namespace {

class GmanShaping final : public RewardShaping {
 public:
  GmanShaping(std::vector<std::vector<float>> attributes, std::vector<int> kinds)
      : attr_(std::move(attributes)), kinds_(std::move(kinds)) {}

  float Reward(const NavData& d, const Episode& ep, int prev, int action, const StepResult& r) const override {
    if (action == 5) {
      const float sim = float(BestSimilarity(d, ep.target_class, r.state));
      return r.success ? kSuccessReward * sim : 0.1f * kSuccessReward * sim;
    }
    const double gain = Distance(d, ep.target_class, prev) - Distance(d, ep.target_class, r.state);
    return kStepPenalty + float(std::max(0.1 * gain, 0.0));
  }

 private:
  static double Distance(const NavData& d, int cls, int s) {
    double best = std::numeric_limits<double>::infinity();
    for (size_t i = 1; i < d.instance_class.size() && 3 * i + 2 < d.instance_position.size(); ++i)
      if (d.instance_class[i] == cls) {
        const double dx = d.X(s) - d.instance_position[3 * i], dz = d.Z(s) - d.instance_position[3 * i + 2];
        best = std::min(best, std::sqrt(dx * dx + dz * dz));
      }
    return std::isfinite(best) ? best : 0.0;
  }
  double BestSimilarity(const NavData& d, int target, int s) const {
    double best = 0;
    if (d.visible15_offsets.size() != size_t(d.num_states()) + 1) return best;
    for (int32_t v = d.visible15_offsets[size_t(s)]; v < d.visible15_offsets[size_t(s) + 1]; ++v) {
      const int cls = d.instance_class[size_t(d.visible15_instances[size_t(v)])];
      const int row = cls >= 0 ? d.TargetRow(cls) : -1;
      if (row < 0 || std::find(kinds_.begin(), kinds_.end(), d.targets[size_t(2 * row + 1)]) == kinds_.end()) continue;
      if (size_t(cls) >= attr_.size() || size_t(target) >= attr_.size()) continue;
      best = std::max(best, AttributeJaccard(attr_[size_t(target)], attr_[size_t(cls)]));
    }
    return best;
  }
  std::vector<std::vector<float>> attr_;
  std::vector<int> kinds_;
};

class ProgressShaping final : public RewardShaping {
 public:
  float Reward(const NavData& d, const Episode& ep, int prev, int action, const StepResult& r) const override {
    if (action == 5 || prev == r.state) return r.reward;
    const int row = d.TargetRow(ep.target_class);
    const int32_t* dist = d.dist.data() + size_t(row) * size_t(d.num_states());
    const int32_t a = dist[prev], b = dist[r.state];
    if (a < 0 || b < 0) return r.reward;  // no path to the target: no gradient to follow
    return r.reward + kProgressReward * float(a - b);
  }
};

class StepTerms final : public RewardShaping {
 public:
  StepTerms(std::unique_ptr<RewardShaping> inner, float collision, float new_place)
      : inner_(std::move(inner)), collision_(collision), new_place_(new_place) {}
  float Reward(const NavData& d, const Episode& ep, int prev, int action, const StepResult& r) const override {
    const float base = inner_ ? inner_->Reward(d, ep, prev, action, r) : r.reward;
    if (action == 5) return base;
    return r.moved ? (r.new_place ? base + new_place_ : base) : base - collision_;
  }
  bool UsesPlaces() const override { return new_place_ != 0 || (inner_ && inner_->UsesPlaces()); }

 private:
  std::unique_ptr<RewardShaping> inner_;
  float collision_, new_place_;
};

}  // namespace

bool IsRewardName(const std::string& name) { return name == "sparse" || name == "gman" || name == "progress"; }

std::unique_ptr<RewardShaping> WithStepTerms(std::unique_ptr<RewardShaping> inner, float collision, float new_place) {
  if (collision == 0 && new_place == 0) return inner;
  return std::unique_ptr<RewardShaping>(new StepTerms(std::move(inner), collision, new_place));
}

pipeline::StatusOr<std::unique_ptr<RewardShaping>> MakeRewardShaping(const std::string& name,
                                                                     std::vector<std::vector<float>> attributes,
                                                                     std::vector<int> kinds) {
  if (!IsRewardName(name))
    return pipeline::Status::InvalidArgument(std::string("reward shaping: expected ") + kRewardNames + ", got '" +
                                             name + "'");
  if (name == "gman") return std::unique_ptr<RewardShaping>(new GmanShaping(std::move(attributes), std::move(kinds)));
  if (name == "progress") return std::unique_ptr<RewardShaping>(new ProgressShaping());
  return std::unique_ptr<RewardShaping>();  // sparse
}

}  // namespace zsnav::data
