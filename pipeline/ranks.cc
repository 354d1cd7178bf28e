#include "pipeline/ranks.h"

#include <cstdio>
#include <cstdlib>
#include <type_traits>

#include "pipeline/check.h"

#ifdef ZSNAV_WITH_MPI
#define OMPI_SKIP_MPICXX 1  // the C API only (the C++ bindings need their own library)
#define MPICH_SKIP_MPICXX 1
#include <mpi.h>
#endif

namespace zsnav::pipeline {
namespace {
int rank_ = 0, count_ = 1;
bool initialised_ = false;

bool UnderLauncher() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "SLURM_PMIX_MAPPING_SERV"})
    if (std::getenv(v)) return true;
  return false;
}
}  // namespace

Ranks::Ranks(int* argc, char*** argv) {
#ifdef ZSNAV_WITH_MPI
  if (!UnderLauncher()) return;
  int provided = 0;
  // Collectives come from the main thread only; the workers are threads.
  MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided);
  MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
  MPI_Comm_size(MPI_COMM_WORLD, &count_);
  initialised_ = true;
#else
  (void)argc, (void)argv;
#endif
}

Ranks::~Ranks() {
#ifdef ZSNAV_WITH_MPI
  if (initialised_) MPI_Finalize();
#endif
  initialised_ = false, rank_ = 0, count_ = 1;
}

int Rank() { return rank_; }
int RankCount() { return count_; }

namespace {
template <class T>
void SumInPlace(T* data, size_t n) {
  if (count_ == 1) return;
#ifdef ZSNAV_WITH_MPI
  const MPI_Datatype type = std::is_same_v<T, float> ? MPI_FLOAT : MPI_INT64_T;
  ZSNAV_CHECK_EQ(MPI_Allreduce(MPI_IN_PLACE, data, int(n), type, MPI_SUM, MPI_COMM_WORLD), MPI_SUCCESS)
      << "MPI_Allreduce of " << n << " values";
#else
  (void)data, (void)n;
#endif
}
}  // namespace

void SumAll(float* data, size_t n) { SumInPlace(data, n); }
void SumAll(int64_t* data, size_t n) { SumInPlace(data, n); }

void AbortAll(const std::string& why) {
  std::fprintf(stderr, "zsnav (rank %d of %d): %s\n", rank_, count_, why.c_str());
#ifdef ZSNAV_WITH_MPI
  if (initialised_) MPI_Abort(MPI_COMM_WORLD, 1);
#endif
  std::exit(1);
}

}  // namespace zsnav::pipeline
