// The paper's peers through the generic trainer, select and evaluate on the
// perceived tiny world: each trains on known targets only, resumes from its
// checkpoint to the same weights (one worker), is selected on val and
// evaluated on test; SP's prior holds the training scenes' known and
// unknown classes and never an unseen one (a scene of another split is
// refused); SAVN's and GMAN's curves carry their inner loss; GMAN's
// generator and critic do not move in training; the default reward is
// unchanged and GMAN's shaping gives what its rule says.
#include <gtest/gtest.h>

#include <optional>

#include "data/catalog/catalog.h"
#include "data/env/reward_shaping.h"
#include "data/store/class_prior.h"
#include "models/nav/nav_net.h"
#include "stages/eval/evaluate.h"
#include "stages/nav/curves.h"
#include "stages/nav/run_files.h"
#include "stages/nav/train.h"
#include "stages/world/world_stages.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

class PeersStageTest : public ::testing::TestWithParam<const char*> {
 protected:
  void SetUp() override {
    ZSNAV_SKIP_WITHOUT_OSMESA();
    world_ = testing::PerceivedTinyWorld();
  }
  TrainOptions Options(const std::string& out, int64_t steps) {
    TrainOptions o;
    o.world = world_, o.model = GetParam(), o.out = out, o.steps = steps, o.workers = 1, o.quiet = true;
    o.checkpoint_every = 800;
    return o;
  }
  std::string world_;
};

TEST_P(PeersStageTest, TrainsOnKnownTargetsResumesIsSelectedAndEvaluated) {
  const std::string model = GetParam(), dir = testing::FreshDir(std::string("peer_") + model);
  TrainReport r;
  pipeline::Status s = Train(Options(dir + "/a.h5", 2400), &r);
  ASSERT_TRUE(s.ok()) << s.ToString();
  for (int k : r.kinds_trained) EXPECT_EQ(k, int(data::TargetKind::kKnown)) << "the peers train on known targets";
  ASSERT_TRUE(Train(Options(dir + "/b.h5", 1600), &r).ok());
  ASSERT_TRUE(Train(Options(dir + "/b.h5", 2400), &r).ok());
  EXPECT_EQ(r.start_step, 1600);
  auto a = LoadModel(dir + "/a.h5"), b = LoadModel(dir + "/b.h5");
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  ASSERT_TRUE(b.ok());
  EXPECT_EQ(a.value().model, model);
  const auto pa = a.value().Params(), pb = b.value().Params();
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(pa[i] == pb[i]) << "parameter " << i << " differs after resume";
  auto curve = ReadCurves(dir + "/a.h5.curves.csv");
  ASSERT_TRUE(curve.ok()) << curve.status().ToString();
  ASSERT_FALSE(curve.value().empty());
  if (model == "gman") {  // G and D frozen: the same at the first checkpoint and the last
    auto first = LoadModel(dir + "/b.h5.snapshots/step_000000000800.h5");
    ASSERT_TRUE(first.ok()) << first.status().ToString();
    const auto pf = first.value().Params();
    std::vector<models::Param<float>*> named = models::NavParams(b.value().net.get());
    int frozen = 0;
    for (size_t i = 0; i < named.size(); ++i)
      if (named[i]->name.rfind("generator.", 0) == 0 || named[i]->name.rfind("critic.", 0) == 0) {
        EXPECT_TRUE(pf[i] == pb[i]) << named[i]->name << " moved in training";
        frozen += 1;
      }
    EXPECT_EQ(frozen, 8);
  }
  if (model == "savn" || model == "gman") {
    const auto& last = curve.value().back();
    ASSERT_EQ(last.extra.size(), 2u);
    EXPECT_EQ(last.extra[0].first, "inner_loss");
    EXPECT_GT(last.extra[1].second, 0) << "no inner step";
  }
  std::string md;
  auto sel = SelectCheckpoint(world_, dir + "/b.h5", &md);
  ASSERT_TRUE(sel.ok()) << sel.status().ToString();
  EXPECT_EQ(sel.value()["ranked_by_kinds"], pipeline::Json::array({"known"}));
  EvalOptions e;
  e.world = world_, e.agent = model, e.split = "test", e.seeds = 1, e.checkpoint = dir + "/b.h5.best.h5";
  auto ev = Evaluate(e, &md);
  ASSERT_TRUE(ev.ok()) << ev.status().ToString();
  auto again = Evaluate(e, nullptr);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again.value()["rows"], ev.value()["rows"]);
}

INSTANTIATE_TEST_SUITE_P(Peers, PeersStageTest, ::testing::Values("sp", "savn", "gman"));

// The reward tests' scenes: the tiny world's training split.
class RewardShaping : public ::testing::Test {
 protected:
  void SetUp() override {
    ZSNAV_SKIP_WITHOUT_OSMESA();
    auto t = LoadNavSplit(testing::PerceivedTinyWorld(), 0, false);
    ASSERT_TRUE(t.ok()) << t.status().ToString();
    train_.emplace(std::move(t.value()));
  }
  std::optional<NavWorld> train_;
};

// An episode in scene 0 of `w` for its first target, from the first state
// `start_ok` accepts (start -1 when none does).
template <typename Pred>
data::Episode ShapingEpisode(const NavWorld& w, Pred start_ok) {
  const data::NavData& d = w.scenes[0];
  data::Episode ep;
  ep.scene = 0, ep.target_class = d.targets[0], ep.kind = d.targets[1], ep.max_steps = 100;
  ep.start = -1;
  for (int s = 0; s < d.num_states() && ep.start < 0; ++s)
    if (start_ok(s)) ep.start = s;
  return ep;
}

TEST_F(RewardShaping, DefaultUnchangedAndGmanByItsRule) {
  const NavWorld& w = *train_;
  const data::NavData& d = w.scenes[0];
  const int target = d.targets[0];
  // A start two moves from success, following the shortest path.
  const size_t row = size_t(d.TargetRow(target)), S = size_t(d.num_states());
  const data::Episode ep = ShapingEpisode(w, [&](int s) { return d.dist[row * S + size_t(s)] == 2; });
  ASSERT_GE(ep.start, 0);
  const std::vector<std::vector<float>> attrs = w.AllAttributes();
  auto gman = data::MakeRewardShaping("gman", attrs, {0});
  ASSERT_TRUE(gman.ok());
  auto none = data::MakeRewardShaping("sparse", attrs, {0});
  ASSERT_TRUE(none.ok());
  EXPECT_EQ(none.value(), nullptr);
  EXPECT_FALSE(data::MakeRewardShaping("dist", attrs, {0}).ok());
  data::OfflineEnv plain(&w.scenes), shaped(&w.scenes);
  shaped.SetShaping(gman.value().get());
  plain.Reset(ep), shaped.Reset(ep);
  auto dist = [&](int s) {
    double best = 1e9;
    for (size_t i = 1; i < d.instance_class.size(); ++i)
      if (d.instance_class[i] == target)
        best = std::min(best, std::hypot(d.X(s) - d.instance_position[3 * i], d.Z(s) - d.instance_position[3 * i + 2]));
    return best;
  };
  for (int k = 0; k < 2; ++k) {
    const int prev = plain.state(), a = plain.OptimalAction();
    const data::StepResult p = plain.Step(a), q = shaped.Step(a);
    EXPECT_EQ(p.reward, data::kStepPenalty) << "the default reward changed";
    EXPECT_EQ(p.state, q.state);
    EXPECT_NEAR(q.reward, data::kStepPenalty + std::max(0.1 * (dist(prev) - dist(p.state)), 0.0), 1e-5);
  }
  const data::StepResult p = plain.Step(5), q = shaped.Step(5);
  ASSERT_TRUE(p.success);
  EXPECT_EQ(p.reward, data::kStepPenalty + data::kSuccessReward);
  EXPECT_NEAR(q.reward, data::kSuccessReward, 1e-5) << "the target itself is in view: similarity 1";
  EXPECT_DOUBLE_EQ(data::AttributeJaccard({1, 0, 0, 1}, {1, 1, 0, 0}), 0.5);
}

TEST_F(RewardShaping, ProgressPaysGeodesicProgressOnly) {
  const NavWorld& w = *train_;
  const data::NavData& d = w.scenes[0];
  const size_t row = size_t(d.TargetRow(d.targets[0])), S = size_t(d.num_states());
  auto dist = [&](int s) { return d.dist[row * S + size_t(s)]; };
  const data::Episode ep = ShapingEpisode(w, [&](int s) { return dist(s) >= 4; });
  ASSERT_GE(ep.start, 0);
  auto progress = data::MakeRewardShaping("progress", w.AllAttributes(), {0});
  ASSERT_TRUE(progress.ok());
  data::OfflineEnv plain(&w.scenes), shaped(&w.scenes);
  shaped.SetShaping(progress.value().get());
  plain.Reset(ep), shaped.Reset(ep);
  // Every action from the start: toward the target +0.1 a step of
  // distance, away from it -0.1, a collision and a Done the plain reward.
  int toward = 0;
  for (int a = 0; a < 5; ++a) {
    data::OfflineEnv p(&w.scenes), q(&w.scenes);
    q.SetShaping(progress.value().get());
    p.Reset(ep), q.Reset(ep);
    const data::StepResult rp = p.Step(a), rq = q.Step(a);
    ASSERT_EQ(rp.state, rq.state);
    const int gain = dist(ep.start) - dist(rp.state);
    EXPECT_FLOAT_EQ(rq.reward, rp.reward + data::kProgressReward * float(gain)) << "action " << a;
    toward += gain > 0;
    if (!rp.moved) {
      EXPECT_EQ(rq.reward, rp.reward);
    }
  }
  EXPECT_GE(toward, 1) << "the shortest path's first action makes progress";
  // Along the shortest path to success: the plain reward plus 0.1 a step.
  double shaped_sum = 0, plain_sum = 0;
  for (int k = 0; k < 100 && !plain.done(); ++k) {
    const int a = plain.OptimalAction();
    const data::StepResult p = plain.Step(a), q = shaped.Step(a);
    ASSERT_EQ(p.state, q.state);
    plain_sum += p.reward, shaped_sum += q.reward;
  }
  EXPECT_NEAR(shaped_sum - plain_sum, data::kProgressReward * dist(ep.start), 1e-4);
  EXPECT_EQ(plain.steps(), dist(ep.start) + 1) << "the path and its Done";
  EXPECT_EQ(shaped.DistanceToGoal(), 0);
}

TEST_F(RewardShaping, CollisionPenaltyCostsFailedMovesOnly) {
  const NavWorld& w = *train_;
  const data::NavData& d = w.scenes[0];
  // A state facing a wall, away from the target: MoveAhead fails there, Done is not a collision.
  const size_t row = size_t(d.TargetRow(d.targets[0])), S = size_t(d.num_states());
  const data::Episode ep =
      ShapingEpisode(w, [&](int s) { return d.next[size_t(s) * 5] < 0 && d.dist[row * S + size_t(s)] > 0; });
  ASSERT_GE(ep.start, 0);
  const auto plain_only = data::WithStepTerms(nullptr, 0.25f, 0);
  auto progress = data::MakeRewardShaping("progress", w.AllAttributes(), {0});
  ASSERT_TRUE(progress.ok());
  const auto both = data::WithStepTerms(std::move(progress.value()), 0.25f, 0);
  auto alone = data::MakeRewardShaping("progress", w.AllAttributes(), {0});
  ASSERT_TRUE(alone.ok());
  EXPECT_EQ(data::WithStepTerms(nullptr, 0, 0), nullptr) << "no penalty: the default reward";
  int failed = 0;
  for (int a = 0; a < 6; ++a) {
    data::OfflineEnv p(&w.scenes), q(&w.scenes), r(&w.scenes), t(&w.scenes);
    q.SetShaping(plain_only.get()), r.SetShaping(both.get()), t.SetShaping(alone.value().get());
    p.Reset(ep), q.Reset(ep), r.Reset(ep), t.Reset(ep);
    const data::StepResult rp = p.Step(a), rq = q.Step(a), rr = r.Step(a), rt = t.Step(a);
    const float cost = a != 5 && !rp.moved ? 0.25f : 0.0f;
    failed += cost > 0;
    EXPECT_FLOAT_EQ(rq.reward, rp.reward - cost) << "action " << a;
    EXPECT_FLOAT_EQ(rr.reward, rt.reward - cost) << "action " << a;
  }
  int blocked = 0;
  for (int a = 0; a < 5; ++a) blocked += d.next[size_t(ep.start) * 5 + size_t(a)] < 0;
  EXPECT_EQ(failed, blocked) << "each move the table refuses, MoveAhead into the wall among them; never a Done";
  EXPECT_GE(failed, 1);
}

// The bonus is paid for a move onto a cell the episode has not visited:
// not for a turn, a look, a collision, a Done or a return to a cell.
TEST_F(RewardShaping, NewPlaceBonusPaysForNewCellsOnly) {
  const NavWorld& w = *train_;
  const data::NavData& d = w.scenes[0];
  const size_t row = size_t(d.TargetRow(d.targets[0])), S = size_t(d.num_states());
  // A start away from the target from which MoveAhead, a half turn (4 x 45°) and MoveAhead return to its cell.
  auto ahead = [&](int s) { return d.next[size_t(s) * 5]; };
  auto turn = [&](int s) {
    for (int k = 0; k < 4 && s >= 0; ++k) s = d.next[size_t(s) * 5 + 2];
    return s;
  };
  const data::Episode ep = ShapingEpisode(w, [&](int s) {
    if (d.dist[row * S + size_t(s)] < 6 || ahead(s) < 0 || turn(ahead(s)) < 0 || ahead(turn(ahead(s))) < 0) return false;
    const int back = ahead(turn(ahead(s)));
    return d.states[size_t(4 * back)] == d.states[size_t(4 * s)] && d.states[size_t(4 * back + 1)] == d.states[size_t(4 * s + 1)];
  });
  ASSERT_GE(ep.start, 0);
  const auto bonus = data::WithStepTerms(nullptr, 0, 0.05f);
  data::OfflineEnv plain(&w.scenes), paid(&w.scenes);
  paid.SetShaping(bonus.get());
  plain.Reset(ep), paid.Reset(ep);
  EXPECT_EQ(paid.places(), std::vector<int>{ep.start});
  // Ahead, a half turn, back to the start, a half turn, ahead to the first cell again.
  const std::vector<int> actions = {0, 2, 2, 2, 2, 0, 2, 2, 2, 2, 0};
  std::vector<bool> paid_for;
  for (int a : actions) {
    const data::StepResult p = plain.Step(a), q = paid.Step(a);
    ASSERT_EQ(p.state, q.state);
    EXPECT_FALSE(p.new_place) << "the default reward uses no places, so none are kept";
    EXPECT_FLOAT_EQ(q.reward, p.reward + (q.new_place ? 0.05f : 0.0f)) << "action " << a;
    paid_for.push_back(q.new_place);
  }
  EXPECT_TRUE(paid_for[0]) << "the first cell ahead is new";
  for (int k : {1, 2, 3, 4, 6, 7, 8, 9}) EXPECT_FALSE(paid_for[size_t(k)]) << "a turn stays in the cell";
  EXPECT_FALSE(paid_for[5]) << "back in the start's cell";
  EXPECT_FALSE(paid_for[10]) << "the first cell ahead again";
  EXPECT_EQ(paid.places().size(), 2u);
  EXPECT_TRUE(plain.places().empty());
  // A Restore carries the places: the same steps pay what they pay the original.
  data::OfflineEnv resumed(&w.scenes);
  resumed.SetShaping(bonus.get());
  resumed.Restore(ep, paid.state(), paid.steps(), paid.places());
  for (int a : {2, 2, 2, 2, 0, 0}) {  // a half turn, the start's cell (not new), on past it
    const data::StepResult x = resumed.Step(a), z = paid.Step(a);
    ASSERT_EQ(x.state, z.state);
    EXPECT_EQ(x.new_place, z.new_place);
    EXPECT_FLOAT_EQ(x.reward, z.reward);
  }
  EXPECT_EQ(resumed.places(), paid.places());
}

TEST(SpPrior, HoldsTrainingClassesOnlyAndRefusesOtherSplits) {
  ZSNAV_SKIP_WITHOUT_OSMESA();
  const std::string world = testing::PerceivedTinyWorld();
  auto cfg = LoadWorld(world);
  ASSERT_TRUE(cfg.ok());
  auto train = LoadNavSplit(world, 0, false);
  ASSERT_TRUE(train.ok()) << train.status().ToString();
  auto p = data::BuildClassPrior(train.value().scenes);
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  const data::Catalog& cat = data::Catalog::Embedded();
  bool unknown = false;
  for (int c : p.value().classes) {
    const data::TargetKind k = cat.Kind(cfg.value().family, c);
    EXPECT_NE(k, data::TargetKind::kUnseen) << "unseen class " << c << " in SP's prior";
    EXPECT_NE(k, data::TargetKind::kNone);
    unknown = unknown || k == data::TargetKind::kUnknown;
  }
  EXPECT_TRUE(unknown) << "the prior holds the unknown classes of the training scenes";
  int64_t co = 0;
  for (const auto& row : p.value().co)
    for (int64_t v : row) co += v;
  EXPECT_GT(co, 0);
  // Every unseen class of the world is absent.
  for (int c : cat.Targets(cfg.value().family, data::TargetKind::kUnseen))
    EXPECT_EQ(std::count(p.value().classes.begin(), p.value().classes.end(), c), 0);
  auto val = LoadNavSplit(world, 1, false);
  ASSERT_TRUE(val.ok());
  std::vector<data::NavData> mixed = train.value().scenes;
  mixed.push_back(val.value().scenes.front());
  auto bad = data::BuildClassPrior(mixed);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("training only"), std::string::npos) << bad.status().ToString();
}

}  // namespace
}  // namespace zsnav::stages
