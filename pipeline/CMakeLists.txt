add_library(zsnav_pipeline STATIC
  artifact.cc
  h5.cc
  hash.cc
  json_config.cc
  log.cc
  progress.cc
  ranks.cc
  status.cc
)
target_include_directories(zsnav_pipeline PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(zsnav_pipeline PUBLIC zsnav_hdf5 nlohmann_json::nlohmann_json Threads::Threads)
# Ceres (data/'s placement refinement) last on every link line: Debian's
# libceres.a carries its own copies of Eigen's inline functions built for
# SSE2 (16-byte alignment, plain malloc), and the linker keeps the first
# copy it meets; ahead of an archive of ours, its aligned_malloc met our
# AVX-512 build's aligned_free (docs/notebook/2026-12-21-house.md).
target_link_libraries(zsnav_pipeline INTERFACE $<LINK_ONLY:Ceres::ceres>)
if(ZSNAV_MPI_FOUND)
  target_link_libraries(zsnav_pipeline PUBLIC MPI::MPI_C)
  target_compile_definitions(zsnav_pipeline PRIVATE ZSNAV_WITH_MPI)
endif()
