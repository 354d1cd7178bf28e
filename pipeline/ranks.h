// The ranks of an MPI job (zsnav train under mpirun): MPI is initialised
// only when the process was started by an MPI launcher (Open MPI's or a
// PMI one's environment), so a build with MPI runs alone as before and a
// build without MPI (ZSNAV_WITH_MPI undefined) is always one rank.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace zsnav::pipeline {

class Ranks {
 public:
  // Initialises MPI under a launcher; finalises it when destroyed.
  Ranks(int* argc, char*** argv);
  ~Ranks();
  Ranks(const Ranks&) = delete;
  Ranks& operator=(const Ranks&) = delete;
};

int Rank();       // 0 when alone
int RankCount();  // 1 when alone

// In-place sums over every rank (no-ops alone); every rank must call them
// in the same order.
void SumAll(float* data, size_t n);
void SumAll(int64_t* data, size_t n);
// Prints `why` and ends every rank (MPI_Abort; exit(1) alone).
[[noreturn]] void AbortAll(const std::string& why);

}  // namespace zsnav::pipeline
