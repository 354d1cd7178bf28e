#include "tests/support/linear_nav.h"

#include <atomic>

namespace zsnav::testing {

using models::Mat;
using models::NavObs;
using models::NavShape;
using pipeline::Json;
using pipeline::Status;
using F = Mat<float>;

namespace {

std::atomic<int> g_begin{0}, g_end{0};

struct LinearState final : models::NavState {
  F t;  // (B, 1) steps taken in the slot's episode
  int slots() const override { return int(t.rows()); }
  std::unique_ptr<models::NavState> Clone() const override { return std::make_unique<LinearState>(*this); }
  void Export(std::map<std::string, F>* out, const std::string& prefix) const override { (*out)[prefix + "t"] = t; }
  Status Import(const std::map<std::string, F>& in, const std::string& prefix, const std::string& where) override {
    auto it = in.find(prefix + "t");
    if (it == in.end() || it->second.rows() != t.rows()) return Status::DataError(where + ": " + prefix + "t");
    t = it->second;
    return Status::Ok();
  }
};

struct LinearRollout final : models::NavRollout {
  int B = 0, n = 0;
  F x;  // (T·B, in) the inputs of every step
  int steps() const override { return n; }
};

class LinearNav final : public models::NavNet {
 public:
  LinearNav(const NavShape& s, double scale, pipeline::Rng* rng) : s_(s), scale_(scale) {
    const int in = inputs();
    actor_w.value.resize(models::kNumActions, in), critic_w.value.resize(1, in);
    for (auto* p : {&actor_w, &critic_w})
      for (Eigen::Index i = 0; i < p->value.size(); ++i) p->value.data()[i] = float(scale * (rng->Uniform() - 0.5));
    actor_b.value = F::Zero(1, models::kNumActions), critic_b.value = F::Zero(1, 1);
    actor_w.name = "actor.weight", actor_b.name = "actor.bias", critic_w.name = "critic.weight";
    critic_b.name = "critic.bias";
    for (auto* p : {&actor_w, &actor_b, &critic_w, &critic_b}) p->grad = F::Zero(p->value.rows(), p->value.cols());
  }
  int inputs() const { return s_.map_dim() + s_.target_dim() + s_.det_input() + models::kNumActions + 1; }

  std::string name() const override { return "linear-test"; }
  Json ConfigJson() const override {
    Json j = s_.ToJson();
    j["scale"] = scale_;
    return j;
  }
  NavShape shape() const override { return s_; }
  std::unique_ptr<models::NavNet> Clone() const override { return std::make_unique<LinearNav>(*this); }
  void VisitParameters(models::ParameterVisitor<float>* v) override {
    for (auto* p : {&actor_w, &actor_b, &critic_w, &critic_b}) v->Visit(p);
  }
  std::unique_ptr<models::NavState> NewState(int B) const override {
    auto s = std::make_unique<LinearState>();
    s->t = F::Zero(B, 1);
    return s;
  }
  void BeginEpisode(int slot, models::NavState* st) const override {
    static_cast<LinearState*>(st)->t(slot, 0) = 0;
    ++g_begin;
  }
  void EndEpisode(int, models::NavState*) const override { ++g_end; }
  std::unique_ptr<models::NavRollout> NewRollout() const override { return std::make_unique<LinearRollout>(); }
  void Begin(int B, int T, models::NavRollout* r, const models::NavRollout*) const override {
    auto* lr = static_cast<LinearRollout*>(r);
    lr->B = B, lr->n = 0, lr->x.resize(Eigen::Index(T) * B, inputs());
  }
  void Step(const NavObs& in, models::NavState* st, F* logits, F* values, models::NavRollout* r) const override {
    auto* lr = static_cast<LinearRollout*>(r);
    auto* s = static_cast<LinearState*>(st);
    const int B = lr->B;
    auto x = lr->x.middleRows(Eigen::Index(lr->n) * B, B);
    int c = 0;
    for (const F* part : {in.maps, in.target, in.det, in.prev}) {
      x.middleCols(c, part->cols()) = *part;
      c += int(part->cols());
    }
    x.col(c) = s->t / 30.0f;
    *logits = x * actor_w.value.transpose();
    logits->rowwise() += actor_b.value.row(0);
    *values = x * critic_w.value.transpose();
    values->rowwise() += critic_b.value.row(0);
    s->t.array() += 1.0f;
    ++lr->n;
  }
  void Backward(const models::NavRollout& r, const F& dlogits, const F& dvalues,
                const std::vector<std::vector<uint8_t>>&) override {
    const auto& lr = static_cast<const LinearRollout&>(r);
    const auto X = lr.x.topRows(Eigen::Index(lr.n) * lr.B);
    actor_w.grad.noalias() += dlogits.transpose() * X;
    actor_b.grad.row(0) += dlogits.colwise().sum();
    critic_w.grad.noalias() += dvalues.transpose() * X;
    critic_b.grad.row(0) += dvalues.colwise().sum();
  }

 private:
  NavShape s_;
  double scale_;
  models::Param<float> actor_w, actor_b, critic_w, critic_b;
};

double ScaleOf(const Json& j, const std::string& where, Status* st) {
  pipeline::JsonFields f(j, where);
  double scale = 0.02;
  f.Get("scale", &scale);
  for (const char* k : {"channels", "side", "classes", "attributes", "det_dim"}) f.Allow(k);
  *st = f.Finish();
  if (st->ok() && !(scale > 0)) *st = Status::InvalidArgument(where + ": scale: expected > 0");
  return scale;
}

}  // namespace

LinearNavHooks& LinearNavHookCounts() {
  static LinearNavHooks h;
  h.begin = g_begin.load(), h.end = g_end.load();
  return h;
}

void RegisterLinearNav() {
  models::NavNetEntry e;
  e.name = "linear-test";
  e.summary = "a linear policy (tests only)";
  e.defaults = [](const std::string&) { return Json{{"scale", 0.02}}; };
  e.make = [](const Json& settings, const NavShape& shape, pipeline::Rng* init,
              const std::string& where) -> pipeline::StatusOr<std::unique_ptr<models::NavNet>> {
    Status st;
    const double scale = ScaleOf(settings, where, &st);
    if (!st.ok()) return st;
    return std::unique_ptr<models::NavNet>(new LinearNav(shape, scale, init));
  };
  e.load = [](const Json& config, const std::string& where) -> pipeline::StatusOr<std::unique_ptr<models::NavNet>> {
    Status st;
    const double scale = ScaleOf(config, where, &st);
    if (!st.ok()) return st;
    NavShape s;
    s.channels = config.value("channels", 0), s.side = config.value("side", 0), s.classes = config.value("classes", 0);
    s.attributes = config.value("attributes", 0), s.det_dim = config.value("det_dim", 0);
    pipeline::Rng rng(0);
    return std::unique_ptr<models::NavNet>(new LinearNav(s, scale, &rng));
  };
  models::RegisterNavNet(std::move(e));
}

}  // namespace zsnav::testing
