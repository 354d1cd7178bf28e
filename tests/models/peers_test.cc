// The paper's peers (label gradcheck): SP's whole rollout (the GCN over the
// class prior, joined to the Baseline) against finite differences; its
// edge rule and the target's joining rule by hand; a checkpoint's config
// rebuilds the same net. SAVN: its learned loss and inner loss against
// finite differences, its whole rollout with inner steps inside (the
// second-order path, the only one that reaches φ), adaptation at
// evaluation, a state exported mid-episode continuing identically. GMAN:
// WGAN-GP's critic loss (its gradient penalty included) and generator loss,
// its inner loss, its rollout through the inner steps with G and D frozen,
// and its pretraining making G's features depend on the attributes.
#include <gtest/gtest.h>

#include "models/baselines/gman_net.h"
#include "models/baselines/savn_net.h"
#include "models/baselines/sp_net.h"
#include "models/nav/registry.h"
#include "tests/support/nav_check.h"

namespace zsnav::models {
namespace {

using testing::RandomMat;
using F = Mat<float>;

constexpr int kI = 3, kD = 4, kA = 3;

NavShape Shape() {
  NavShape s;
  s.channels = 2, s.side = 2, s.classes = kI, s.attributes = kA, s.det_dim = kD;
  return s;
}

const pipeline::Json kPolicy = {{"img_emb", 2}, {"tgt_emb", 2}, {"det_emb", 3},
                                {"act_emb", 2}, {"mix", 2},     {"hidden", 3}};

// Four prior classes: 10 (seen 100 states), 11 (50), 12 (40), 13 (10);
// 10-11 together in 20 states (40% of 11's), 11-12 in 2 (5% of 12's),
// 12-13 in 1 (10% of 13's).
pipeline::Json SpSettings(pipeline::Json over = pipeline::Json::object()) {
  pipeline::Json j = SpSettingsFor("tiny");
  j["policy"] = kPolicy;
  j["gcn_hidden"] = 3, j["sp_emb"] = 2, j["join_k"] = 1, j["min_fraction"] = 0.08;
  j["prior"] = {{"classes", {10, 11, 12, 13}},
                {"attributes", {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0, 1, 1}}},
                {"seen", {100, 50, 40, 10}},
                {"co", {{0, 20, 0, 0}, {20, 0, 2, 0}, {0, 2, 0, 1}, {0, 0, 1, 0}}}};
  return MergeSettings(j, over);
}

std::unique_ptr<NavNet> MakeSp(const pipeline::Json& over = pipeline::Json::object()) {
  pipeline::Rng rng(5);  // a draw whose last GCN layer is not dead (width 1, ReLU, as SAVN's)
  auto n = MakeSpNavNet(SpSettings(over), Shape(), &rng, "test");
  EXPECT_TRUE(n.ok()) << n.status().ToString();
  return n.ok() ? n.take() : nullptr;
}

TEST(GradCheck, SpRolloutThroughTheGcnAndTheBaseline) {
  auto net = MakeSp({{"join_k", 2}});
  const auto d = testing::MakeNavRollout(Shape(), 4);
  testing::GradCheckOptions o;
  o.eps = 1e-2, o.tolerance = 4e-3, o.abs_floor = 2e-4, o.max_elements = 40;
  const auto rep = testing::CheckNavRollout(net.get(), d, o);
  EXPECT_TRUE(rep.ok) << rep.table;
  EXPECT_GT(rep.checked, 200);
  // Every GCN weight is reached (a dead last layer would show nothing).
  for (auto* p : NavParams(net.get()))
    if (p->name.rfind("gcn.", 0) == 0) {
      EXPECT_GT(p->grad.cwiseAbs().maxCoeff(), 0.0f) << p->name;
    }
}

TEST(Sp, EdgeRuleAndTheTargetJoiningByHand) {
  auto net = MakeSp();
  const auto& sp = static_cast<const SpNet&>(*net);
  // 10-11 (40% of the rarer), 12-13 (10%) related; 11-12 (5%) not.
  const float known11[kA] = {0, 1, 0}, unseen[kA] = {0.1f, 0.2f, 0.9f};
  const F a = sp.Adjacency(known11);
  F want = F::Zero(5, 5);
  want(0, 1) = want(1, 0) = want(2, 3) = want(3, 2) = 1;
  want(4, 1) = want(1, 4) = want(4, 0) = want(0, 4) = 1;  // its own class 11 and 11's relation 10
  EXPECT_EQ(a, want) << a;
  // An unseen class (12 most similar): joins 12 and 12's relation 13.
  const F b = sp.Adjacency(unseen);
  want.row(4).setZero(), want.col(4).setZero();
  want(4, 2) = want(2, 4) = want(4, 3) = want(3, 4) = 1;
  EXPECT_EQ(b, want) << b;
}

TEST(Sp, ConfigRebuildsTheSameNet) {
  auto net = MakeSp();
  auto back = LoadSpNavNet(net->ConfigJson(), "ckpt.h5");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  const auto pa = NavParams(net.get()), pb = NavParams(back.value().get());
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t k = 0; k < pa.size(); ++k) pb[k]->value = pa[k]->value;
  const auto d = testing::MakeNavRollout(Shape(), 3);
  auto ra = net->NewRollout(), rb = back.value()->NewRollout();
  F la, va, lb, vb;
  testing::RunNavRollout(*net, d, ra.get(), &la, &va);
  testing::RunNavRollout(*back.value(), d, rb.get(), &lb, &vb);
  EXPECT_EQ(la, lb);
  EXPECT_EQ(va, vb);
}

TEST(Sp, SettingsAndPriorAreCheckedAndNamed) {
  pipeline::Rng rng(1);
  pipeline::Json s = SpSettings();
  s.erase("prior");
  auto a = MakeSpNavNet(s, Shape(), &rng, "train settings: net");
  ASSERT_FALSE(a.ok());
  EXPECT_NE(a.status().message().find("prior"), std::string::npos) << a.status().ToString();
  s = SpSettings();
  s["prior"]["attributes"][1] = {1, 0};
  auto b = MakeSpNavNet(s, Shape(), &rng, "x");
  ASSERT_FALSE(b.ok());
  EXPECT_NE(b.status().message().find("row 1"), std::string::npos) << b.status().ToString();
  auto c = MakeSpNavNet(SpSettings({{"min_fraction", 0.0}}), Shape(), &rng, "x");
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.status().message().find("sp.min_fraction"), std::string::npos) << c.status().ToString();
}

pipeline::Json SavnSettings(pipeline::Json over = pipeline::Json::object()) {
  pipeline::Json j = SavnSettingsFor("tiny");
  j["policy"] = kPolicy;
  j["inner_every"] = 2, j["inner_max"] = 2, j["inner_lr"] = 0.5;
  return MergeSettings(j, over);
}

std::unique_ptr<NavNet> MakeSavn(const pipeline::Json& over = pipeline::Json::object()) {
  pipeline::Rng rng(8);  // the float check crosses ReLU kinks at other draws (up to 1 in 3 entries skipped)
  auto n = MakeSavnNavNet(SavnSettings(over), Shape(), &rng, "test");
  EXPECT_TRUE(n.ok()) << n.status().ToString();
  return n.ok() ? n.take() : nullptr;
}

TEST(GradCheck, SavnLearnedLossAndInnerLoss) {
  pipeline::Rng rng(2);
  LearnedLoss<double> phi(3, 4 + kNumActions, &rng);
  const Mat<double> h0 = RandomMat(3, 4, 11), w0 = RandomMat(6, 4, 12), b0 = RandomMat(1, 6, 13);
  Mat<double> h = h0, w = w0, b = b0, dw, db;
  std::vector<Mat<double>> grads;
  std::vector<testing::GradCheckEntry> entries{{"w", &w, &dw}, {"b", &b, &db}};
  const auto ps = phi.params();
  grads.resize(ps.size());
  for (size_t k = 0; k < ps.size(); ++k) entries.push_back({ps[k]->name + std::to_string(k), &ps[k]->value, &grads[k]});
  auto loss = [&] {
    Mat<double> a, c;
    return InnerLoss(&phi, h, w, b, &a, &c);
  };
  auto grad = [&] {
    for (auto* p : ps) p->ZeroGrad();
    InnerLoss(&phi, h, w, b, &dw, &db);
    for (size_t k = 0; k < ps.size(); ++k) grads[k] = ps[k]->grad;
  };
  testing::GradCheckOptions o;
  o.eps = 1e-6, o.tolerance = 1e-5;
  const auto rep = testing::GradCheck(o).Check(entries, loss, grad);
  EXPECT_TRUE(rep.ok) << rep.table;
  EXPECT_GT(rep.checked, 100);
}

TEST(GradCheck, SavnSecondOrderTermOfOneInnerStep) {
  // f(θ, φ) = <g, θ − lr ∇_θ L_φ(θ)>: its φ-gradient is −lr ∂φ(gᵀ∇_θ L) and
  // its θ-gradient g − lr H g, both from differences of gradients at θ ± εg.
  pipeline::Rng rng(2);
  LearnedLoss<double> phi(3, 4 + kNumActions, &rng);
  const double lr = 0.7;
  Mat<double> h = RandomMat(3, 4, 11), w = RandomMat(6, 4, 12), b = RandomMat(1, 6, 13);
  const Mat<double> gw = RandomMat(6, 4, 14), gb = RandomMat(1, 6, 15);
  const auto ps = phi.params();
  auto f = [&] {
    Mat<double> dw, db;
    InnerLoss(&phi, h, w, b, &dw, &db);
    return (gw.cwiseProduct(w - lr * dw)).sum() + (gb.cwiseProduct(b - lr * db)).sum();
  };
  const double norm = std::sqrt(gw.squaredNorm() + gb.squaredNorm()), eps = 1e-5 / norm;
  LearnedLoss<double> plus = phi, minus = phi;
  for (auto* p : plus.params()) p->ZeroGrad();
  for (auto* p : minus.params()) p->ZeroGrad();
  Mat<double> dwp, dbp, dwm, dbm;
  InnerLoss(&plus, h, Mat<double>(w + eps * gw), Mat<double>(b + eps * gb), &dwp, &dbp);
  InnerLoss(&minus, h, Mat<double>(w - eps * gw), Mat<double>(b - eps * gb), &dwm, &dbm);
  const Mat<double> hw = gw - lr * (dwp - dwm) / (2 * eps);
  for (size_t k = 0; k < ps.size(); ++k) {
    const Mat<double> an = -lr * (plus.params()[k]->grad - minus.params()[k]->grad) / (2 * eps);
    for (Eigen::Index i = 0; i < ps[k]->value.size(); i += 3) {
      double& x = ps[k]->value.data()[i];
      const double x0 = x;
      x = x0 + 1e-6;
      const double fp = f();
      x = x0 - 1e-6;
      const double fm = f();
      x = x0;
      EXPECT_NEAR(an.data()[i], (fp - fm) / 2e-6, 1e-4 * std::max(1.0, std::fabs(an.data()[i]))) << k << " " << i;
    }
  }
  for (Eigen::Index i = 0; i < w.size(); ++i) {
    double& x = w.data()[i];
    const double x0 = x;
    x = x0 + 1e-6;
    const double fp = f();
    x = x0 - 1e-6;
    const double fm = f();
    x = x0;
    EXPECT_NEAR(hw.data()[i], (fp - fm) / 2e-6, 1e-4 * std::max(1.0, std::fabs(hw.data()[i]))) << "w " << i;
  }
}

TEST(GradCheck, SavnRolloutThroughItsInnerStepsSecondOrder) {
  auto net = MakeSavn();
  const auto d = testing::MakeNavRollout(Shape(), 7);
  testing::GradCheckOptions o;
  o.eps = 1e-2, o.tolerance = 5e-3, o.abs_floor = 2e-4, o.max_elements = 40;
  const auto rep = testing::CheckNavRollout(net.get(), d, o);
  EXPECT_TRUE(rep.ok) << rep.table;
  EXPECT_GT(rep.checked, 300);
  // φ is reached, through the inner steps alone.
  double phi = 0;
  for (auto* p : NavParams(net.get()))
    if (p->name.rfind("learned_loss.", 0) == 0) phi += p->grad.cwiseAbs().sum();
  EXPECT_GT(phi, 1e-6) << "the learned loss got no gradient: no second-order path";
  auto first = MakeSavn({{"inner_lr", 0.0}});
  auto r = first->NewRollout();
  Mat<float> lo, va;
  testing::RunNavRollout(*first, d, r.get(), &lo, &va);
  for (auto* p : NavParams(first.get())) p->ZeroGrad();
  first->Backward(*r, lo, va, d.resets);
  for (auto* p : NavParams(first.get()))
    if (p->name.rfind("learned_loss.", 0) == 0) {
      EXPECT_EQ(p->grad.cwiseAbs().maxCoeff(), 0.0f) << p->name;
    }
}

TEST(Savn, AdaptsDuringAnEpisodeAndResumesIdentically) {
  auto net = MakeSavn();
  const auto d = testing::MakeNavRollout(Shape(), 7);
  auto s = net->NewState(2);
  auto r = net->NewRollout();
  net->Begin(2, 7, r.get());
  Mat<float> lo, va, w, b;
  int inner = 0;
  for (int t = 0; t < 3; ++t) net->Step(d.obs(t), s.get(), &lo, &va, r.get());
  SavnNet::Adapted(*s, 0, &w, &b, &inner);
  EXPECT_EQ(inner, 1) << "an inner step after the first 2 steps";
  const auto stats = net->TakeStats(s.get());
  ASSERT_EQ(stats.size(), 2u);
  EXPECT_EQ(stats[0].name, "inner_loss");
  EXPECT_EQ(stats[0].count, 2) << "one inner step per slot";
  EXPECT_GT(stats[0].sum, 0.0);
  const auto ps = NavParams(net.get());
  const Param<float>* actor = nullptr;
  for (auto* p : ps)
    if (p->name == "policy.actor.weight") actor = p;
  ASSERT_NE(actor, nullptr);
  EXPECT_GT((w - actor->value).norm(), 1e-6);
  std::map<std::string, Mat<float>> ex;
  s->Export(&ex, "w0/");
  auto s2 = net->NewState(2);
  ASSERT_TRUE(s2->Import(ex, "w0/", "test").ok());
  auto r2 = net->NewRollout();
  net->Begin(2, 4, r2.get());
  Mat<float> lo2, va2;
  for (int t = 3; t < 7; ++t) {
    net->Step(d.obs(t), s.get(), &lo, &va, r.get());
    net->Step(d.obs(t), s2.get(), &lo2, &va2, r2.get());
    EXPECT_EQ(lo, lo2) << "step " << t;
  }
  SavnNet::Adapted(*s2, 0, &w, &b, &inner);
  EXPECT_EQ(inner, 2) << "at most inner_max inner steps";
  ex["w0/slots"].resize(2, 3);
  EXPECT_FALSE(s2->Import(ex, "w0/", "ckpt.h5").ok());
}

TEST(GradCheck, GmanWganGpLosses) {
  pipeline::Rng rng(3);
  GmanGan<double> gan(3, 4, 5, 6, &rng);
  const Mat<double> real = RandomMat(7, 4, 21), fake = RandomMat(7, 4, 22), a = RandomMat(7, 3, 23);
  Mat<double> alpha = RandomMat(7, 1, 24).cwiseAbs();
  const Mat<double> z = RandomMat(7, 3, 25);
  for (const bool critic : {true, false}) {
    std::vector<Param<double>*> ps;
    LambdaVisitor<double> v([&](Param<double>* p) { ps.push_back(p); });
    if (critic) {
      gan.VisitCritic(&v, "critic");
    } else {
      gan.VisitGenerator(&v, "generator");
    }
    std::vector<Mat<double>> grads(ps.size());
    std::vector<testing::GradCheckEntry> entries;
    for (size_t k = 0; k < ps.size(); ++k) entries.push_back({ps[k]->name + std::to_string(k), &ps[k]->value, &grads[k]});
    auto loss = [&] {
      GmanGan<double> g = gan;
      return critic ? g.CriticLoss(real, fake, a, alpha, 10.0) : g.GeneratorLoss(z, a);
    };
    auto grad = [&] {
      for (auto* p : ps) p->ZeroGrad();
      if (critic) {
        gan.CriticLoss(real, fake, a, alpha, 10.0);
      } else {
        gan.GeneratorLoss(z, a);
      }
      for (size_t k = 0; k < ps.size(); ++k) grads[k] = ps[k]->grad;
    };
    testing::GradCheckOptions o;
    o.eps = 1e-6, o.tolerance = 1e-5;
    const auto rep = testing::GradCheck(o).Check(entries, loss, grad);
    EXPECT_TRUE(rep.ok) << (critic ? "critic" : "generator") << "\n" << rep.table;
    EXPECT_GT(rep.checked, 40);
  }
}

pipeline::Json GmanSettings(pipeline::Json over = pipeline::Json::object()) {
  pipeline::Json j = GmanSettingsFor("tiny");
  j["policy"] = kPolicy;
  j["inner_every"] = 2, j["inner_max"] = 2, j["inner_lr"] = 0.5, j["gen_hidden"] = 4, j["critic_hidden"] = 4;
  j["gan_steps"] = 300, j["gan_batch"] = 16, j["gan_lr"] = 3e-3;
  return MergeSettings(j, over);
}

std::unique_ptr<GmanNet> MakeGman() {
  pipeline::Rng rng(4);
  auto n = MakeGmanNavNet(GmanSettings(), Shape(), &rng, "test");
  EXPECT_TRUE(n.ok()) << n.status().ToString();
  return std::unique_ptr<GmanNet>(static_cast<GmanNet*>(n.take().release()));
}

TEST(GradCheck, GmanRolloutThroughItsInnerStepsWithGAndDFrozen) {
  auto net = MakeGman();
  const auto d = testing::MakeNavRollout(Shape(), 7);
  testing::GradCheckOptions o;
  o.eps = 1e-2, o.tolerance = 5e-3, o.abs_floor = 2e-4, o.max_elements = 40;
  const auto rep = testing::CheckNavRollout(net.get(), d, o, nullptr, {"generator.", "critic."});
  EXPECT_TRUE(rep.ok) << rep.table;
  EXPECT_GT(rep.checked, 150);
  std::unique_ptr<NavState> st;
  auto r = net->NewRollout();
  Mat<float> lo, va;
  testing::RunNavRollout(*net, d, r.get(), &lo, &va, &st);
  const auto stats = net->TakeStats(st.get());
  EXPECT_GT(stats[0].count, 0) << "no inner step: the check shows nothing of it";
}

TEST(Gman, PretrainingLearnsAFeaturePerAttributeVector) {
  // Two known classes with distinct attributes and distinct feature
  // clusters: after WGAN-GP, G(0, a) of each lies nearer its own cluster.
  pipeline::Rng init(4);
  auto made = MakeGmanNavNet(GmanSettings({{"gen_hidden", 16}, {"critic_hidden", 16}, {"gan_steps", 1000}, {"gan_lr", 1e-3}}),
                             Shape(), &init, "test");
  ASSERT_TRUE(made.ok());
  auto* net = static_cast<GmanNet*>(made.value().get());
  NavPretrainData data;
  const int N = 400, C = Shape().channels;
  data.features.resize(N, C), data.attributes = Mat<float>::Zero(N, kA);
  pipeline::Rng rng(8);
  for (int i = 0; i < N; ++i) {
    const int c = i % 2;
    data.attributes(i, c) = 1;
    for (int k = 0; k < C; ++k) data.features(i, k) = float((k == c ? 2.0 : 0.0) + 0.1 * rng.Normal());
    data.classes.push_back(c);
  }
  auto rep = net->PretrainGan(data, 5);
  ASSERT_TRUE(rep.ok()) << rep.status().ToString();
  EXPECT_EQ(rep.value().classes, 2);
  EXPECT_EQ(rep.value().nearest_own, 2);
  Mat<float> a = Mat<float>::Zero(2, kA);
  a(0, 0) = 1, a(1, 1) = 1;
  const Mat<float> x = net->Imagine(a);
  EXPECT_GT(x(0, 0) - x(0, 1), 0.5f) << x;
  EXPECT_GT(x(1, 1) - x(1, 0), 0.5f) << x;
  // The same seed, the same generator.
  pipeline::Rng init2(4);
  auto again = MakeGmanNavNet(GmanSettings({{"gen_hidden", 16}, {"critic_hidden", 16}, {"gan_steps", 1000}, {"gan_lr", 1e-3}}),
                              Shape(), &init2, "test");
  auto* g2 = static_cast<GmanNet*>(again.value().get());
  ASSERT_TRUE(g2->PretrainGan(data, 5).ok());
  EXPECT_EQ(g2->Imagine(a), x);
}

}  // namespace
}  // namespace zsnav::models
