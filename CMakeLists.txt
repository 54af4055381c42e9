cmake_minimum_required(VERSION 3.25)
project(granular_dem LANGUAGES CXX VERSION 0.1.0)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(DEM_NATIVE "Optimise for the build machine's processor (-march=native)" ON)
option(DEM_BUILD_BENCH "Build the Google Benchmark micro-benchmarks" ON)
option(DEM_BUILD_TESTS "Build the doctest suite" ON)
option(DEM_FUZZ "Build the libFuzzer target of the case-file reader (clang)" OFF)

# Debian 12's xsimd 8.1 target links a target `xtl` that only xtl's package defines.
find_package(xtl REQUIRED)
find_package(xsimd REQUIRED)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED)
find_package(fmt REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json REQUIRED)

# The engine is header-only templates: one interface target carries includes, flags and deps.
add_library(dem INTERFACE)
target_include_directories(dem INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(dem INTERFACE xsimd Eigen3::Eigen OpenMP::OpenMP_CXX fmt::fmt
                                    nlohmann_json::nlohmann_json)
if(DEM_NATIVE)
  # No gathers from GCC's own loop vectoriser: it turned the per-particle force sum (a few
  # entries per particle through an index list) into 8-lane gathers with in-order reductions,
  # 1.5x slower than the scalar loop on this AMD core (perf, BENCHMARKS.md session 5). The pair
  # stage's gathers are written explicitly (xsimd) and are not affected.
  target_compile_options(dem INTERFACE -march=native
                                       $<$<CXX_COMPILER_ID:GNU>:-mtune-ctrl=^use_gather>)
endif()
target_compile_options(dem INTERFACE -Wall -Wextra $<$<CONFIG:Release>:-O3>)

add_subdirectory(drivers)
if(DEM_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(DEM_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(DEM_FUZZ)
  enable_testing()
  add_subdirectory(tests/fuzz)
endif()
