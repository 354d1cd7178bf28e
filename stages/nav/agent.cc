#include "stages/nav/agent.h"

#include <cstring>

#include "pipeline/check.h"

namespace zsnav::stages {

NetAgent::NetAgent(const NavWorld* world, const LoadedModel& m)
    : world_(world), reader_(world), net_(m.net), state_(m.net->NewState(1)), r_(m.net->NewRollout()) {
  const models::NavShape s = net_->shape();
  maps_.resize(1, s.map_dim()), tgt_.resize(1, s.target_dim()), det_.resize(1, s.det_input());
  prev_.resize(1, models::kNumActions);
  Reset(0);
}

void NetAgent::Reset(uint64_t) {
  net_->BeginEpisode(0, state_.get());
  last_ = -1;
}

int NetAgent::Act(const models::AgentInput& in) {
  // models::Agent has no error channel: a file that fails mid-evaluation
  // (it was checked when the world loaded) ends the program with the reason.
  pipeline::Status st = reader_.FillMap(in.scene, in.state, maps_.data());
  if (st.ok()) st = reader_.FillDetections(in.scene, in.state, det_.data());
  ZSNAV_CHECK(st.ok()) << st.ToString();
  const auto& t = world_->Target(in.target_class);
  std::memcpy(tgt_.data(), t.data(), sizeof(float) * t.size());
  prev_.setZero();
  if (last_ >= 0) prev_(0, last_) = 1.0f;
  net_->Begin(1, 1, r_.get(), r_.get());
  net_->Step({&maps_, &tgt_, &det_, &prev_}, state_.get(), &logits_, &values_, r_.get());
  Eigen::Index a = 0;
  logits_.row(0).maxCoeff(&a);
  last_ = int(a);
  return last_;
}

}  // namespace zsnav::stages
