#include "stages/cli/tally.h"

#include <unistd.h>

#include <boost/program_options.hpp>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <sstream>
#include <string>

#include "pipeline/progress.h"
#include "stages/eval/report.h"
#include "stages/world/world_stages.h"

namespace zsnav::cli {

namespace po = boost::program_options;

namespace {

// The stage's items in a world: its scenes, or one for a whole-world stage.
long ItemsOf(const data::WorldConfig& cfg, const std::string& stage) {
  if (stage == "scenes" || stage == "render" || stage == "features") return long(data::ListAllScenes(cfg).size());
  if (stage == "graph" || stage == "buffers" || stage == "uoi-buffers" ||
      stage == "uoi-buffers-gt")
    return long(data::ListScenes(cfg).size());
  return 1;
}

}  // namespace

int CmdTally(int argc, char** argv) {
  po::options_description d("zsnav tally (reads `zsnav stage --brief` lines on stdin)");
  std::string world, stage;
  d.add_options()("help,h", "show this help")("world", po::value<std::string>(&world)->required(), "world folder")(
      "stage", po::value<std::string>(&stage)->required(), "the stage to count");
  po::variables_map vm;
  try {
    po::store(po::parse_command_line(argc, argv, d), vm);
    if (vm.count("help")) return std::cout << d, 0;
    po::notify(vm);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "zsnav tally: %s\n", e.what());
    return 1;
  }
  auto cfg = stages::LoadWorld(world);
  if (!cfg.ok()) return std::fprintf(stderr, "zsnav: %s\n", cfg.status().ToString().c_str()), 2;
  const long total = ItemsOf(cfg.value(), stage);
  const char* unit = total == 1 ? "item" : "scenes";
  const bool tty = isatty(fileno(stderr));
  const auto start = std::chrono::steady_clock::now();
  auto seconds = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  double last = 0;
  long made = 0, fresh = 0;
  std::string line;
  while (std::getline(std::cin, line)) {
    std::istringstream in(line);
    std::string s, item, what;
    if (!(in >> s >> item >> what) || s != stage) continue;  // other stages' prerequisites
    (what == "made" ? made : fresh) += 1;
    const double t = seconds();
    if (made == 0 || (!tty && t - last < 30)) continue;
    last = t;
    const long done = made + fresh;
    const double rate = done / std::max(t, 1e-9), eta = (total - done) / std::max(rate, 1e-9);
    std::fprintf(stderr, "%s[%s] %ld/%ld %s, %.2f/s, eta %s%s", tty ? "\r" : "", stage.c_str(), done, total, unit, rate,
                 pipeline::FormatDuration(std::max(0.0, eta)).c_str(), tty ? "   " : "\n");
  }
  if (tty && made > 0) std::fprintf(stderr, "\n");
  if (made == 0)
    std::fprintf(stderr, "[%s] up to date (%ld %s)\n", stage.c_str(), fresh, unit);
  else {
    std::fprintf(stderr, "[%s] %ld/%ld %s: %ld made, %ld up to date, in %s\n", stage.c_str(), made + fresh, total, unit,
                 made, fresh, pipeline::FormatDuration(seconds()).c_str());
    // For `zsnav report`: a failure to record is said, not fatal.
    if (auto s = stages::RecordStageTime(world, stage, seconds(), made, fresh); !s.ok())
      std::fprintf(stderr, "zsnav tally: %s\n", s.ToString().c_str());
  }
  return 0;
}

}  // namespace zsnav::cli
