// What every zsnav subcommand shares: the usage text, the one-line failure
// (exit code 2) and the flag parser (exit code 1 on a usage error).
#pragma once

#include <boost/program_options.hpp>

#include "pipeline/status.h"

namespace zsnav::cli {

namespace po = boost::program_options;

extern const char* const kUsage;
// Prints "zsnav: <status>" and returns 2.
int Fail(const pipeline::Status& s);
// Parses argv after the subcommand; returns false (and prints) on --help or
// error, with the exit code in *code.
bool Parse(int argc, char** argv, const po::options_description& desc, po::variables_map* vm, int* code,
           const po::positional_options_description* pos = nullptr);

}  // namespace zsnav::cli
