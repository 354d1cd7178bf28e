add_library(zsnav_stages STATIC
  bench/bench.cc
  bench/bench_backbone.cc
  bench/bench_nn.cc
  bench/bench_tfg.cc
  bench/bench_train.cc
  eval/evaluate.cc
  eval/draw.cc
  eval/tables.cc
  eval/report.cc
  eval/world_stats.cc
  nav/agent.cc
  nav/curves.cc
  nav/plot.cc
  nav/nav_world.cc
  nav/rollout.cc
  nav/run_files.cc
  nav/train.cc
  nav/train_settings.cc
  formats/ai2thor_export.cc
  formats/ai2thor_import.cc
  perception/backbone_stage.cc
  perception/buffers_stage.cc
  perception/detector_eval.cc
  perception/detector_stage.cc
  perception/features_stage.cc
  perception/perception_common.cc
  perception/perception_settings.cc
  perception/perception_stages.cc
  pretrain/crops_stage.cc
  pretrain/tfg_eval.cc
  pretrain/tfg_stage.cc
  pretrain/uoi_buffers_stage.cc
  pretrain/uoi_stage.cc
  world/episodes_stage.cc
  world/graph_stage.cc
  world/render_stage.cc
  world/scenes_stage.cc
  world/world_io.cc
  world/world_runner.cc
)
target_include_directories(zsnav_stages PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(zsnav_stages PUBLIC zsnav_data zsnav_graph zsnav_models zsnav_pipeline PRIVATE zsnav_opencv)

add_executable(zsnav cli/main.cc cli/cli_common.cc cli/eval_commands.cc cli/tally.cc)
target_link_libraries(zsnav PRIVATE zsnav_stages Boost::program_options)

if(ZSNAV_PYTHON)
  pybind11_add_module(zsnav_py NO_EXTRAS python/module.cc python/artifact_reader.cc)
  target_link_libraries(zsnav_py PRIVATE zsnav_stages zsnav_hdf5)
  set_target_properties(zsnav_py PROPERTIES OUTPUT_NAME zsnav LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python)
endif()
