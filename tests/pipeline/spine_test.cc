// The pipeline spine: strict configs, hashing and seeds, HDF5 round trips,
// atomic artifacts with provenance, up-to-date checks, bad files.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <vector>

#include "pipeline/artifact.h"
#include "pipeline/h5.h"
#include "pipeline/json_config.h"
#include "pipeline/rng.h"
#include "tests/support/tiny_world.h"

namespace zsnav::pipeline {
namespace {

TEST(JsonFields, ReadsKnownFieldsAndRejectsUnknownKeys) {
  Json j = Json::parse(R"({"a": 3, "b": "x", "typo": 1})");
  int a = 0;
  std::string b;
  JsonFields f(j, "cfg.json");
  f.Get("a", &a);
  f.Get("b", &b);
  Status s = f.Finish();
  EXPECT_EQ(a, 3);
  EXPECT_EQ(b, "x");
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("cfg.json"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("'typo'"), std::string::npos) << s.message();
}

TEST(JsonFields, WrongTypeNamesFieldExpectedAndFound) {
  Json j = Json::parse(R"({"a": "three"})");
  int a = 7;
  JsonFields f(j, "cfg.json");
  f.Get("a", &a);
  Status s = f.Finish();
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(a, 7);  // default kept
  EXPECT_NE(s.message().find("field 'a': expected an integer, got string"), std::string::npos) << s.message();
}

TEST(Rng, SameSeedSameDrawsAndSplitStreamsDiffer) {
  Rng a(SplitSeed(1, "scene", 5)), b(SplitSeed(1, "scene", 5)), c(SplitSeed(1, "scene", 6));
  bool any_diff = false;
  for (int i = 0; i < 100; ++i) {
    uint64_t x = a.Next();
    EXPECT_EQ(x, b.Next());
    any_diff |= x != c.Next();
  }
  EXPECT_TRUE(any_diff);
  Rng r(3);
  for (int i = 0; i < 1000; ++i) {
    double u = r.Uniform();
    EXPECT_GE(u, 0.0);
    EXPECT_LT(u, 1.0);
    EXPECT_LT(r.Below(7), 7u);
  }
}

// The weighted draw follows its weights: over 200,000 draws each index's
// frequency is within 5 standard errors of w_i / Σ w, a zero weight is never
// drawn, the same seed gives the same indices, and equal weights draw
// exactly what rng.Below draws from the same stream.
TEST(WeightedIndex, DrawsInProportionToTheWeights) {
  const std::vector<double> w = {0, 1, 3, 0, 6, 0.5, 0};
  const WeightedIndex pick(w);
  EXPECT_DOUBLE_EQ(pick.total(), 10.5);
  Rng r(SplitSeed(1, "weighted", 0)), again(SplitSeed(1, "weighted", 0));
  std::vector<int> n(w.size());
  const int draws = 200000;
  for (int i = 0; i < draws; ++i) {
    const size_t k = pick(&r);
    ASSERT_LT(k, w.size());
    ASSERT_EQ(k, pick(&again));
    ++n[k];
  }
  for (size_t k = 0; k < w.size(); ++k) {
    const double p = w[k] / 10.5;
    if (p == 0) {
      EXPECT_EQ(n[k], 0) << k;
      continue;
    }
    EXPECT_NEAR(double(n[k]) / draws, p, 5 * std::sqrt(p * (1 - p) / draws)) << k;
  }
  const WeightedIndex even(std::vector<double>(7, 1.0));
  Rng u(SplitSeed(1, "weighted", 1)), b(SplitSeed(1, "weighted", 1));
  for (int i = 0; i < 10000; ++i) ASSERT_EQ(even(&u), b.Below(7)) << i;
  EXPECT_DEATH(WeightedIndex({1, -1}), "weight -1");
  EXPECT_DEATH(WeightedIndex({0, 0}), "sum to 0");
}

TEST(Hash, Fnv1aKnownValue) {
  // FNV-1a 64 of "a" is 0xaf63dc4c8601ec8c.
  EXPECT_EQ(HashHex(Fnv1a("a")), "af63dc4c8601ec8c");
}

TEST(H5File, RoundTripAndShapeErrors) {
  std::string dir = testing::FreshDir("spine_h5");
  std::string path = dir + "/a.h5";
  {
    auto f = H5File::Create(path);
    ASSERT_TRUE(f.ok());
    std::vector<float> v = {1, 2, 3, 4, 5, 6};
    ASSERT_TRUE(f.value().Write("/g/x", Dims{2, 3}, v.data()).ok());
    ASSERT_TRUE(f.value().SetAttr("/", "s", std::string("hello")).ok());
    ASSERT_TRUE(f.value().SetAttr("/", "i", int64_t{42}).ok());
  }
  auto f = H5File::Open(path);
  ASSERT_TRUE(f.ok());
  std::vector<float> v;
  Dims d;
  ASSERT_TRUE(f.value().Read("/g/x", &v, &d, {2, 3}).ok());
  EXPECT_EQ(v[5], 6.f);
  EXPECT_EQ(f.value().GetAttrString("/", "s").value(), "hello");
  EXPECT_EQ(f.value().GetAttrInt("/", "i").value(), 42);
  Status bad = f.value().Read("/g/x", &v, &d, {3, 3});
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.message().find("a.h5:/g/x: expected shape (3,3), got (2,3)"), std::string::npos) << bad.message();
  std::vector<int32_t> wrong;
  Status type = f.value().Read("/g/x", &wrong);
  ASSERT_FALSE(type.ok());
  EXPECT_NE(type.message().find("expected int32, got float32"), std::string::npos) << type.message();
  EXPECT_FALSE(f.value().Read("/missing", &v).ok());
}

TEST(H5Rows, ReadsRowBlocksAsTheWholeReadDoes) {
  std::string dir = testing::FreshDir("spine_h5rows");
  std::vector<float> v(7 * 5);
  for (size_t i = 0; i < v.size(); ++i) v[i] = 0.25f * float(i) - 3.0f;  // exact in float16
  {
    auto f = H5File::Create(dir + "/r.h5");
    ASSERT_TRUE(f.ok());
    DatasetOptions chunked;
    chunked.chunk = {1, 5};
    DatasetOptions half = chunked;
    half.float16 = true;
    ASSERT_TRUE(f.value().Write("/contiguous", Dims{7, 5}, v.data()).ok());
    ASSERT_TRUE(f.value().Write("/chunked", Dims{7, 5}, v.data(), chunked).ok());
    ASSERT_TRUE(f.value().Write("/half", Dims{7, 5}, v.data(), half).ok());
    ASSERT_TRUE(f.value().Write("/flat", Dims{35}, v.data()).ok());
    ASSERT_TRUE(f.value().Close().ok());
  }
  auto f = H5File::Open(dir + "/r.h5");
  ASSERT_TRUE(f.ok());
  for (const char* name : {"/contiguous", "/chunked", "/half"}) {
    auto r = H5Rows::Open(f.value(), name);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r.value().rows(), 7u);
    EXPECT_EQ(r.value().cols(), 5u);
    for (hsize_t row0 : {0, 3, 6}) {
      const hsize_t n = row0 == 6 ? 1 : 2;
      std::vector<float> out(n * 5, -1.0f);
      ASSERT_TRUE(r.value().Read(row0, n, out.data()).ok());
      for (size_t i = 0; i < out.size(); ++i) EXPECT_EQ(out[i], v[row0 * 5 + i]) << name << " row " << row0;
    }
    Status past = r.value().Read(6, 2, std::vector<float>(10).data());
    ASSERT_FALSE(past.ok());
    EXPECT_NE(past.ToString().find(std::string("r.h5:") + name), std::string::npos) << past.ToString();
  }
  auto flat = H5Rows::Open(f.value(), "/flat");
  ASSERT_FALSE(flat.ok());
  EXPECT_NE(flat.status().ToString().find("2-D"), std::string::npos) << flat.status().ToString();
}

TEST(H5File, TruncatedAndForeignFilesAreDataErrors) {
  std::string dir = testing::FreshDir("spine_bad");
  { std::ofstream(dir + "/foreign.h5") << "this is not hdf5"; }
  auto f = H5File::Open(dir + "/foreign.h5");
  ASSERT_FALSE(f.ok());
  EXPECT_EQ(f.status().code(), Status::Code::kDataError);
  EXPECT_NE(f.status().message().find("foreign.h5: not an HDF5 file"), std::string::npos);
  // A real artifact cut in half.
  {
    auto g = H5File::Create(dir + "/full.h5");
    std::vector<int32_t> big(100000, 7);
    ASSERT_TRUE(g.value().Write("/x", big).ok());
  }
  std::string bytes = testing::ReadBytes(dir + "/full.h5");
  { std::ofstream(dir + "/cut.h5", std::ios::binary) << bytes.substr(0, bytes.size() / 2); }
  auto c = H5File::Open(dir + "/cut.h5");
  if (c.ok()) {
    std::vector<int32_t> v;
    EXPECT_FALSE(c.value().Read("/x", &v).ok());
  } else {
    EXPECT_EQ(c.status().code(), Status::Code::kDataError);
  }
  EXPECT_EQ(H5File::Open(dir + "/none.h5").status().code(), Status::Code::kNotFound);
}

Provenance TestProvenance(const std::string& config) {
  Provenance p;
  p.stage = "test";
  p.schema_version = 3;
  p.config_json = config;
  p.inputs["in"] = "abc";
  return p;
}

TEST(Artifact, CommitRenamesAndMarksComplete) {
  std::string dir = testing::FreshDir("spine_artifact");
  std::string path = dir + "/sub/out.h5";
  Provenance p = TestProvenance("{\"k\":1}");
  EXPECT_FALSE(IsUpToDate(path, p));
  {
    ArtifactWriter w;
    ASSERT_TRUE(w.Open(path, p).ok());
    EXPECT_TRUE(FileExists(path + ".partial"));
    EXPECT_FALSE(FileExists(path));
    ASSERT_TRUE(w.Commit().ok());
  }
  EXPECT_TRUE(FileExists(path));
  EXPECT_FALSE(FileExists(path + ".partial"));
  EXPECT_TRUE(IsUpToDate(path, p));
  EXPECT_FALSE(IsUpToDate(path, TestProvenance("{\"k\":2}")));  // config changed
  auto info = CheckArtifact(path, "test", 3);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info.value().fingerprint, p.Fingerprint());
  auto wrong = CheckArtifact(path, "test", 4);
  ASSERT_FALSE(wrong.ok());
  EXPECT_NE(wrong.status().message().find("zsnav_schema_version: expected 4, got 3"), std::string::npos);
  auto other = CheckArtifact(path, "render", 3);
  EXPECT_NE(other.status().message().find("zsnav_stage: expected 'render', got 'test'"), std::string::npos);
}

TEST(Artifact, AbandonedWriterLeavesNothing) {
  std::string dir = testing::FreshDir("spine_abandon");
  std::string path = dir + "/out.h5";
  {
    ArtifactWriter w;
    ASSERT_TRUE(w.Open(path, TestProvenance("{}")).ok());
    // an error happens here: no Commit()
  }
  EXPECT_FALSE(FileExists(path));
  EXPECT_FALSE(FileExists(path + ".partial"));
}

TEST(Artifact, IncompleteFileIsNotUpToDate) {
  std::string dir = testing::FreshDir("spine_incomplete");
  std::string path = dir + "/out.h5";
  Provenance p = TestProvenance("{}");
  {
    auto f = H5File::Create(path);
    ASSERT_TRUE(f.value().SetAttr("/", "zsnav_stage", std::string("test")).ok());
  }
  EXPECT_FALSE(IsUpToDate(path, p));
  auto info = CheckArtifact(path, "test", 3);
  ASSERT_FALSE(info.ok());
  EXPECT_NE(info.status().message().find("incomplete"), std::string::npos);
}

TEST(WriteFileAtomic, ReplacesWholeFile) {
  std::string dir = testing::FreshDir("spine_atomic");
  ASSERT_TRUE(WriteFileAtomic(dir + "/a.json", "{\"x\": 1}").ok());
  ASSERT_TRUE(WriteFileAtomic(dir + "/a.json", "{}").ok());
  EXPECT_EQ(testing::ReadBytes(dir + "/a.json"), "{}");
  EXPECT_FALSE(FileExists(dir + "/a.json.partial"));
  auto bad = ReadJsonFile(dir + "/nope.json");
  EXPECT_EQ(bad.status().code(), Status::Code::kNotFound);
  { std::ofstream(dir + "/broken.json") << "{\"x\": "; }
  auto broken = ReadJsonFile(dir + "/broken.json");
  ASSERT_FALSE(broken.ok());
  EXPECT_NE(broken.status().message().find("broken.json: not valid JSON"), std::string::npos);
}

}  // namespace
}  // namespace zsnav::pipeline
