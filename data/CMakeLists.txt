# The shipped catalog is compiled into the binary.
set(ZSNAV_CATALOG_JSON ${CMAKE_CURRENT_SOURCE_DIR}/catalog/catalog.json)
set(ZSNAV_CATALOG_CC ${CMAKE_CURRENT_BINARY_DIR}/catalog_embedded.cc)
add_custom_command(
  OUTPUT ${ZSNAV_CATALOG_CC}
  COMMAND ${CMAKE_COMMAND} -DIN=${ZSNAV_CATALOG_JSON} -DOUT=${ZSNAV_CATALOG_CC}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/catalog/embed.cmake
  DEPENDS ${ZSNAV_CATALOG_JSON} ${CMAKE_CURRENT_SOURCE_DIR}/catalog/embed.cmake
  COMMENT "Embedding catalog.json")

add_library(zsnav_data STATIC
  catalog/appearance.cc
  catalog/catalog.cc
  ${ZSNAV_CATALOG_CC}
  env/episode_sampler.cc
  env/offline_env.cc
  env/reward_shaping.cc
  render/mesh.cc
  render/renderer.cc
  store/frames.cc
  store/class_prior.cc
  store/nav_data.cc
  store/object_buffers.cc
  store/uoi_buffers.cc
  world/scene_gen.cc
  world/scene_io.cc
  world/world_config.cc
)
target_include_directories(zsnav_data PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(zsnav_data SYSTEM PRIVATE ${OSMESA_INCLUDE_DIR})
# Ceres: its headers here, its library at the very end of every link line
# (pipeline/CMakeLists.txt says why).
target_include_directories(zsnav_data SYSTEM PRIVATE $<TARGET_PROPERTY:Ceres::ceres,INTERFACE_INCLUDE_DIRECTORIES>)
target_compile_definitions(zsnav_data PRIVATE $<TARGET_PROPERTY:Ceres::ceres,INTERFACE_COMPILE_DEFINITIONS>)
target_link_libraries(zsnav_data PUBLIC zsnav_pipeline Eigen3::Eigen PRIVATE ${OSMESA_LIBRARY})
