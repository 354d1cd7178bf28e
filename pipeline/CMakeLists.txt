add_library(zsnav_pipeline STATIC
  artifact.cc
  h5.cc
  hash.cc
  json_config.cc
  log.cc
  progress.cc
  status.cc
)
target_include_directories(zsnav_pipeline PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(zsnav_pipeline PUBLIC zsnav_hdf5 nlohmann_json::nlohmann_json Threads::Threads)
