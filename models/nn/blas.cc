// zsnav's Eigen products run through OpenBLAS (EIGEN_USE_BLAS, set for the
// whole build in the top-level CMakeLists.txt). Every GEMM runs on the
// calling thread: zsnav's own workers (A3C's Hogwild threads, Conv2d's
// intra-op chunks, one scene per core) are its parallelism, and a BLAS
// thread pool under them would only oversubscribe the cores. An explicit
// OPENBLAS_NUM_THREADS (or OMP_NUM_THREADS) still wins.
//
// This runs before main() in every program that links zsnav_models: the
// library's link options name `zsnav_blas_threads` undefined (-u), so the
// linker always takes this object out of the archive.
#include <cstdlib>

extern "C" void openblas_set_num_threads(int);

namespace {
int OneBlasThread() {
  if (std::getenv("OPENBLAS_NUM_THREADS") || std::getenv("OMP_NUM_THREADS")) return 0;
  openblas_set_num_threads(1);
  return 1;
}
}  // namespace

extern "C" {
extern const int zsnav_blas_threads;
const int zsnav_blas_threads = OneBlasThread();
}
