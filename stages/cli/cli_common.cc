#include "stages/cli/cli_common.h"

#include <cstdio>
#include <iostream>

namespace zsnav::cli {

const char* const kUsage =
    "usage: zsnav <command> [options]   (zsnav <command> --help)\n"
    "  world     build a world: scenes, render, graph, episodes (resumable)\n"
    "  plan      write world.json and world.mk (make -j2 -f DIR/world.mk all)\n"
    "  stage     run one stage: scenes|render|graph|features|buffers|uoi-buffers --scene NAME, or\n"
    "            episodes|backbone|detector|crops|tfg|tfg-generate|uoi\n"
    "  perception  backbone and detector pretrained on known classes, feature maps and object buffers\n"
    "  evaluate-detector  mAP@0.5 per known class of the detector on val (--world DIR)\n"
    "  evaluate-tfg  do generated images of unlabeled classes look like their class to the backbone? (--world DIR)\n"
    "  evaluate-uoi  precision, recall and AP of the unlabeled object identifier (--world DIR --split val|test)\n"
    "  train     A3C training of a navigation agent (--model) on a world's training scenes (resumable)\n"
    "  select    evaluate every saved checkpoint of a run on val and name the best\n"
    "  evaluate  SR/SPL of an agent (random, oracle or a trained model) on a world's val or test episodes\n"
    "  draw      a top-down map of an evaluated episode's trajectory (--trajectories from evaluate)\n"
    "  table     a table of evaluations (rows of training seeds): mean ± std, 95% bootstrap CI, the paper's numbers\n"
    "  stats     a world's splits side by side (rooms, doors, area, objects, L*), training starts, SR by L* and scene\n"
    "  report    WORLD/report/README.md: the paper's claims checked on the tables, figures, artifacts, times\n"
    "  export    ai2thor --world DIR --out OUT: the AI2-THOR offline format (SAVN line)\n"
    "  import    ai2thor --in OUT --out DIR: AI2-THOR offline data into a zsnav world\n"
    "  catalog   print the class splits and attributes of the embedded catalog\n"
    "  bench     render | env | nn | backbone | train | tfg | uoi: throughput figures\n"
    "  tally     one progress line per stage of a world.mk run (make demo)\n";

int Fail(const pipeline::Status& s) {
  std::fprintf(stderr, "zsnav: %s\n", s.ToString().c_str());
  return 2;
}

// Parses argv after the subcommand; returns false (and prints) on --help or error.
bool Parse(int argc, char** argv, const po::options_description& desc, po::variables_map* vm, int* code,
           const po::positional_options_description* pos) {
  try {
    auto parser = po::command_line_parser(argc, argv).options(desc);
    if (pos) parser.positional(*pos);
    po::store(parser.run(), *vm);
    if (vm->count("help")) {  // before notify(): --help needs none of the required flags
      std::cout << desc;
      *code = 0;
      return false;
    }
    po::notify(*vm);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "zsnav: %s\n%s", e.what(), kUsage);
    *code = 1;
    return false;
  }
  return true;
}

}  // namespace zsnav::cli
