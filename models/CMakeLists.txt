add_library(zsnav_models STATIC
  baselines/adaptive_actor.cc
  baselines/baseline_nav.cc
  baselines/baseline_net.cc
  baselines/gman_net.cc
  baselines/savn_net.cc
  baselines/simple_agents.cc
  baselines/sp_net.cc
  checkpoint.cc
  lwmcm/lwmcm_net.cc
  lwmcm/object_graph.cc
  nav/registry.cc
  nn/bf16_gemm.cc
  nn/blas.cc
  nn/detection.cc
  perception/augment.cc
  perception/darknet_export.cc
  perception/detector.cc
  perception/detector_metrics.cc
  perception/torchvision_io.cc
  tfg/tfg.cc
  uoi/uoi.cc
)
target_include_directories(zsnav_models PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(zsnav_models PUBLIC zsnav_pipeline zsnav_graph Eigen3::Eigen ${OPENBLAS_LIBRARY} PRIVATE zsnav_opencv)
# nn/blas.cc sets OpenBLAS to the calling thread before main(); -u keeps it
# in every program that links this archive.
target_link_options(zsnav_models INTERFACE "LINKER:-u,zsnav_blas_threads")
