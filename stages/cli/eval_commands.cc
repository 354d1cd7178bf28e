#include "stages/cli/eval_commands.h"

#include <cstdio>
#include <string>
#include <vector>

#include "data/world/world_config.h"
#include "models/nav/registry.h"
#include "pipeline/json_config.h"
#include "stages/cli/cli_common.h"
#include "stages/eval/draw.h"
#include "stages/eval/evaluate.h"
#include "stages/eval/report.h"
#include "stages/eval/tables.h"
#include "stages/eval/world_stats.h"
#include "stages/perception/perception_stages.h"
#include "stages/pretrain/tfg_eval.h"
#include "stages/pretrain/uoi_stage.h"
#include "stages/world/world_stages.h"

namespace zsnav::cli {

using pipeline::Status;

int CmdEvaluate(int argc, char** argv) {
  po::options_description d("zsnav evaluate");
  stages::EvalOptions o;
  const std::string agents = "random | oracle | " + models::NavNetNames();
  d.add_options()("help,h", "show this help")("world", po::value<std::string>(&o.world)->required(), "world folder")(
      "agent", po::value<std::string>(&o.agent)->default_value("random"), agents.c_str())(
      "checkpoint", po::value<std::string>(&o.checkpoint), "a learned agent's checkpoint (zsnav train --out)")(
      "split", po::value<std::string>(&o.split)->default_value("test"), "val | test | train (episodes drawn on the training scenes)")(
      "seeds", po::value<int>(&o.seeds)->default_value(3), "evaluation seeds (mean ± std over them)")(
      "obs", po::value<std::string>(&o.obs)->default_value("auto"), "observations: auto | memory | stream (read per step from the HDF5 files)")(
      "out", po::value<std::string>(&o.out), "write the result JSON here")(
      "trajectories", po::value<std::string>(&o.trajectories),
      "write every episode's states, actions and outcome here (JSON; zsnav draw reads it)")(
      "uoi-cls", po::value<std::string>(&o.uoi_cls)->default_value("uoi"),
      "an agent of unlabeled objects reads the CLS of its UOI (uoi) or the ground truth (ground_truth: "
      "make pretrain-gt)");
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code)) return code;
  std::string md;
  auto r = stages::Evaluate(o, &md);
  if (!r.ok()) return Fail(r.status());
  std::printf("%s", md.c_str());
  return 0;
}

namespace {
// A command's JSON written (atomically) to `out` if given, its Markdown printed.
int WriteAndPrint(const pipeline::StatusOr<pipeline::Json>& j, const std::string& out, const std::string& md) {
  if (!j.ok()) return Fail(j.status());
  if (!out.empty()) {
    Status ws = pipeline::WriteFileAtomic(out, j.value().dump(2) + "\n");
    if (!ws.ok()) return Fail(ws);
  }
  std::printf("%s", md.c_str());
  return 0;
}
}  // namespace

int CmdStats(int argc, char** argv) {
  po::options_description d("zsnav stats");
  stages::StatsOptions o;
  std::string out;
  d.add_options()("help,h", "show this help")("world", po::value<std::string>(&o.world)->required(), "world folder")(
      "eval", po::value<std::vector<std::string>>(&o.evals)->multitoken(),
      "zsnav evaluate --out files of this world: SR by L* bucket and by scene")(
      "draws", po::value<int>(&o.draws)->default_value(4000), "training episodes drawn per start rule")(
      "max-steps", po::value<int>(&o.max_steps)->default_value(0), "the training step limit (0: the world's)")(
      "out", po::value<std::string>(&out), "write the JSON here");
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code)) return code;
  std::string md;
  auto j = stages::WorldStats(o, &md);
  return WriteAndPrint(j, out, md);
}

int CmdSelect(int argc, char** argv) {
  po::options_description d("zsnav select");
  std::string world, ckpt, out, obs;
  int threads = 2;
  d.add_options()("help,h", "show this help")("world", po::value<std::string>(&world)->required(), "world folder")(
      "checkpoints", po::value<std::string>(&ckpt)->required(), "the run's checkpoint path (zsnav train --out)")(
      "obs", po::value<std::string>(&obs)->default_value("auto"), "observations: auto | memory | stream")(
      "out", po::value<std::string>(&out), "write the result JSON here")(
      "threads", po::value<int>(&threads)->default_value(2), "snapshots evaluated at a time");
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code)) return code;
  std::string md;
  auto j = stages::SelectCheckpoint(world, ckpt, &md, obs, threads);
  return WriteAndPrint(j, out, md);
}

int CmdDraw(int argc, char** argv) {
  po::options_description d("zsnav draw");
  stages::DrawOptions o;
  d.add_options()("help,h", "show this help")("world", po::value<std::string>(&o.world)->required(), "world folder")(
      "trajectories", po::value<std::vector<std::string>>(&o.trajectories)->required()->multitoken(),
      "zsnav evaluate --trajectories files: one panel each, side by side")(
      "episode", po::value<int>(&o.episode)->default_value(0), "the episode's index in the evaluation")(
      "seed", po::value<int>(&o.seed)->default_value(0), "the evaluation seed's run")(
      "out", po::value<std::string>(&o.out), "the PNG")(
      "video", po::value<std::string>(&o.video),
      "also a video (MJPEG AVI) of the one trajectory file's episode: first-person view beside the map")(
      "fps", po::value<double>(&o.fps)->default_value(o.fps), "the video's frames (steps) per second");
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code)) return code;
  Status s = stages::DrawEpisode(o);
  if (!s.ok()) return Fail(s);
  for (const std::string* p : {&o.out, &o.video})
    if (!p->empty()) std::printf("%s\n", p->c_str());
  return 0;
}

int CmdReport(int argc, char** argv) {
  po::options_description d("zsnav report");
  stages::ReportOptions o;
  d.add_options()("help,h", "show this help")("world", po::value<std::string>(&o.world)->required(), "world folder")(
      "out", po::value<std::string>(&o.out), "the report's folder (default WORLD/report)")(
      "trajectories", po::value<std::vector<std::string>>(&o.trajectories)->multitoken(),
      "two zsnav evaluate --trajectories files (the Baseline's, then LWMCM's): Fig. 7 panels")(
      "figures", po::value<int>(&o.figures)->default_value(3), "trajectory episodes drawn");
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code)) return code;
  std::string md;
  auto j = stages::WriteReport(o, &md);
  if (!j.ok()) return Fail(j.status());
  std::printf("%s", md.substr(0, md.find("## Tables")).c_str());  // the claims; the page has the rest
  return 0;
}

int CmdTable(int argc, char** argv) {
  po::options_description d("zsnav table");
  stages::TableOptions o;
  std::vector<std::string> rows;
  d.add_options()("help,h", "show this help")(
      "name", po::value<std::string>(&o.name)->required(),
      "the table's name (table2, table3: the paper's numbers are printed beside)")(
      "row", po::value<std::vector<std::string>>(&rows)->required(),
      "LABEL=EVAL.json[,EVAL.json...]: one evaluation file per training seed; repeat per row")(
      "resamples", po::value<int>(&o.resamples)->default_value(1000), "bootstrap resamples over episodes")(
      "buckets", po::value<std::vector<int>>(&o.buckets)->multitoken(), "L >= b rows (default 1; supp3: 1 5)")(
      "curves", po::value<std::string>(&o.curves), "also plot every row's and seed's training success rate (PNG)")(
      "out", po::value<std::string>(&o.out), "write OUT.md and OUT.json");
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code)) return code;
  for (const auto& r : rows) {
    auto spec = stages::ParseTableRow(r);
    if (!spec.ok()) return Fail(spec.status());
    o.rows.push_back(spec.value());
  }
  std::string md;
  auto j = stages::MakeTable(o, &md);
  if (!j.ok()) return Fail(j.status());
  std::printf("%s", md.c_str());
  return 0;
}

int CmdEvaluateTfg(int argc, char** argv) {
  po::options_description d("zsnav evaluate-tfg");
  stages::TfgEvalOptions o;
  d.add_options()("help,h", "show this help")("world", po::value<std::string>(&o.world)->required(), "world folder")(
      "out", po::value<std::string>(&o.out), "write the result JSON here")(
      "min-pixels", po::value<int>(&o.min_pixels)->default_value(o.min_pixels),
      "visible pixels a val instance needs to be cut (0: the world's crops setting)");
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code)) return code;
  std::string report;
  auto r = stages::EvaluateTfg(o, &report);
  if (!r.ok()) return Fail(r.status());
  std::printf("%s", report.c_str());
  return 0;
}

int CmdEvaluateUoi(int argc, char** argv) {
  po::options_description d("zsnav evaluate-uoi");
  std::string world, split, out;
  d.add_options()("help,h", "show this help")("world", po::value<std::string>(&world)->required(), "world folder")(
      "split", po::value<std::string>(&split)->default_value("val"), "val | test")(
      "out", po::value<std::string>(&out), "write the result JSON here");
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code)) return code;
  std::string report;
  auto r = stages::EvaluateUoi(world, split, out, &report);
  if (!r.ok()) return Fail(r.status());
  std::printf("%s", report.c_str());
  return 0;
}

int CmdEvaluateDetector(int argc, char** argv) {
  po::options_description d("zsnav evaluate-detector");
  std::string world, split, out;
  int max_states = 0;
  double iou = 0.5;
  d.add_options()("help,h", "show this help")("world", po::value<std::string>(&world)->required(), "world folder")(
      "split", po::value<std::string>(&split)->default_value("val"), "train | val | test")(
      "max-states", po::value<int>(&max_states)->default_value(0), "states per scene (0: all)")(
      "iou", po::value<double>(&iou)->default_value(0.5), "IoU of a true positive, in (0, 1]")(
      "out", po::value<std::string>(&out), "write the result JSON here");
  po::variables_map vm;
  int code = 0;
  if (!Parse(argc, argv, d, &vm, &code)) return code;
  const int si = data::SplitIndex(split);
  if (si < 0) return Fail(Status::InvalidArgument("--split: expected train|val|test, got '" + split + "'"));
  auto cfg = stages::LoadWorld(world);
  if (!cfg.ok()) return Fail(cfg.status());
  if (Status s = stages::CheckIou(iou, "--iou"); !s.ok()) return Fail(s);
  auto e = stages::EvaluateDetector(world, cfg.value(), si, max_states, iou);
  if (!e.ok()) return Fail(e.status());
  if (!out.empty()) {
    Status ws = pipeline::WriteFileAtomic(out, stages::DetectorEvaluationJson(e.value()) + "\n");
    if (!ws.ok()) return Fail(ws);
  }
  std::printf("%s", stages::DetectorEvaluationMarkdown(e.value()).c_str());
  return 0;
}

}  // namespace zsnav::cli
