// Distributed training under mpirun (Open MPI on loopback): 2 ranks × 1
// worker learn the perceived tiny world as well as 1 rank × 2 workers, and
// a run resumes with another number of ranks (2 → 1 → 2).
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>

#include "stages/eval/evaluate.h"
#include "stages/nav/curves.h"
#include "stages/nav/run_files.h"
#include "test_paths.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

class MpiTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ZSNAV_SKIP_WITHOUT_OSMESA();
    // A machine whose launcher cannot start two processes at all is not a
    // failure of zsnav: skipped, with the launcher's own words.
    const std::string probe = testing::FreshDir("mpi_probe") + "/probe.log";
    if (std::system((Mpirun(2) + " /bin/true >" + probe + " 2>&1").c_str()) != 0)
      GTEST_SKIP() << "mpirun cannot start 2 processes here: " << testing::ReadBytes(probe);
    world_ = testing::PerceivedTinyWorld();
  }
  // Root in CI containers; more ranks than cores is fine; no cross-memory
  // attach (containers forbid the ptrace it needs). Under `make asan` the
  // ranks unwind slowly, so that Open MPI's own leaks at exit meet their
  // suppressions (tests/lsan.supp); elsewhere LSAN_OPTIONS is not read.
  static std::string Mpirun(int ranks) {
    return "LSAN_OPTIONS=\"$LSAN_OPTIONS:fast_unwind_on_malloc=0\" OMPI_ALLOW_RUN_AS_ROOT=1 "
           "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_btl_vader_single_copy_mechanism=none " +
           std::string(ZSNAV_MPIRUN) + " --oversubscribe -np " + std::to_string(ranks);
  }
  // `zsnav train` on `ranks` ranks (mpirun when > 1); the exit code.
  int Train(int ranks, int workers, const std::string& out, int64_t steps, std::string* log) {
    const std::string file = out + ".log";
    std::string cmd = std::string(ZSNAV_BINARY) + " train --world " + world_ + " --out " + out +
                      " --workers " + std::to_string(workers) + " --steps " + std::to_string(steps);
    if (ranks > 1) cmd = Mpirun(ranks) + " " + cmd;
    const int rc = std::system((cmd + " >" + file + " 2>&1").c_str());
    *log = testing::ReadBytes(file);
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  }
  // SR (%) of the checkpoint on episodes of the training scenes (the val / test protocol).
  double TrainSr(const std::string& ckpt) {
    EvalOptions e;
    e.world = world_, e.agent = "baseline", e.checkpoint = ckpt, e.split = "train", e.seeds = 1;
    auto j = Evaluate(e, nullptr);
    EXPECT_TRUE(j.ok()) << j.status().ToString();
    if (!j.ok()) return -1;
    for (const auto& r : j.value()["rows"])
      if (r["kind"] == "all" && r["bucket"] == "L>=1") return r["sr"].get<double>();
    return -1;
  }
  std::string world_;
};

TEST_F(MpiTest, TwoRanksLearnLikeTwoWorkersAndResumeWithAnyRankCount) {
  const std::string dir = testing::FreshDir("mpi");
  std::string log;
  ASSERT_EQ(Train(1, 2, dir + "/one.h5", 300000, &log), 0) << log;
  ASSERT_EQ(Train(2, 1, dir + "/two.h5", 300000, &log), 0) << log;
  EXPECT_NE(log.find("ranks: 2"), std::string::npos) << log;
  EXPECT_NE(log.find("steps: 300"), std::string::npos) << log;  // the run's budget, not each rank's
  const double one = TrainSr(dir + "/one.h5"), two = TrainSr(dir + "/two.h5");
  // The bar: what 1 rank × 2 workers reaches (39.0 / 40.5 here when written), within 10 points.
  EXPECT_GT(one, 25.0);
  EXPECT_GT(two, one - 10.0) << "2 ranks " << two << " against 1 rank " << one;

  // A run saved by 2 ranks resumes on 1, and that one on 2 again.
  ASSERT_EQ(Train(2, 1, dir + "/mixed.h5", 150000, &log), 0) << log;
  ASSERT_EQ(Train(1, 1, dir + "/mixed.h5", 225000, &log), 0) << log;
  EXPECT_NE(log.find("resuming"), std::string::npos) << log;
  ASSERT_EQ(Train(2, 1, dir + "/mixed.h5", 300000, &log), 0) << log;
  EXPECT_NE(log.find("resuming"), std::string::npos) << log;
  auto m = LoadModel(dir + "/mixed.h5");
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  EXPECT_GE(m.value().step, 300000);
  auto rows = ReadCurves(dir + "/mixed.h5.curves.csv");
  ASSERT_TRUE(rows.ok());
  for (size_t i = 1; i < rows.value().size(); ++i) EXPECT_GT(rows.value()[i].step, rows.value()[i - 1].step);
  EXPECT_GT(TrainSr(dir + "/mixed.h5"), one - 10.0);
}

}  // namespace
}  // namespace zsnav::stages
