cmake_minimum_required(VERSION 3.20)
project(zsnav VERSION 0.1.0 LANGUAGES C CXX)

option(ZSNAV_BUILD_TESTS "Build the GoogleTest suite" ON)
option(ZSNAV_WITH_OSMESA "Build the OSMesa renderer" ON)
option(ZSNAV_WERROR "Treat warnings as errors" OFF)
option(ZSNAV_SANITIZE_ADDRESS "Build with AddressSanitizer" OFF)
option(ZSNAV_SANITIZE_UNDEFINED "Build with UndefinedBehaviorSanitizer" OFF)
option(ZSNAV_NATIVE "Build with -march=native" OFF)
set(ZSNAV_ISA "auto" CACHE STRING "x86-64 instruction set: auto (AVX-512 when this machine has it, else AVX2), avx512, avx2, sse2")

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

add_compile_options(-Wall -Wextra -Wno-unused-parameter)
if(ZSNAV_WERROR)
  add_compile_options(-Werror)
endif()
if(ZSNAV_NATIVE)
  add_compile_options(-march=native)
elseif(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  # Eigen's GEMM kernels are where the ISA matters (measured here: 104-110
  # GFLOP/s with AVX2, 157 with AVX-512 on one core). -ffp-contract=off
  # keeps our scalar code IEEE-identical across ISAs (same seeds, same bytes).
  set(_isa ${ZSNAV_ISA})
  if(_isa STREQUAL "auto")
    set(_isa "sse2")
    if(EXISTS /proc/cpuinfo)
      file(READ /proc/cpuinfo _cpu)
      if(_cpu MATCHES "avx512f" AND _cpu MATCHES "avx512bw" AND _cpu MATCHES "avx512dq" AND _cpu MATCHES "avx512vl")
        set(_isa "avx512")
      elseif(_cpu MATCHES "avx2" AND _cpu MATCHES " fma")
        set(_isa "avx2")
      endif()
    endif()
  endif()
  message(STATUS "zsnav: instruction set ${_isa}")
  if(_isa STREQUAL "avx512")
    # GCC 12 warns falsely inside its own AVX-512 intrinsics (Eigen packets).
    add_compile_options(-march=x86-64-v4 -ffp-contract=off -Wno-maybe-uninitialized -Wno-uninitialized)
  elseif(_isa STREQUAL "avx2")
    add_compile_options(-mavx2 -mfma -ffp-contract=off)
  endif()
endif()
if(ZSNAV_SANITIZE_ADDRESS)
  add_compile_options(-fsanitize=address -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address)
endif()
if(ZSNAV_SANITIZE_UNDEFINED)
  add_compile_options(-fsanitize=undefined)
  add_link_options(-fsanitize=undefined)
endif()

find_package(Threads REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
# OpenBLAS under Eigen: every dense product of float or double goes to its
# sgemm/dgemm (measured here at the A3C trainer's LSTM shapes, one core:
# 1.2-1.5x Eigen's own kernels at 64 rows, 1.05-1.2x at 640). It is
# also the BLAS that SuiteSparse's CHOLMOD resolves to. One definition for
# every translation unit, or Eigen's product kernels would differ between
# objects. models/nn/blas.cc keeps its GEMMs on the calling thread.
find_library(OPENBLAS_LIBRARY NAMES openblas REQUIRED)
add_compile_definitions(EIGEN_USE_BLAS)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(Ceres REQUIRED)
find_package(Boost 1.74 REQUIRED COMPONENTS program_options graph)
find_package(nlohmann_json 3 REQUIRED)
# OpenCV: Debian's per-module -dev packages ship no CMake config (only the
# libopencv-dev meta package does, with every module); find them directly.
find_path(OPENCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
add_library(zsnav_opencv INTERFACE)
foreach(m core imgproc imgcodecs dnn videoio)
  find_library(OPENCV_${m}_LIBRARY NAMES opencv_${m} REQUIRED)
  target_link_libraries(zsnav_opencv INTERFACE ${OPENCV_${m}_LIBRARY})
endforeach()
target_include_directories(zsnav_opencv SYSTEM INTERFACE ${OPENCV_INCLUDE_DIR})
# SuiteSparse's CHOLMOD (sparse x dense products of the GCN).
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY NAMES cholmod REQUIRED)
find_library(SUITESPARSE_CONFIG_LIBRARY NAMES suitesparseconfig REQUIRED)
add_library(zsnav_cholmod INTERFACE)
target_include_directories(zsnav_cholmod SYSTEM INTERFACE ${CHOLMOD_INCLUDE_DIR})
target_link_libraries(zsnav_cholmod INTERFACE ${CHOLMOD_LIBRARY} ${SUITESPARSE_CONFIG_LIBRARY})
# SuiteSparse:GraphBLAS (float32 sparse x dense products, GrB_mxm).
find_path(GRAPHBLAS_INCLUDE_DIR GraphBLAS.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(GRAPHBLAS_LIBRARY NAMES graphblas REQUIRED)
add_library(zsnav_graphblas INTERFACE)
target_include_directories(zsnav_graphblas SYSTEM INTERFACE ${GRAPHBLAS_INCLUDE_DIR})
target_link_libraries(zsnav_graphblas INTERFACE ${GRAPHBLAS_LIBRARY})

if(ZSNAV_WITH_OSMESA)
  find_library(OSMESA_LIBRARY NAMES OSMesa REQUIRED)
  find_path(OSMESA_INCLUDE_DIR GL/osmesa.h REQUIRED)
endif()

# One interface target for HDF5's C API (FindHDF5 gives variables on 3.25).
add_library(zsnav_hdf5 INTERFACE)
target_include_directories(zsnav_hdf5 SYSTEM INTERFACE ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
target_link_libraries(zsnav_hdf5 INTERFACE ${HDF5_C_LIBRARIES} ${HDF5_LIBRARIES})
target_compile_definitions(zsnav_hdf5 INTERFACE ${HDF5_DEFINITIONS})

add_subdirectory(pipeline)
add_subdirectory(graph)
add_subdirectory(data)
add_subdirectory(models)
add_subdirectory(stages)

if(ZSNAV_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
