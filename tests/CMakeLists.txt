find_package(GTest REQUIRED)
include(GoogleTest)

set(ZSNAV_TEST_TMP ${CMAKE_BINARY_DIR}/test_tmp)
configure_file(support/test_paths.h.in ${CMAKE_CURRENT_BINARY_DIR}/test_paths.h @ONLY)

add_library(zsnav_test_support STATIC
  support/linear_nav.cc
  support/nav_check.cc
  support/tiny_world.cc
)
target_include_directories(zsnav_test_support PUBLIC ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(zsnav_test_support PUBLIC zsnav_stages GTest::gtest zsnav_opencv)

# zsnav_add_test(dir/name LABEL): tests/dir/name_test.cc, one executable each,
# every TEST a ctest entry with the label.
function(zsnav_add_test name label)
  string(REPLACE "/" "_" target ${name}_test)
  add_executable(${target} ${name}_test.cc)
  target_link_libraries(${target} PRIVATE zsnav_test_support GTest::gtest_main)
  gtest_discover_tests(${target} PROPERTIES LABELS ${label} DISCOVERY_TIMEOUT 60)
endfunction()

zsnav_add_test(pipeline/spine unit)
zsnav_add_test(data/catalog unit)
zsnav_add_test(data/world_config unit)
zsnav_add_test(data/scene_gen unit)
zsnav_add_test(graph/state_graph unit)
zsnav_add_test(graph/sparse_ops unit)
zsnav_add_test(stages/evaluate unit)
zsnav_add_test(models/nn gradcheck)
zsnav_add_test(models/nn2 gradcheck)
zsnav_add_test(models/nn3 gradcheck)
zsnav_add_test(models/nn4 gradcheck)
zsnav_add_test(models/detector gradcheck)
zsnav_add_test(models/baseline gradcheck)
zsnav_add_test(models/lwmcm gradcheck)
zsnav_add_test(models/peers gradcheck)
zsnav_add_test(models/float unit)
zsnav_add_test(models/bf16 unit)
zsnav_add_test(models/torchvision unit)
zsnav_add_test(render/renderer render)
zsnav_add_test(stages/world e2e)
zsnav_add_test(stages/ai2thor e2e)
zsnav_add_test(stages/perception e2e)
zsnav_add_test(stages/detector e2e)
zsnav_add_test(stages/train e2e)
zsnav_add_test(stages/agent_interface e2e)
zsnav_add_test(stages/train_settings unit)
zsnav_add_test(stages/perception_settings unit)
zsnav_add_test(stages/docs unit)
zsnav_add_test(stages/crops e2e)
add_dependencies(stages_detector_test zsnav)
add_dependencies(stages_train_test zsnav)
add_dependencies(stages_perception_test zsnav)
add_dependencies(stages_world_test zsnav)  # the CLI tests run the binary
zsnav_add_test(stages/tfg e2e)
zsnav_add_test(stages/uoi e2e)
zsnav_add_test(stages/lwmcm e2e)
zsnav_add_test(stages/peers e2e)
zsnav_add_test(stages/tables e2e)
add_dependencies(stages_tables_test zsnav)
zsnav_add_test(stages/kill e2e)
add_dependencies(stages_kill_test zsnav)  # it kills the binary
