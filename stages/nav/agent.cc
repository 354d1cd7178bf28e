#include "stages/nav/agent.h"

#include <cstring>

#include "pipeline/check.h"

namespace zsnav::stages {

using F = models::Mat<float>;

BaselineAgent::BaselineAgent(const NavWorld* world, const LoadedModel& m) : world_(world), reader_(world) {
  pipeline::Rng rng(0);
  net_ = models::BaselineNet<float>(m.config, &rng);
  auto params = models::CollectParams<float>(&net_);
  for (size_t i = 0; i < params.size(); ++i) params[i]->value = m.params[i];
  const auto& c = m.config;
  maps_.resize(1, c.map_dim()), tgt_.resize(1, c.target_dim()), det_.resize(1, c.det_input());
  prev_.resize(1, models::kNumActions);
  Reset(0);
}

void BaselineAgent::Reset(uint64_t) {
  h_ = F::Zero(1, net_.config().hidden), c_ = h_;
  last_ = -1;
}

int BaselineAgent::Act(const models::AgentInput& in) {
  // models::Agent has no error channel: a file that fails mid-evaluation
  // (it was checked when the world loaded) ends the program with the reason.
  pipeline::Status st = reader_.FillMap(in.scene, in.state, maps_.data());
  if (st.ok()) st = reader_.FillDetections(in.scene, in.state, det_.data());
  ZSNAV_CHECK(st.ok()) << st.ToString();
  const auto& t = world_->Target(in.target_class);
  std::memcpy(tgt_.data(), t.data(), sizeof(float) * t.size());
  prev_.setZero();
  if (last_ >= 0) prev_(0, last_) = 1.0f;
  net_.Begin(1, 1, &r_, &r_);
  net_.Step({&maps_, &tgt_, &det_, &prev_}, &h_, &c_, &logits_, &values_, &r_);
  Eigen::Index a = 0;
  logits_.row(0).maxCoeff(&a);
  last_ = int(a);
  return last_;
}

pipeline::Status CheckModelFitsWorld(const LoadedModel& m, const std::string& ckpt, const NavWorld& w) {
  const std::string mismatch = w.PerceptionMismatch(ckpt, m.backbone_fingerprint, m.detector_fingerprint);
  if (!mismatch.empty())
    return pipeline::Status::DataError(mismatch + ". Hint: retrain the agent after retraining perception.");
  const models::BaselineConfig fit = w.Fit(m.config);
  if (models::BaselineConfigToJson(fit) != models::BaselineConfigToJson(m.config))
    return pipeline::Status::DataError(ckpt + ": model sizes " + models::BaselineConfigToJson(m.config).dump() +
                                       " do not fit the world's maps and classes " +
                                       models::BaselineConfigToJson(fit).dump());
  return pipeline::Status::Ok();
}

}  // namespace zsnav::stages
