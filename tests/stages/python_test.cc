// The Python module under ctest: a short Baseline run on the perceived tiny
// world, its val evaluation by the C++ evaluator as the reference, then
// tests/python/test_binding.py (unittest) and the example script against
// them, with build/python on PYTHONPATH.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>

#include "stages/eval/evaluate.h"
#include "stages/nav/train.h"
#include "test_paths.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

class PythonTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    world_ = testing::PerceivedTinyWorld();
    dir_ = testing::FreshDir("python");
    TrainOptions o;
    o.world = world_, o.out = dir_ + "/baseline.h5", o.steps = 6000, o.workers = 1, o.quiet = true;
    TrainReport r;
    const pipeline::Status s = Train(o, &r);
    ASSERT_TRUE(s.ok()) << s.ToString();
    EvalOptions e;
    e.world = world_, e.agent = "baseline", e.checkpoint = o.out, e.split = "val", e.seeds = 1;
    e.out = dir_ + "/reference.json";
    auto j = Evaluate(e, nullptr);
    ASSERT_TRUE(j.ok()) << j.status().ToString();
  }
  void SetUp() override { ZSNAV_SKIP_WITHOUT_OSMESA(); }

  // Runs a Python script; the exit code, its output in *out.
  static int RunPython(const std::string& script, const std::string& args, std::string* out) {
    const std::string log = dir_ + "/python.log";
    const std::string cmd = "PYTHONPATH=" + std::string(ZSNAV_PYTHON_DIR) + " ZSNAV_TEST_WORLD=" + world_ +
                            " ZSNAV_TEST_CHECKPOINT=" + dir_ + "/baseline.h5 ZSNAV_TEST_REFERENCE=" + dir_ +
                            "/reference.json " + ZSNAV_PYTHON_EXECUTABLE + " " + ZSNAV_SOURCE_DIR + "/" + script +
                            " " + args + " >" + log + " 2>&1";
    const int rc = std::system(cmd.c_str());
    *out = testing::ReadBytes(log);
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  }
  static std::string world_, dir_;
};
std::string PythonTest::world_, PythonTest::dir_;

TEST_F(PythonTest, BindingTestsPass) {
  std::string out;
  EXPECT_EQ(RunPython("tests/python/test_binding.py", "", &out), 0) << out;
  EXPECT_NE(out.find("OK"), std::string::npos) << out;
}

TEST_F(PythonTest, ExampleDrivesRandomAndCheckpoint) {
  std::string out;
  ASSERT_EQ(RunPython("stages/python/examples/navigate.py", world_ + " --checkpoint " + dir_ + "/baseline.h5", &out),
            0)
      << out;
  EXPECT_NE(out.find("random: SR"), std::string::npos) << out;
  EXPECT_NE(out.find("baseline: SR"), std::string::npos) << out;
}

}  // namespace
}  // namespace zsnav::stages
