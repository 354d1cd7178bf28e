// Kill anywhere (issue 32 item 3): for every world, perception and
// pretraining stage, `zsnav stage` is SIGKILLed at seeded points of its run
// (fractions of an uninterrupted run's time; earlier when a run finishes
// first, as on a loaded machine), run again to completion, and
// its artifact must have the bytes of the uninterrupted run, with no
// partial file left beside it; and `select`, whose choice and best copy
// must be the same. (`world` and `train` have their own kill tests in
// world_test.cc and train_test.cc.)
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <functional>

#include "data/world/world_config.h"
#include "pipeline/rng.h"
#include "stages/world/world_stages.h"
#include "test_paths.h"
#include "tests/support/osmesa_skip.h"
#include "tests/support/tiny_world.h"

namespace zsnav::stages {
namespace {

namespace fs = std::filesystem;

struct StageCase {
  std::string stage, scene, output;  // scene "" for a whole-world stage; output relative to the world
};

// Runs `zsnav ARGS`; SIGKILLs it after kill_ms (< 0: never). Returns its
// exit status (-1 when killed) and the elapsed milliseconds.
int RunZsnav(const std::string& args, int kill_ms, double* ms) {
  const auto t0 = std::chrono::steady_clock::now();
  pid_t pid = fork();
  if (pid == 0) {
    const std::string cmd = "exec " + std::string(ZSNAV_BINARY) + " " + args + " >/dev/null 2>&1";
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  int status = 0;
  if (kill_ms >= 0) {
    usleep(useconds_t(kill_ms) * 1000);
    kill(pid, SIGKILL);
  }
  waitpid(pid, &status, 0);
  *ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// Kills `zsnav ARGS` until two kills land, at seeded fractions of `ms` (an
// uninterrupted run's time); a run that finishes first (the reference ran
// on a loaded machine) is undone by `undo` and the next kill aimed at half
// the time. At most eight tries; returns the kills that landed.
int KillTwice(const std::string& args, double ms, const std::string& tag, const std::function<void()>& undo) {
  pipeline::Rng rng(pipeline::SplitSeed(1, "kill/" + tag, 0));
  int killed = 0;
  for (int k = 0; k < 8 && killed < 2; ++k) {
    double t = 0;
    const int kill_ms = int(ms * (0.1 + 0.8 * rng.Uniform()));
    if (RunZsnav(args, kill_ms, &t) == -1) {
      ++killed;
    } else {
      undo();
      ms = 0.5 * kill_ms;
    }
  }
  return killed;
}

std::string StageArgs(const std::string& world, const StageCase& c, bool force) {
  return "stage " + c.stage + " --world " + world + (c.scene.empty() ? "" : " --scene " + c.scene) +
         (force ? " --force" : "");
}

std::vector<StageCase> Cases(const data::WorldConfig& cfg) {
  std::string train, val;
  for (const auto& s : data::ListScenes(cfg)) {
    if (s.split == 0 && train.empty()) train = s.name;
    if (s.split == 1 && val.empty()) val = s.name;
  }
  return {{"scenes", train, "scenes/" + train + ".h5"},
          {"render", train, "frames/" + train + ".h5"},
          {"graph", train, "graph/" + train + ".h5"},
          {"episodes", "", "episodes.h5"},
          {"backbone", "", "backbone.h5"},
          {"features", val, "features/" + val + ".h5"},
          {"detector", "", "detector.h5"},
          {"buffers", val, "buffers/" + val + ".h5"},
          {"crops", "", "crops.h5"},
          {"tfg", "", "tfg.h5"},
          {"tfg-generate", "", "tfg_images.h5"},
          {"uoi", "", "uoi.h5"},
          {"uoi-buffers", val, "uoi_buffers/" + val + ".h5"}};
}

// No partial or temporary file anywhere in the world.
std::vector<std::string> Leftovers(const std::string& world) {
  std::vector<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(world))
    if (e.path().string().find(".partial") != std::string::npos || e.path().string().find(".tmp") != std::string::npos)
      out.push_back(e.path().string());
  return out;
}

TEST(KillAnywhere, EveryStageResumesToTheBytesOfAnUninterruptedRun) {
  ZSNAV_SKIP_WITHOUT_OSMESA();
  const std::string src = testing::PretrainedTinyWorld();
  const auto cfg = LoadWorld(src).value();
  // The reference: each stage forced once, in order, on one copy (the
  // stages run the profile's settings, which the shared world may not use).
  const std::string ref = testing::FreshDir("kill_ref") + "/w";
  ASSERT_EQ(std::system(("cp -r '" + src + "' '" + ref + "'").c_str()), 0);
  const std::string run = testing::FreshDir("kill_run") + "/w";
  ASSERT_EQ(std::system(("cp -r '" + src + "' '" + run + "'").c_str()), 0);
  for (const StageCase& c : Cases(cfg)) {
    double ms = 0, t = 0;
    ASSERT_EQ(RunZsnav(StageArgs(ref, c, true), -1, &ms), 0) << c.stage;
    const std::string want = testing::ReadBytes(ref + "/" + c.output);
    ASSERT_FALSE(want.empty()) << c.output;
    // The same inputs in the other copy (the previous stages ran there too).
    ASSERT_TRUE(fs::remove(run + "/" + c.output)) << c.output;
    const int killed = KillTwice(StageArgs(run, c, false), ms, c.stage, [&] { fs::remove(run + "/" + c.output); });
    ASSERT_EQ(RunZsnav(StageArgs(run, c, false), -1, &t), 0) << c.stage;
    EXPECT_TRUE(testing::ReadBytes(run + "/" + c.output) == want)
        << c.stage << ": " << c.output << " differs after " << killed << " kills";
    EXPECT_TRUE(Leftovers(run).empty()) << c.stage << ": " << Leftovers(run).front();
    EXPECT_GE(killed, 1) << c.stage << ": every run finished before its kill (" << ms << " ms uninterrupted)";
  }
}

// `zsnav select` too: its CKPT.best.h5 and its JSON after kills are those
// of an uninterrupted run.
TEST(KillAnywhere, SelectResumesToTheSameChoice) {
  ZSNAV_SKIP_WITHOUT_OSMESA();
  const std::string dir = testing::FreshDir("kill_select");
  const std::string world = testing::PerceivedTinyWorld(), ckpt = dir + "/b.h5";
  ASSERT_EQ(std::system((std::string(ZSNAV_BINARY) + " train --world " + world +
                         " --model baseline --steps 60000 --quiet --out " + ckpt + " >/dev/null 2>&1")
                            .c_str()),
            0);
  const std::string args = "select --world " + world + " --checkpoints " + ckpt + " --out ";
  double ms = 0, t = 0;
  ASSERT_EQ(RunZsnav(args + dir + "/ref.json", -1, &ms), 0);
  const std::string best = testing::ReadBytes(ckpt + ".best.h5"), choice = testing::ReadBytes(dir + "/ref.json");
  ASSERT_FALSE(best.empty());
  ASSERT_TRUE(fs::remove(ckpt + ".best.h5"));
  const int killed = KillTwice(args + dir + "/run.json", ms, "select", [&] { fs::remove(ckpt + ".best.h5"); });
  ASSERT_EQ(RunZsnav(args + dir + "/run.json", -1, &t), 0);
  EXPECT_GE(killed, 1);
  EXPECT_TRUE(testing::ReadBytes(ckpt + ".best.h5") == best);
  EXPECT_EQ(testing::ReadBytes(dir + "/run.json"), choice);
  EXPECT_TRUE(Leftovers(dir).empty()) << Leftovers(dir).front();
}

}  // namespace
}  // namespace zsnav::stages
