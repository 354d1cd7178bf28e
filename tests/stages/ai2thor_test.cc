// The AI2-THOR offline format: export -> import -> evaluate and export again,
// Python (h5py + networkx) reading our export, a hand-made SAVN folder, and
// every bad-input case.
#include "stages/formats/ai2thor.h"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <filesystem>
#include <fstream>

#include "graph/state_graph.h"
#include "pipeline/artifact.h"
#include "pipeline/h5.h"
#include "stages/eval/evaluate.h"
#include "stages/world/world_stages.h"
#include "test_paths.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

namespace fs = std::filesystem;
using pipeline::Json;

class Ai2thorTest : public ::testing::Test {
 protected:
  void SetUp() override { ZSNAV_SKIP_WITHOUT_OSMESA(); }
};

void ExpectOracleFull(const std::string& world, const std::string& split) {
  EvalOptions o;
  o.world = world, o.agent = "oracle", o.split = split, o.seeds = 1;
  auto r = Evaluate(o, nullptr);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  int episodes = 0;
  for (const auto& row : r.value()["rows"]) {
    if (row["episodes"].get<int>() == 0) continue;
    EXPECT_DOUBLE_EQ(row["sr"].get<double>(), 100.0) << row.dump();
    EXPECT_DOUBLE_EQ(row["spl"].get<double>(), 100.0) << row.dump();
    if (row["kind"] == "all" && row["bucket"] == "L>=1") episodes = row["episodes"].get<int>();
  }
  EXPECT_GT(episodes, 0);
}

// Files of an export, relative path -> bytes.
std::map<std::string, std::string> ExportFiles(const std::string& dir) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) out[fs::relative(e.path(), dir).string()] = testing::ReadBytes(e.path().string());
  return out;
}

TEST_F(Ai2thorTest, ExportImportEvaluateAndExportAgain) {
  std::string world = testing::TinyWorld("thor");
  std::string dir = testing::FreshDir("ai2thor_roundtrip");
  ASSERT_TRUE(ExportAi2thor(world, dir + "/e1", nullptr).ok());
  for (const char* f : {"grid.json", "graph.json", "visible_object_map.json", "visible_object_map_1.5.json",
                        "images.hdf5", "depth.hdf5", "optimal_action.json", "metadata.json", "zsnav_provenance.json"})
    EXPECT_TRUE(fs::exists(dir + "/e1/FloorPlan26/" + f)) << f;
  // Keys: never a negative zero.
  EXPECT_EQ(testing::ReadBytes(dir + "/e1/FloorPlan26/graph.json").find("-0.00"), std::string::npos);
  std::string lost;
  ASSERT_TRUE(ImportAi2thor(dir + "/e1", dir + "/w", &lost).ok());
  EXPECT_NE(lost.find("instance masks"), std::string::npos);
  EXPECT_EQ(std::count(lost.begin(), lost.end(), '\n'), 0);  // one line
  ExpectOracleFull(dir + "/w", "val");
  ExpectOracleFull(dir + "/w", "test");
  ASSERT_TRUE(ExportAi2thor(dir + "/w", dir + "/e2", nullptr).ok());
  auto a = ExportFiles(dir + "/e1"), b = ExportFiles(dir + "/e2");
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [name, bytes] : a) EXPECT_TRUE(b[name] == bytes) << name << " differs after export/import/export";
  // Stages that need geometry refuse the imported world, saying why.
  auto cfg = LoadWorld(dir + "/w").value();
  bool skipped = false;
  Status s = RunRenderStage(dir + "/w", cfg, data::ListScenes(cfg)[0], {}, &skipped);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("imported from AI2-THOR offline data"), std::string::npos) << s.message();
}

TEST_F(Ai2thorTest, PythonH5pyAndNetworkxReadTheExport) {
  if (std::system("/usr/bin/python3 -c 'import h5py, networkx' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "Debian's python3-h5py / python3-networkx not installed (make deps installs them)";
  std::string world = testing::TinyWorld("thor");
  std::string dir = testing::FreshDir("ai2thor_python");
  ASSERT_TRUE(ExportAi2thor(world, dir + "/e", nullptr).ok());
  std::string cmd = std::string("/usr/bin/python3 ") + ZSNAV_SOURCE_DIR + "/tests/python/check_ai2thor_export.py " +
                    dir + "/e " + world + " > " + dir + "/py.txt 2>&1";
  int rc = std::system(cmd.c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 0) << testing::ReadBytes(dir + "/py.txt");
  EXPECT_NE(testing::ReadBytes(dir + "/py.txt").find("0 failures"), std::string::npos);
}

// A hand-made folder in the SAVN layout: a 3x2 cell room, one Bowl, no
// images, depth or metadata; the kitchen name with savn's _physics suffix.
void WriteSavnFolder(const std::string& root, const std::string& folder) {
  const std::string d = root + "/" + folder;
  fs::create_directories(d);
  Json nodes = Json::array(), links = Json::array(), grid = Json::array();
  auto key = [](int i, int j, int r, int h) { return graph::StateKey(0.25 * i, -0.5 + 0.25 * j, r * 45, h * 30); };
  const int kDi[8] = {0, 1, 1, 1, 0, -1, -1, -1}, kDj[8] = {1, 1, 0, -1, -1, -1, 0, 1};
  for (int j = 0; j < 2; ++j)
    for (int i = 0; i < 3; ++i) {
      grid.push_back({{"x", 0.25 * i}, {"y", 0.9009995}, {"z", -0.5 + 0.25 * j}});
      for (int r = 0; r < 8; ++r)
        for (int h = 0; h < 2; ++h) {
          nodes.push_back({{"id", key(i, j, r, h)}});
          links.push_back({{"source", key(i, j, r, h)}, {"target", key(i, j, (r + 1) % 8, h)}});
          links.push_back({{"source", key(i, j, r, h)}, {"target", key(i, j, (r + 7) % 8, h)}});
          links.push_back({{"source", key(i, j, r, h)}, {"target", key(i, j, r, 1 - h)}});
          int ti = i + kDi[r], tj = j + kDj[r];
          bool diag = kDi[r] != 0 && kDj[r] != 0;
          if (ti >= 0 && ti < 3 && tj >= 0 && tj < 2 && !diag)
            links.push_back({{"source", key(i, j, r, h)}, {"target", key(ti, tj, r, h)}});
        }
    }
  std::ofstream(d + "/graph.json") << Json{
      {"directed", true},
      {"multigraph", false},
      {"graph", Json::object()},
      {"nodes", nodes},
      {"links", links}}.dump();
  std::ofstream(d + "/grid.json") << grid.dump();
  // The Bowl on a counter east of the room: seen from the east column facing east.
  std::ofstream(d + "/visible_object_map.json")
      << Json{{"Bowl|+00.85|+00.92|-00.40", {key(2, 0, 2, 0), key(2, 0, 2, 1), key(2, 1, 2, 1)}}}.dump();
}

TEST_F(Ai2thorTest, HandMadeSavnFolderImportsAndEvaluates) {
  std::string dir = testing::FreshDir("ai2thor_savn");
  WriteSavnFolder(dir + "/in", "FloorPlan28_physics");
  std::string lost;
  Status s = ImportAi2thor(dir + "/in", dir + "/w", &lost);
  ASSERT_TRUE(s.ok()) << s.ToString();
  EXPECT_NE(lost.find("images"), std::string::npos);
  EXPECT_NE(lost.find("no metadata.json"), std::string::npos);
  auto cfg = LoadWorld(dir + "/w").value();
  ASSERT_EQ(cfg.scene_names, std::vector<std::string>{"FloorPlan28"});
  ExpectOracleFull(dir + "/w", "test");
  // Our export of it keeps the files it has.
  ASSERT_TRUE(ExportAi2thor(dir + "/w", dir + "/e", nullptr).ok());
  EXPECT_TRUE(fs::exists(dir + "/e/FloorPlan28/graph.json"));
  EXPECT_FALSE(fs::exists(dir + "/e/FloorPlan28/images.hdf5"));
  auto grid = pipeline::ReadJsonFile(dir + "/e/FloorPlan28/grid.json").value();
  EXPECT_EQ(grid.size(), 6u);
  EXPECT_DOUBLE_EQ(grid[0]["y"].get<double>(), 0.9009995);
}

// Each bad input: one line naming the file and the offending key; nothing
// under the final output name.
void ExpectImportError(const std::string& in, const std::string& out, const std::vector<std::string>& needles) {
  std::string lost;
  Status s = ImportAi2thor(in, out, &lost);
  ASSERT_FALSE(s.ok());
  for (const auto& n : needles) EXPECT_NE(s.message().find(n), std::string::npos) << s.message() << " lacks " << n;
  EXPECT_EQ(s.message().find('\n'), std::string::npos);
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(fs::exists(out + ".partial"));
}

TEST_F(Ai2thorTest, BadInputsAreOneLineErrorsAndWriteNothing) {
  std::string dir = testing::FreshDir("ai2thor_bad");
  {  // a required file missing
    WriteSavnFolder(dir + "/a", "FloorPlan1");
    fs::remove(dir + "/a/FloorPlan1/graph.json");
    ExpectImportError(dir + "/a", dir + "/wa", {"FloorPlan1: graph.json missing"});
  }
  {  // graph.json that does not parse
    WriteSavnFolder(dir + "/b", "FloorPlan1");
    std::ofstream(dir + "/b/FloorPlan1/graph.json") << "{\"nodes\": [";
    ExpectImportError(dir + "/b", dir + "/wb", {"FloorPlan1/graph.json: not valid JSON"});
  }
  {  // a state key in the wrong form
    WriteSavnFolder(dir + "/c", "FloorPlan1");
    auto j = pipeline::ReadJsonFile(dir + "/c/FloorPlan1/graph.json").value();
    j["nodes"][3]["id"] = "0.250|-0.50|0|30";
    std::ofstream(dir + "/c/FloorPlan1/graph.json") << j.dump();
    ExpectImportError(dir + "/c", dir + "/wc", {"graph.json", "'0.250|-0.50|0|30'", "%.2f|%.2f|%d|%d"});
  }
  {  // images.hdf5 with a key that is not in the graph
    WriteSavnFolder(dir + "/d", "FloorPlan1");
    auto f = pipeline::H5File::Create(dir + "/d/FloorPlan1/images.hdf5");
    std::vector<uint8_t> img(4 * 4 * 3, 7);
    ASSERT_TRUE(f.value().Write("/5.00|5.00|0|0", pipeline::Dims{4, 4, 3}, img.data()).ok());
    ASSERT_TRUE(f.value().Close().ok());
    ExpectImportError(dir + "/d", dir + "/wd", {"images.hdf5", "'5.00|5.00|0|0'", "not a state of graph.json"});
  }
  {  // a visible map naming a state the graph lacks
    WriteSavnFolder(dir + "/e", "FloorPlan1");
    std::ofstream(dir + "/e/FloorPlan1/visible_object_map.json")
        << R"({"Bowl|+00.85|+00.92|-00.40": ["9.00|9.00|0|0"]})";
    ExpectImportError(dir + "/e", dir + "/we", {"visible_object_map.json", "'9.00|9.00|0|0'"});
  }
  // No scene folder at all.
  fs::create_directories(dir + "/empty/notes");
  ExpectImportError(dir + "/empty", dir + "/wf", {"no scene folder"});
  // Export of a non-world.
  Status s = ExportAi2thor(dir + "/empty", dir + "/out", nullptr);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("world.json: missing"), std::string::npos);
  EXPECT_FALSE(fs::exists(dir + "/out"));
  EXPECT_FALSE(fs::exists(dir + "/out.partial"));
}

}  // namespace
}  // namespace zsnav::stages
