// The evaluation subcommands: evaluate, select, table, draw, and the
// pretraining evaluations (evaluate-detector, -tfg, -uoi).
#pragma once

namespace zsnav::cli {

int CmdEvaluate(int argc, char** argv);
int CmdSelect(int argc, char** argv);
int CmdDraw(int argc, char** argv);
int CmdTable(int argc, char** argv);
int CmdStats(int argc, char** argv);
int CmdReport(int argc, char** argv);
int CmdEvaluateTfg(int argc, char** argv);
int CmdEvaluateUoi(int argc, char** argv);
int CmdEvaluateDetector(int argc, char** argv);

}  // namespace zsnav::cli
