// The paper's tables as make targets, end to end on the pretrained tiny
// world: `make paper-table TABLE=table2` trains every agent with two
// seeds (60k steps each: the chain, not the figures), selects, evaluates on test and writes tables/table2.md and .json
// (mean ± std over seeds, a 95% bootstrap interval over episodes that holds
// the mean, the paper's numbers beside); a second run redoes nothing. And
// supp2 re-evaluates LWMCM with the ground-truth CLS and `make report`
// checks the claims, lists the artifacts and times and draws Fig. 7. And
// `zsnav table`'s refusals name the file and the field; evaluation records
// trajectories that `zsnav draw` maps and films; plots' ticks are round.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "pipeline/artifact.h"
#include "stages/eval/draw.h"
#include "stages/eval/evaluate.h"
#include "stages/eval/report.h"
#include "stages/eval/tables.h"
#include "stages/nav/plot.h"
#include "test_paths.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

int64_t MTime(const std::string& p) {
  struct stat st {};
  return stat(p.c_str(), &st) == 0 ? int64_t(st.st_mtim.tv_sec) * 1000000000 + st.st_mtim.tv_nsec : -1;
}

TEST(Tables, Table2TargetEndToEndOnTheTinyWorld) {
  ZSNAV_SKIP_WITHOUT_OSMESA();
  const std::string dir = testing::FreshDir("table2_tiny") + "/world";
  ASSERT_EQ(std::system(("cp -r '" + testing::PretrainedTinyWorld() + "' '" + dir + "'").c_str()), 0);
  const std::string make = "make --no-print-directory -C '" + std::string(ZSNAV_SOURCE_DIR) +
                           "' paper-table TABLE=table2 PROFILE=tiny SKIP_BUILD=1 TABLE_SEEDS='1 2' TRAIN_FLAGS='--steps 60000' WORLD='" + dir +
                           "' ZSNAV='" + ZSNAV_BINARY + "' > '" + dir + "/../make.log' 2>&1";
  ASSERT_EQ(std::system(make.c_str()), 0) << testing::ReadBytes(dir + "/../make.log");
  std::ifstream in(dir + "/tables/table2.json");
  ASSERT_TRUE(in.good());
  pipeline::Json t;
  in >> t;
  EXPECT_NE(testing::ReadBytes(dir + "/tables/table2.md").find("| Baseline | known |"), std::string::npos);
  std::map<std::string, int> kinds;
  for (const auto& r : t["rows"]) {
    kinds[r["label"].get<std::string>()] += 1;
    const double sr = r["sr"], lo = r["sr_ci95"][0], hi = r["sr_ci95"][1];
    EXPECT_LE(lo, sr + 1e-9) << r.dump();
    EXPECT_GE(hi, sr - 1e-9) << r.dump();
    if (r["label"] != "Random") {
      EXPECT_EQ(r["seeds"], 2) << r.dump();
      EXPECT_EQ(r["spread_over"], "training seeds");
    }
    if (r["label"] == "Baseline" && r["kind"] == "known") {
      EXPECT_DOUBLE_EQ(r["paper"]["sr"].get<double>(), 52.20);
    }
    if (r["kind"] == "all") {
      EXPECT_FALSE(r.contains("paper"));  // the paper reports no "all"
    }
  }
  for (const char* label : {"Random", "Baseline", "SP", "SAVN", "GMAN", "LWMCM"}) EXPECT_EQ(kinds[label], 4) << label;
  EXPECT_GT(testing::ReadBytes(dir + "/tables/table2_curves.png").size(), 1000u) << "no learning-curve plot";
  // Nothing is redone (the world's stages, checked above, not again).
  const int64_t before = MTime(dir + "/runs/sp_s1.test.json");
  ASSERT_GT(before, 0);
  const std::string again = make.substr(0, make.find(" > ")) + " TABLE_PREREQ= > '" + dir + "/../make.log' 2>&1";
  ASSERT_EQ(std::system(again.c_str()), 0) << testing::ReadBytes(dir + "/../make.log");
  EXPECT_EQ(MTime(dir + "/runs/sp_s1.test.json"), before);
  EXPECT_EQ(testing::ReadBytes(dir + "/../make.log").find("[table] sp seed 1"), std::string::npos);

  // supp2 evaluates LWMCM's checkpoints again with the ground-truth CLS
  // (no training); the report checks the claims on both tables.
  const std::string tail = " TABLE_PREREQ= > '" + dir + "/../make.log' 2>&1";
  const std::string supp2 = again.substr(0, again.find(" TABLE_PREREQ= >"));
  ASSERT_EQ(std::system((std::string(supp2).replace(supp2.find("TABLE=table2"), 12, "TABLE=supp2") + tail).c_str()), 0)
      << testing::ReadBytes(dir + "/../make.log");
  EXPECT_EQ(testing::ReadBytes(dir + "/../make.log").find("[table] lwmcm seed"), std::string::npos);  // not retrained
  EXPECT_NE(testing::ReadBytes(dir + "/tables/supp2.md").find("| LWMCM (UOI GT) | unseen |"), std::string::npos);
  pipeline::Json gt = pipeline::ReadJsonFile(dir + "/runs/lwmcm_gt_s1.test.json").take();
  EXPECT_EQ(gt["uoi_cls"], "ground_truth");
  const std::string report = std::string(supp2).replace(supp2.find("paper-table TABLE=table2"), 24, "report REPORT_TABLES=");
  ASSERT_EQ(std::system((report + tail).c_str()), 0) << testing::ReadBytes(dir + "/../make.log");
  const std::string page = testing::ReadBytes(dir + "/report/README.md");
  for (const char* want : {"| table2 | LWMCM − Baseline | unseen |", "| table2 | known SR within 2 points",
                           "| supp2 | the UOI's ground truth over the UOI | unseen |", "### supp2", "| tfg.h5 | tfg |",
                           "uoi_buffers_gt/ (", "| stage uoi-buffers-gt |", "| train lwmcm_s1.h5 |", "![Fig. 7: test episode"})
    EXPECT_NE(page.find(want), std::string::npos) << want << "\n" << page;
  pipeline::Json rj = pipeline::ReadJsonFile(dir + "/report/report.json").take();
  ASSERT_FALSE(rj["figures"].empty());
  int panels = 0;
  for (const auto& f : rj["figures"])
    if (f["path"].get<std::string>().find("fig7_") != std::string::npos) {
      ++panels;
      EXPECT_GT(testing::ReadBytes(dir + "/" + f["path"].get<std::string>()).size(), 1000u) << f.dump();
    }
  EXPECT_EQ(panels, 3);
  EXPECT_GT(testing::ReadBytes(dir + "/" + rj["video"].get<std::string>()).size(), 10000u) << rj["video"];
}

// A claim holds when its sign is the paper's and the intervals are apart;
// the stage times are kept per stage, the last run's.
TEST(Report, VerdictsAndStageTimes) {
  const double a[2] = {40, 50}, b[2] = {20, 30}, c[2] = {35, 45};
  EXPECT_EQ(ClaimVerdict(20, 19, a, b), "holds");
  EXPECT_EQ(ClaimVerdict(5, 19, a, c), "same sign, within the intervals");
  EXPECT_EQ(ClaimVerdict(-5, 19, b, a), "does not hold");
  EXPECT_EQ(ClaimVerdict(0, 19, a, a), "does not hold");
  const std::string dir = testing::FreshDir("report_times");
  ASSERT_TRUE(RecordStageTime(dir, "tfg", 12.5, 1, 0).ok());
  ASSERT_TRUE(RecordStageTime(dir, "render", 3, 4, 2).ok());
  ASSERT_TRUE(RecordStageTime(dir, "tfg", 7, 1, 0).ok());
  pipeline::Json t = pipeline::ReadJsonFile(TimingsPath(dir)).take();
  EXPECT_EQ(t["tfg"]["seconds"], 7.0);
  EXPECT_EQ(t["render"]["up_to_date"], 2);
  EXPECT_EQ(t.size(), 2u);
}

TEST(Tables, RefusalsNameTheFileAndTheField) {
  const std::string dir = testing::FreshDir("table_refusals");
  ASSERT_TRUE(pipeline::WriteFileAtomic(dir + "/old.json", R"({"rows": []})").ok());
  TableOptions o;
  o.name = "table2";
  o.rows = {{"Baseline", {dir + "/old.json"}}};
  auto r = MakeTable(o, nullptr);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find(dir + "/old.json: field episode_results missing"), std::string::npos)
      << r.status().ToString();
  EXPECT_FALSE(ParseTableRow("Baseline").ok());
  auto row = ParseTableRow("SP=a.json,b.json");
  ASSERT_TRUE(row.ok());
  EXPECT_EQ(row.value().files.size(), 2u);
  EXPECT_TRUE(PaperNumbers("table3", "GMAN", "unknown").is_null());  // the paper has none
  EXPECT_DOUBLE_EQ(PaperNumbers("table3", "GMAN", "unseen")["sr"].get<double>(), 27.67);
}

TEST(Draw, TrajectoriesAreRecordedAndDrawn) {
  ZSNAV_SKIP_WITHOUT_OSMESA();
  const std::string dir = testing::FreshDir("draw");
  EvalOptions e;
  e.world = testing::TinyWorld(), e.agent = "random", e.split = "test", e.seeds = 2, e.out = dir + "/r.json";
  e.trajectories = dir + "/t.json";
  ASSERT_TRUE(Evaluate(e, nullptr).ok());
  std::ifstream in(e.trajectories);
  pipeline::Json t;
  in >> t;
  ASSERT_FALSE(t["episodes"].empty());
  for (const auto& ep : t["episodes"]) {
    ASSERT_EQ(ep["seeds"].size(), 2u);
    for (const auto& run : ep["seeds"]) {
      EXPECT_EQ(run["states"].size(), run["actions"].size() + 1);
      EXPECT_EQ(run["states"][0], ep["start"]);
    }
  }
  DrawOptions d;
  d.world = e.world, d.trajectories = {e.trajectories, e.trajectories}, d.episode = 1, d.seed = 1, d.out = dir + "/e.png";
  ASSERT_TRUE(DrawEpisode(d).ok());
  EXPECT_GT(testing::ReadBytes(d.out).size(), 1000u);
  {  // two panels, no taller than square, no blank band under the map (the tiny map is near
     // square, so the wide-apartment case of 560a9ab was checked by hand on robothor)
    const cv::Mat png = cv::imread(d.out, cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(png.empty());
    EXPECT_EQ(png.cols, 2 * 560);
    EXPECT_LE(png.rows, 560 + 64);
    int last = 0;
    for (int r = 0; r < png.rows; ++r)
      if (cv::countNonZero(png.row(r) < 250) > 0) last = r;
    EXPECT_GE(last, png.rows - 40) << "blank below the map";
  }
  d.episode = int(t["episodes"].size());
  auto bad = DrawEpisode(d);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.message().find(e.trajectories + ": --episode"), std::string::npos) << bad.ToString();
  // The video: one frame per state, the last held for a second, the view beside the map.
  DrawOptions v;
  v.world = e.world, v.trajectories = {e.trajectories}, v.episode = 1, v.seed = 1, v.video = dir + "/e.avi", v.fps = 3;
  ASSERT_TRUE(DrawEpisode(v).ok());
  cv::VideoCapture cap(v.video, cv::CAP_OPENCV_MJPEG);
  ASSERT_TRUE(cap.isOpened());
  const int states = int(t["episodes"][1]["seeds"][1]["states"].size());
  int frames = 0;
  cv::Mat f;
  while (cap.read(f)) {
    if (frames == 0) {
      EXPECT_GT(f.cols, f.rows);
    }
    ++frames;
  }
  EXPECT_EQ(frames, states + 2);
  v.trajectories = {e.trajectories, e.trajectories};
  EXPECT_FALSE(DrawEpisode(v).ok());  // one agent per video
}

TEST(Tables, HelpNeedsNoneOfTheRequiredFlags) {
  const std::string out = testing::FreshDir("table_help") + "/help.txt";
  ASSERT_EQ(std::system(("'" + std::string(ZSNAV_BINARY) + "' table --help > '" + out + "' 2>&1").c_str()), 0)
      << testing::ReadBytes(out);
  EXPECT_NE(testing::ReadBytes(out).find("--row"), std::string::npos);
  EXPECT_NE(std::system(("'" + std::string(ZSNAV_BINARY) + "' table > /dev/null 2>&1").c_str()), 0);
}

TEST(Plot, TicksAreRoundAndCoverTheRange) {
  EXPECT_EQ(Ticks(0, 100), (std::vector<double>{0, 20, 40, 60, 80, 100}));
  EXPECT_EQ(Ticks(0.3, 2.1), (std::vector<double>{0.5, 1, 1.5, 2}));
  EXPECT_EQ(Ticks(1, 3, 6, /*integer=*/true), (std::vector<double>{1, 2, 3}));
  const auto t = Ticks(3040, 2000160, 6);
  ASSERT_FALSE(t.empty());
  EXPECT_EQ(t.front(), 500000);
  EXPECT_EQ(t.back(), 2000000);
  const std::string png = testing::FreshDir("plot") + "/p.png";
  Panel p{"a title", "steps", "value", {{"a", {0, 1, 2}, {1, NAN, 3}}, {"b", {0, 2}, {2, 2}}}};
  ASSERT_TRUE(WritePanels(png, {p, p}).ok());
  EXPECT_GT(testing::ReadBytes(png).size(), 1000u);
}

}  // namespace
}  // namespace zsnav::stages
