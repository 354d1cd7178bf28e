// zsnav: one binary, a subcommand per stage. Exit codes: 0 ok, 1 usage,
// 2 bad input or environment (a one-line message on stderr).
#include <malloc.h>

#include <boost/program_options.hpp>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <optional>
#include <string>

#include "data/catalog/catalog.h"
#include "data/world/world_config.h"
#include "stages/cli/cli_common.h"
#include "stages/cli/eval_commands.h"
#include "stages/cli/tally.h"
#include "stages/pretrain/crops_stage.h"
#include "stages/pretrain/tfg_stage.h"
#include "stages/pretrain/uoi_buffers_stage.h"
#include "stages/pretrain/uoi_stage.h"
#include "models/nav/registry.h"
#include "pipeline/ranks.h"
#include "pipeline/json_config.h"
#include "pipeline/settings_check.h"
#include "pipeline/progress.h"
#include "stages/bench/bench.h"
#include "stages/formats/ai2thor.h"
#include "stages/nav/train.h"
#include "stages/perception/perception_stages.h"
#include "stages/world/world_stages.h"

using namespace zsnav;
using namespace zsnav::cli;
using pipeline::Status;

namespace {

// The world config from --family/--profile/--seed and an optional --config.
pipeline::StatusOr<data::WorldConfig> WorldFromFlags(const po::variables_map& vm) {
  auto c = data::WorldConfig::ForProfile(vm["family"].as<std::string>(), vm["profile"].as<std::string>());
  if (!c.ok()) return c.status();
  data::WorldConfig cfg = c.value();
  cfg.seed = vm["seed"].as<uint64_t>();
  if (vm.count("config")) ZSNAV_RETURN_IF_ERROR(pipeline::MergeJsonFile(&cfg, vm["config"].as<std::string>()));
  std::string err;
  if (!cfg.Validate(&err)) return Status::InvalidArgument("world config: " + err);
  return cfg;
}

void AddWorldFlags(po::options_description* d) {
  d->add_options()("help,h", "show this help")("family", po::value<std::string>()->default_value("thor"),
                                               "world family: thor (single rooms) | robothor (apartments)")(
      "profile", po::value<std::string>()->default_value("default"), "tiny | default | paper")(
      "seed", po::value<uint64_t>()->default_value(1), "root seed of the world")(
      "config", po::value<std::string>(), "JSON file of WorldConfig overrides (unknown keys are errors)")(
      "out", po::value<std::string>(), "world folder")("force", "rebuild even what is up to date")(
      "print-config", "print the resolved world config as JSON and exit");
}

int CmdWorld(int argc, char** argv, bool plan_only) {
  po::options_description d(plan_only ? "zsnav plan" : "zsnav world");
  AddWorldFlags(&d);
  d.add_options()("threads", po::value<int>()->default_value(2), "scenes rendered at once");
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code)) return code;
  auto cfg = WorldFromFlags(vm);
  if (!cfg.ok()) return Fail(cfg.status());
  if (vm.count("print-config")) {
    std::cout << cfg.value().ToJson().dump(2) << "\n";
    return 0;
  }
  if (!vm.count("out")) return Fail(Status::InvalidArgument("--out DIR is required"));
  const std::string dir = vm["out"].as<std::string>();
  if (plan_only) {
    Status s = stages::InitWorld(dir, cfg.value(), vm.count("force"));
    if (s.ok()) {
      std::string self = argv[-1];  // the zsnav path as invoked
      char* real = realpath(self.c_str(), nullptr);
      if (real) self = real, free(real);
      s = stages::WriteWorldMakefile(dir, cfg.value(), self);
    }
    if (!s.ok()) return Fail(s);
    std::fprintf(stderr, "[plan] %s/world.mk: %zu scenes\n", dir.c_str(), data::ListScenes(cfg.value()).size());
    return 0;
  }
  // Several scenes at once: llvmpipe's rasteriser runs in each calling
  // thread (measured faster at small frames than its own threads).
  if (vm["threads"].as<int>() > 1) setenv("LP_NUM_THREADS", "0", 0);
  Status s = stages::RunWorld(dir, cfg.value(), vm.count("force"), vm["threads"].as<int>());
  return s.ok() ? 0 : Fail(s);
}

int CmdStage(int argc, char** argv) {
  po::options_description d(
      "zsnav stage <scenes|render|graph|episodes|backbone|features|detector|buffers|crops|tfg|tfg-generate|uoi|"
      "uoi-buffers>");
  d.add_options()("help,h", "show this help")("stage", po::value<std::string>(), "stage name")(
      "world", po::value<std::string>(), "world folder (holds world.json)")(
      "scene", po::value<std::string>(), "scene name, e.g. FloorPlan1")("force", "rerun even if up to date")(
      "config", po::value<std::string>(), "backbone | detector | crops | tfg | tfg-generate | uoi | uoi-buffers: JSON file of settings overrides (unknown keys are errors)")(
      "print-config", "backbone | detector | crops | tfg | tfg-generate | uoi | uoi-buffers: print the resolved settings as JSON and exit")(
      "brief", "print one line to stdout, '<stage> <item> made|up-to-date', and no progress (world.mk under make)")(
      "ground-truth-cls", "uoi-buffers: write the ground-truth CLS to uoi_buffers_gt/ (supplementary Table 2)");
  po::positional_options_description pos;
  pos.add("stage", 1);
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code, &pos)) return code;
  if (!vm.count("stage") || !vm.count("world"))
    return Fail(Status::InvalidArgument("zsnav stage: expected a stage name and --world DIR"));
  const std::string stage = vm["stage"].as<std::string>(), dir = vm["world"].as<std::string>();
  auto cfg = stages::LoadWorld(dir);
  if (!cfg.ok()) return Fail(cfg.status());
  // Brief: per-item progress only for the long whole-world stages, once a minute.
  const bool brief = vm.count("brief");
  const bool long_stage =
      stage == "backbone" || stage == "detector" || stage == "crops" || stage == "tfg" || stage == "tfg-generate" ||
      stage == "uoi";
  pipeline::StderrProgress progress(stage, stage == "render" ? "frames" : long_stage ? "steps" : "items",
                                    brief ? 60.0 : 2.0);
  pipeline::SilentProgress silent;
  stages::StageOptions opt;
  opt.force = vm.count("force");
  opt.progress = brief && !long_stage ? static_cast<pipeline::Progress*>(&silent) : &progress;
  bool skipped = false;
  Status s;
  std::string what = stage;
  if (stage == "episodes") {
    s = stages::RunEpisodesStage(dir, cfg.value(), opt, &skipped);
  } else if (stage == "crops") {
    stages::CropsSettings cs = stages::CropsFor(cfg.value());
    if (vm.count("config"))
      if (Status m = pipeline::MergeJsonFile(&cs, vm["config"].as<std::string>()); !m.ok()) return Fail(m);
    if (vm.count("print-config")) return std::printf("%s\n", cs.ToJson().dump(2).c_str()), 0;
    s = stages::RunCropsStage(dir, cfg.value(), cs, opt, &skipped);
  } else if (stage == "tfg" || stage == "tfg-generate") {
    stages::TfgSettings ts = stages::TfgFor(cfg.value());
    if (vm.count("config"))
      if (Status m = pipeline::MergeJsonFile(&ts, vm["config"].as<std::string>()); !m.ok()) return Fail(m);
    if (vm.count("print-config")) return std::printf("%s\n", ts.ToJson().dump(2).c_str()), 0;
    s = stage == "tfg" ? stages::RunTfgStage(dir, cfg.value(), ts, opt, &skipped)
                       : stages::RunTfgGenerateStage(dir, cfg.value(), ts, opt, &skipped);
  } else if (stage == "uoi") {
    stages::UoiSettings us = stages::UoiFor(cfg.value());
    if (vm.count("config"))
      if (Status m = pipeline::MergeJsonFile(&us, vm["config"].as<std::string>()); !m.ok()) return Fail(m);
    if (vm.count("print-config")) return std::printf("%s\n", us.ToJson().dump(2).c_str()), 0;
    s = stages::RunUoiStage(dir, cfg.value(), us, opt, &skipped);
  } else if (stage == "backbone" || stage == "detector") {
    const std::string config = vm.count("config") ? vm["config"].as<std::string>() : "";
    if (stage == "backbone") {
      auto bs = stages::ResolveBackboneSettings(cfg.value(), config);
      if (!bs.ok()) return Fail(bs.status());
      if (vm.count("print-config")) return std::printf("%s\n", bs.value().ToJson().dump(2).c_str()), 0;
      s = stages::RunBackboneStage(dir, cfg.value(), bs.value(), opt, &skipped);
    } else {
      auto ds = stages::ResolveDetectorSettings(cfg.value(), config);
      if (!ds.ok()) return Fail(ds.status());
      if (vm.count("print-config")) return std::printf("%s\n", ds.value().ToJson().dump(2).c_str()), 0;
      s = stages::RunDetectorStage(dir, cfg.value(), ds.value(), opt, &skipped);
    }
  } else if (stage == "uoi-buffers") {
    stages::UoiSettings us = stages::UoiFor(cfg.value());
    if (vm.count("config"))
      if (Status m = pipeline::MergeJsonFile(&us, vm["config"].as<std::string>()); !m.ok()) return Fail(m);
    if (vm.count("ground-truth-cls")) us.ground_truth_cls = true;
    if (vm.count("print-config")) return std::printf("%s\n", us.ToJson().dump(2).c_str()), 0;
    if (!vm.count("scene")) return Fail(Status::InvalidArgument("zsnav stage uoi-buffers: --scene NAME is required"));
    auto spec = stages::FindScene(cfg.value(), vm["scene"].as<std::string>());
    if (!spec.ok()) return Fail(spec.status());
    what += " " + spec.value().name;
    s = stages::RunUoiBuffersStage(dir, cfg.value(), spec.value(), us, opt, &skipped);
  } else {
    if (vm.count("config") || vm.count("print-config"))
      return Fail(
          Status::InvalidArgument("zsnav stage " + stage + ": --config is for the backbone, detector, crops, tfg, tfg-generate, uoi and uoi-buffers stages"));
    if (!vm.count("scene")) return Fail(Status::InvalidArgument("zsnav stage " + stage + ": --scene NAME is required"));
    auto spec = stages::FindScene(cfg.value(), vm["scene"].as<std::string>());
    if (!spec.ok()) return Fail(spec.status());
    what += " " + spec.value().name;
    if (stage == "scenes")
      s = stages::RunScenesStage(dir, cfg.value(), spec.value(), opt, &skipped);
    else if (stage == "render")
      s = stages::RunRenderStage(dir, cfg.value(), spec.value(), opt, &skipped);
    else if (stage == "graph")
      s = stages::RunGraphStage(dir, cfg.value(), spec.value(), opt, &skipped);
    else if (stage == "features")
      s = stages::RunFeaturesStage(dir, cfg.value(), spec.value(), opt, &skipped);
    else if (stage == "buffers")
      s = stages::RunBuffersStage(dir, cfg.value(), spec.value(), opt, &skipped);
    else
      return Fail(Status::InvalidArgument(
          "zsnav stage: expected scenes|render|graph|episodes|backbone|features|detector|buffers, got '" + stage +
          "'"));
  }
  if (!s.ok()) return Fail(s);
  if (brief) {
    const std::string item = vm.count("scene") ? vm["scene"].as<std::string>() : "-";
    // The ground-truth buffers are their own line for tally (and its timings).
    const std::string name = stage + (vm.count("ground-truth-cls") ? "-gt" : "");
    std::printf("%s %s %s\n", name.c_str(), item.c_str(), skipped ? "up-to-date" : "made");
    std::fflush(stdout);
  } else if (skipped) {
    std::fprintf(stderr, "[%s] up to date\n", what.c_str());
  } else {
    progress.Finish(what);
  }
  return 0;
}

// Copies a flag the user gave into an optional override (unset otherwise).
template <typename T>
void Override(const po::variables_map& vm, const char* name, std::optional<T>* out) {
  if (vm.count(name)) *out = vm[name].as<T>();
}

int CmdTrain(int argc, char** argv) {
  po::options_description d("zsnav train");
  stages::TrainOptions o;
  const std::string models = models::NavNetNames();
  d.add_options()("help,h", "show this help")("world", po::value<std::string>(&o.world)->required(), "world folder")(
      "model", po::value<std::string>(&o.model)->default_value("baseline"), models.c_str())(
      "config", po::value<std::string>(&o.config), "JSON file of train-settings overrides (unknown keys are errors)")(
      "print-config", "print the resolved train settings as JSON and exit")(
      "steps", po::value<int64_t>(), "environment steps of all workers (default: the profile's budget)")(
      "seed", po::value<uint64_t>(&o.seed)->default_value(1), "root seed (initial weights, episodes, actions)")(
      "out", po::value<std::string>(&o.out), "checkpoint path; resumes from it when it exists")(
      "workers", po::value<int>(&o.workers)->default_value(2), "asynchronous workers (threads)")(
      "envs", po::value<int>(), "environments per worker, stepped together (default: the profile's)")(
      "rollout", po::value<int>(), "steps per update (default: the profile's)")(
      "lr", po::value<double>(), "shared Adam learning rate (default: the profile's)")(
      "clip", po::value<double>(), "gradient-norm clip per update (default: the profile's)")(
      "targets", po::value<std::string>(), "known | known+unknown (the UOT row; default: known)")(
      "obs", po::value<std::string>(&o.obs)->default_value("auto"), "observations: auto (stream above 2 GiB) | memory | stream")(
      "gemm", po::value<std::string>(), "large products: fp32 | bf16 (the Baseline's LSTM, AVX512_BF16 CPUs; default fp32)")(
      "restart-stale", po::bool_switch(&o.restart_stale), "a --out trained on other perception: move it aside, train anew")(
      "checkpoint-every", po::value<int64_t>(), "steps between checkpoints (default: a tenth of the budget)")(
      "quiet", "no progress lines");
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code)) return code;
  o.quiet = vm.count("quiet");
  Override(vm, "steps", &o.steps);
  Override(vm, "envs", &o.envs);
  Override(vm, "rollout", &o.rollout);
  Override(vm, "lr", &o.lr);
  Override(vm, "clip", &o.clip);
  Override(vm, "targets", &o.targets);
  Override(vm, "gemm", &o.gemm);
  Override(vm, "checkpoint-every", &o.checkpoint_every);
  if (vm.count("print-config")) {
    auto cfg = stages::LoadWorld(o.world);
    if (!cfg.ok()) return Fail(cfg.status());
    auto ts = stages::ResolveTrainSettings(cfg.value(), o);
    if (!ts.ok()) return Fail(ts.status());
    std::printf("%s\n", ts.value().ToJson().dump(2).c_str());
    return 0;
  }
  if (o.out.empty()) return Fail(Status::InvalidArgument("zsnav train: --out CKPT is required"));
  // Under mpirun every rank trains; rank 0 writes the files and prints.
  pipeline::Ranks ranks(&argc, &argv);
  if (pipeline::Rank() > 0) o.quiet = true;
  stages::TrainReport r;
  Status s = stages::Train(o, &r);
  if (!s.ok()) return Fail(s);
  if (pipeline::Rank() > 0) return 0;
  if (pipeline::RankCount() > 1) std::printf("ranks: %d\n", pipeline::RankCount());
  const auto& last = r.curve.empty() ? stages::CurveRow{} : r.curve.back();
  std::printf("trained: %s\nsteps: %lld (this run %lld in %.1f s)\nepisodes: %lld\ngemm: %s\ntrain_steps_per_s: %.0f\n"
              "last window: reward %.3f, SR %.1f%%, length %.1f\npeak_rss_mb: %.0f\n",
              o.out.c_str(), (long long)r.steps, (long long)(r.steps - r.start_step), r.seconds, (long long)r.episodes,
              r.gemm.c_str(), r.steps_per_s, last.reward, last.success, last.length, r.peak_rss_kb / 1024.0);
  return 0;
}

// zsnav export ai2thor --world DIR --out OUT | zsnav import ai2thor --in OUT --out DIR
int CmdFormat(int argc, char** argv, bool do_export) {
  po::options_description d(do_export ? "zsnav export ai2thor" : "zsnav import ai2thor");
  std::string format, world, in, out;
  d.add_options()("help,h", "show this help")("format", po::value<std::string>(&format), "ai2thor");
  if (do_export)
    d.add_options()("world", po::value<std::string>(&world)->required(), "zsnav world folder");
  else
    d.add_options()("in", po::value<std::string>(&in)->required(), "folder of AI2-THOR offline scene folders");
  d.add_options()("out", po::value<std::string>(&out)->required(),
                  do_export ? "output folder (one folder per scene)" : "zsnav world folder to create");
  po::positional_options_description pos;
  pos.add("format", 1);
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code, &pos)) return code;
  if (format != "ai2thor") return Fail(Status::InvalidArgument("expected the format 'ai2thor', got '" + format + "'"));
  if (do_export) {
    pipeline::StderrProgress progress("export", "scenes");
    Status s = stages::ExportAi2thor(world, out, &progress);
    if (!s.ok()) return Fail(s);
    progress.Finish(out);
    return 0;
  }
  std::string lost;
  Status s = stages::ImportAi2thor(in, out, &lost);
  if (!s.ok()) return Fail(s);
  std::fprintf(stderr, "[import] %s\n[import] %s: a %s world of %zu scenes\n", lost.c_str(), out.c_str(),
               stages::LoadWorld(out).value().family.c_str(), stages::LoadWorld(out).value().scene_names.size());
  return 0;
}

int CmdPerception(int argc, char** argv) {
  po::options_description d("zsnav perception");
  std::string world;
  d.add_options()("help,h", "show this help")("world", po::value<std::string>(&world)->required(), "world folder")(
      "force", "rerun even if up to date");
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code)) return code;
  auto cfg = stages::LoadWorld(world);
  if (!cfg.ok()) return Fail(cfg.status());
  Status s = stages::RunPerception(world, cfg.value(), vm.count("force"));
  return s.ok() ? 0 : Fail(s);
}

int CmdCatalog(int argc, char** argv) {
  const data::Catalog& c = data::Catalog::Embedded();
  std::printf("catalog %s: %zu classes, %d attributes\n", c.hash().c_str(), c.classes().size(), c.num_attributes());
  for (const char* fam : {"thor", "robothor"}) {
    for (int k = 0; k < 3; ++k) {
      const auto& t = c.Targets(fam, data::TargetKind(k));
      std::printf("%-9s %-8s %2zu:", fam, data::TargetKindName(data::TargetKind(k)), t.size());
      for (int id : t) std::printf(" %s", c.cls(id).name.c_str());
      std::printf("\n");
    }
  }
  return 0;
}

int CmdBench(int argc, char** argv) {
  po::options_description d("zsnav bench <render|env|nn|backbone|train|tfg|uoi>");
  std::string what, family, vs = "opencv", model, profile;
  stages::BenchTrainOptions bt;
  int size = 300, threads = 1, max_frames = 4000, batch = 16;
  int64_t steps = 20000000;
  d.add_options()("help,h", "show this help")("what", po::value<std::string>(&what), "render | env | nn")(
      "family", po::value<std::string>(&family)->default_value("thor"), "thor | robothor")(
      "size", po::value<int>(&size)->default_value(300), "frame width and height")(
      "threads", po::value<int>(&threads)->default_value(1), "renderers (one OSMesa context each)")(
      "batch", po::value<int>(&batch)->default_value(16), "views per pass (tile atlas)")(
      "max-frames", po::value<int>(&max_frames)->default_value(4000), "frames to render at most")(
      "steps", po::value<int64_t>(&steps)->default_value(20000000), "environment steps")(
      "vs", po::value<std::string>(&vs)->default_value("opencv"), "backbone: what to compare with (opencv)")(
      "model", po::value<std::string>(&model)->default_value("baseline"), "train: the model")(
      "profile", po::value<std::string>(&profile)->default_value("paper"), "train, tfg: model sizes of this profile")(
      "workers", po::value<int>(&bt.workers)->default_value(2), "train: asynchronous workers")(
      "envs", po::value<int>(&bt.envs)->default_value(0), "train: environments per worker (0: the profile's)")(
      "scenes", po::value<int>(&bt.scenes)->default_value(1), "train: rooms, each with its own random maps")(
      "obs", po::value<std::string>(&bt.obs)->default_value("memory"), "train: memory | stream (HDF5 files under --tmp)")(
      "gemm", po::value<std::string>(&bt.gemm)->default_value("fp32"), "train: fp32 | bf16 | both (fp32, then bf16)")(
      "tmp", po::value<std::string>(&bt.tmp)->default_value("/tmp/zsnav-bench-train"), "train: folder for the streamed files (removed after)")(
      "train-steps", po::value<int64_t>(&bt.steps)->default_value(40000), "train: environment steps to time");
  po::positional_options_description pos;
  pos.add("what", 1);
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code, &pos)) return code;
  Status s;
  if (what == "render")
    s = stages::BenchRender(family, size, threads, max_frames, batch);
  else if (what == "env")
    s = stages::BenchEnv(steps);
  else if (what == "nn")
    s = stages::BenchNn();
  else if (what == "train")
    bt.model = model, bt.profile = profile, s = stages::BenchTrain(bt);
  else if (what == "uoi")
    s = stages::BenchUoi(5);
  else if (what == "tfg")
    s = stages::BenchTfg(vm["profile"].defaulted() ? "default" : profile, threads, 5);
  else if (what == "backbone")
    s = vs == "opencv" ? stages::BenchBackbone(7)
                       : Status::InvalidArgument("zsnav bench backbone: expected --vs opencv, got '" + vs + "'");
  else
    s = Status::InvalidArgument("zsnav bench: expected render|env|nn|backbone|train|tfg|uoi, got '" + what + "'");
  return s.ok() ? 0 : Fail(s);
}

}  // namespace

bool cmd_is_world(int argc, char** argv) { return argc > 1 && std::string(argv[1]) == "world"; }

int main(int argc, char** argv) {
  // glibc returns large freed blocks to the kernel (mmap / trim), so a
  // training loop that allocates its activations per step page-faults them
  // in again every step. Kept in the heap instead (one 60-s A/B of default
  // backbone training with these settings as environment tunables: 1.95 ->
  // 2.4 steps/s; the A3C trainer, which reuses its buffers, unchanged).
  // Environment tunables still win.
  if (!std::getenv("MALLOC_MMAP_THRESHOLD_")) mallopt(M_MMAP_THRESHOLD, 32 << 20);  // glibc's maximum
  if (!std::getenv("MALLOC_TRIM_THRESHOLD_")) mallopt(M_TRIM_THRESHOLD, 1 << 30);
  if (!std::getenv("MALLOC_TOP_PAD_")) mallopt(M_TOP_PAD, 64 << 20);
  // llvmpipe serialises rasterisation across the contexts of one process
  // (measured: two contexts on two threads render no faster than one), so
  // for one scene its own rasteriser threads are what use both cores; see
  // CmdWorld for many scenes. An explicit LP_NUM_THREADS always wins.
  const bool many_scenes = cmd_is_world(argc, argv);
  if (!many_scenes) setenv("LP_NUM_THREADS", "2", 0);
  if (argc < 2) {
    std::fprintf(stderr, "%s", kUsage);
    return 1;
  }
  const std::string cmd = argv[1];
  if (cmd == "world") return CmdWorld(argc - 1, argv + 1, false);
  if (cmd == "plan") return CmdWorld(argc - 1, argv + 1, true);
  if (cmd == "stage") return CmdStage(argc - 1, argv + 1);
  if (cmd == "tally") return cli::CmdTally(argc - 1, argv + 1);
  if (cmd == "evaluate") return CmdEvaluate(argc - 1, argv + 1);
  if (cmd == "train") return CmdTrain(argc - 1, argv + 1);
  if (cmd == "select") return CmdSelect(argc - 1, argv + 1);
  if (cmd == "table") return CmdTable(argc - 1, argv + 1);
  if (cmd == "stats") return CmdStats(argc - 1, argv + 1);
  if (cmd == "draw") return CmdDraw(argc - 1, argv + 1);
  if (cmd == "report") return CmdReport(argc - 1, argv + 1);
  if (cmd == "evaluate-detector") return CmdEvaluateDetector(argc - 1, argv + 1);
  if (cmd == "evaluate-tfg") return CmdEvaluateTfg(argc - 1, argv + 1);
  if (cmd == "evaluate-uoi") return CmdEvaluateUoi(argc - 1, argv + 1);
  if (cmd == "catalog") return CmdCatalog(argc - 1, argv + 1);
  if (cmd == "export") return CmdFormat(argc - 1, argv + 1, true);
  if (cmd == "perception") return CmdPerception(argc - 1, argv + 1);
  if (cmd == "import") return CmdFormat(argc - 1, argv + 1, false);
  if (cmd == "bench") return CmdBench(argc - 1, argv + 1);
  if (cmd == "--help" || cmd == "-h" || cmd == "help") {
    std::printf("%s", kUsage);
    return 0;
  }
  std::fprintf(stderr, "zsnav: unknown command '%s'\n%s", cmd.c_str(), kUsage);
  return 1;
}
