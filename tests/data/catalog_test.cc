// The catalog: the paper's class splits exactly, the attribute vocabulary,
// validation of bad catalogs, and that attributes carry appearance (so an
// unseen class is findable from its attributes alone).
#include "data/catalog/catalog.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <fstream>

#include "data/catalog/appearance.h"
#include "test_paths.h"
#include "tests/support/tiny_world.h"

namespace zsnav::data {
namespace {

std::vector<std::string> Names(const Catalog& c, const std::string& fam, TargetKind k) {
  std::vector<std::string> out;
  for (int id : c.Targets(fam, k)) out.push_back(c.cls(id).name);
  return out;
}

// The paper's table "Distribution of the target objects in AI2THOR and RoboTHOR".
TEST(Catalog, SplitsAreThePapersTable) {
  const Catalog& c = Catalog::Embedded();
  EXPECT_EQ(Names(c, "thor", TargetKind::kKnown),
            (std::vector<std::string>{"AlarmClock",    "BasketBall",  "Bowl",   "Bread",  "Chair",
                                      "CreditCard",    "DeskLamp",    "Faucet", "Fridge", "GarbageCan",
                                      "HousePlant",    "LightSwitch", "Kettle", "Laptop", "Pillow",
                                      "RemoteControl", "SoapBottle",  "Sink",   "Toilet", "ToiletPaper"}));
  EXPECT_EQ(Names(c, "thor", TargetKind::kUnknown),
            (std::vector<std::string>{"Bathtub", "Book", "FloorLamp", "Microwave", "Television", "Toaster", "CellPhone",
                                      "CoffeeMachine", "Sofa", "TeddyBear"}));
  EXPECT_EQ(Names(c, "thor", TargetKind::kUnseen),
            (std::vector<std::string>{"Apple", "BaseballBat", "KeyChain", "Knife", "Boots", "Cup", "Pot", "SoapBar"}));
  EXPECT_EQ(Names(c, "robothor", TargetKind::kKnown),
            (std::vector<std::string>{"Book", "Bowl", "Chair", "Mug", "SideTable", "Laptop", "Box", "Shelf",
                                      "Television", "Sofa"}));
  EXPECT_EQ(Names(c, "robothor", TargetKind::kUnknown),
            (std::vector<std::string>{"CellPhone", "DeskLamp", "Newspaper"}));
  EXPECT_EQ(Names(c, "robothor", TargetKind::kUnseen),
            (std::vector<std::string>{"ArmChair", "Plate", "Pot", "Drawer"}));
}

TEST(Catalog, AttributesAndStructureClasses) {
  const Catalog& c = Catalog::Embedded();
  EXPECT_GE(c.num_attributes(), 30);
  EXPECT_LE(c.num_attributes(), 45);
  for (const char* n : {"CounterTop", "DiningTable", "Bed", "Shelf", "Wall", "Door", "Floor", "Sofa"})
    EXPECT_GE(c.FindClass(n), 0) << n;
  // Every class has a distinct attribute vector among targets of a family
  // (otherwise a target indicator could not tell them apart).
  for (const char* fam : {"thor", "robothor"}) {
    std::vector<std::vector<uint8_t>> seen;
    for (int k = 0; k < 3; ++k)
      for (int id : c.Targets(fam, TargetKind(k))) {
        for (const auto& s : seen) EXPECT_NE(s, c.cls(id).attributes) << fam << " " << c.cls(id).name;
        seen.push_back(c.cls(id).attributes);
      }
  }
  // Co-occurrences the paper names.
  auto near = [&](const char* a, const char* b) {
    const auto& n = c.cls(c.FindClass(a)).near;
    return std::find(n.begin(), n.end(), c.FindClass(b)) != n.end();
  };
  EXPECT_TRUE(near("CellPhone", "Laptop"));
  EXPECT_TRUE(near("Knife", "Bread"));
}

pipeline::Json EmbeddedJson() { return pipeline::Json::parse(Catalog::EmbeddedText()); }

TEST(Catalog, ClassInTwoSplitsIsRejected) {
  auto j = EmbeddedJson();
  j["splits"]["thor"]["unseen"].push_back("Bowl");
  auto c = Catalog::FromJson(j, "bad.json");
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.status().message().find("bad.json: splits.thor: class 'Bowl' is in two splits (known and unseen)"),
            std::string::npos)
      << c.status().message();
}

TEST(Catalog, BadFieldsAreRejectedWithTheirName) {
  {
    auto j = EmbeddedJson();
    j["classes"][0]["attributes"].push_back("sparkly");
    auto c = Catalog::FromJson(j, "bad.json");
    ASSERT_FALSE(c.ok());
    EXPECT_NE(c.status().message().find("attribute 'sparkly'"), std::string::npos) << c.status().message();
  }
  {
    auto j = EmbeddedJson();
    j["classes"][0]["colour"] = "red";
    auto c = Catalog::FromJson(j, "bad.json");
    ASSERT_FALSE(c.ok());
    EXPECT_NE(c.status().message().find("unknown key 'colour'"), std::string::npos) << c.status().message();
  }
  {
    auto j = EmbeddedJson();
    j["classes"][0]["dims"] = "big";
    auto c = Catalog::FromJson(j, "bad.json");
    ASSERT_FALSE(c.ok());
    EXPECT_NE(c.status().message().find("field 'dims'"), std::string::npos) << c.status().message();
  }
  {
    auto j = EmbeddedJson();
    j["splits"]["thor"]["known"].push_back("Unicorn");
    auto c = Catalog::FromJson(j, "bad.json");
    ASSERT_FALSE(c.ok());
    EXPECT_NE(c.status().message().find("unknown class 'Unicorn'"), std::string::npos);
  }
  std::string dir = testing::FreshDir("catalog_bad");
  { std::ofstream(dir + "/c.json") << "{ not json"; }
  auto c = Catalog::FromFile(dir + "/c.json");
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.status().message().find("c.json: not valid JSON"), std::string::npos);
}

TEST(Catalog, ShippedFileEqualsEmbedded) {
  auto c = Catalog::FromFile(std::string(ZSNAV_SOURCE_DIR) + "/data/catalog/catalog.json");
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_EQ(c.value().hash(), Catalog::Embedded().hash());
}

// Appearance statistics of a class: mean colour (the two material colours
// blended as the renderer's patterns do on average), log size, aspect and
// geometry, averaged over sampled instances.
Eigen::VectorXd ClassStats(const Catalog& c, const ClassDef& cls, int instances) {
  Eigen::VectorXd s = Eigen::VectorXd::Zero(8);
  pipeline::Rng rng(pipeline::SplitSeed(11, "stats", uint64_t(cls.id)));
  for (int i = 0; i < instances; ++i) {
    Appearance a = DeriveAppearance(c, cls, &rng);
    for (int k = 0; k < 3; ++k) s[k] += 0.7 * a.color_a[size_t(k)] + 0.3 * a.color_b[size_t(k)];
    s[3] += a.shininess;
    s[4] += std::log(cls.dims[2] * a.scale[2] + 0.01);
    s[5] += std::log(std::max(cls.dims[0] * a.scale[0], cls.dims[1] * a.scale[1]) + 0.01);
    s[6] += a.shape == Shape::kBox ? 1 : 0;
    s[7] += a.screen ? 1 : 0;
  }
  return s / instances;
}

// The generator learns what an attribute looks like from KNOWN classes only,
// so every attribute of an unknown or unseen class has a known holder.
TEST(Catalog, EveryUnlabeledAttributeHasAKnownHolder) {
  const Catalog& c = Catalog::Embedded();
  for (const char* fam : {"thor", "robothor"}) {
    std::vector<uint8_t> held(size_t(c.num_attributes()), 0);
    for (int id : c.Targets(fam, TargetKind::kKnown))
      for (int a = 0; a < c.num_attributes(); ++a) held[size_t(a)] |= c.cls(id).attributes[size_t(a)];
    for (TargetKind k : {TargetKind::kUnknown, TargetKind::kUnseen})
      for (int id : c.Targets(fam, k))
        for (int a = 0; a < c.num_attributes(); ++a)
          EXPECT_TRUE(!c.cls(id).Has(a) || held[size_t(a)])
              << fam << " " << c.cls(id).name << ": '" << c.attribute_names()[size_t(a)] << "' has no known holder";
  }
}

// The zero-shot premise: a ridge regression from attributes to appearance,
// fitted on what training sees (known and unknown targets and the context
// classes), predicts each unseen class better than chance (a random training
// class's appearance), class by class so that no good class hides a bad one.
TEST(Catalog, AttributesPredictEachUnseenAppearance) {
  const Catalog& c = Catalog::Embedded();
  for (const char* fam : {"thor", "robothor"}) {
    std::vector<int> train;
    for (int k = 0; k < 2; ++k)
      for (int id : c.Targets(fam, TargetKind(k))) train.push_back(id);
    for (const auto& cls : c.classes())
      if (c.Kind(fam, cls.id) == TargetKind::kNone && cls.kind != "structure") train.push_back(cls.id);
    const int A = c.num_attributes();
    Eigen::MatrixXd X(train.size(), A + 1), Y(train.size(), 8);
    for (size_t i = 0; i < train.size(); ++i) {
      for (int a = 0; a < A; ++a) X(long(i), a) = c.cls(train[i]).attributes[size_t(a)];
      X(long(i), A) = 1;
      Y.row(long(i)) = ClassStats(c, c.cls(train[i]), 30).transpose();
    }
    Eigen::MatrixXd W =
        (X.transpose() * X + 0.3 * Eigen::MatrixXd::Identity(A + 1, A + 1)).ldlt().solve(X.transpose() * Y);
    for (int id : c.Targets(fam, TargetKind::kUnseen)) {
      Eigen::VectorXd x(A + 1);
      for (int a = 0; a < A; ++a) x[a] = c.cls(id).attributes[size_t(a)];
      x[A] = 1;
      Eigen::VectorXd truth = ClassStats(c, c.cls(id), 30);
      double err = (W.transpose() * x - truth).squaredNorm(), chance = 0;
      for (long i = 0; i < Y.rows(); ++i) chance += (Y.row(i).transpose() - truth).squaredNorm() / double(Y.rows());
      std::printf("%s %-12s error %.4f vs chance %.4f (ratio %.2f)\n", fam, c.cls(id).name.c_str(), err, chance,
                  err / chance);
      EXPECT_LT(err, 0.5 * chance) << fam << " " << c.cls(id).name;
    }
  }
}

}  // namespace
}  // namespace zsnav::data
