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
option(DEM_LLVM_OPENMP "GCC builds: LLVM's OpenMP runtime (libomp) instead of libgomp" ON)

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
target_link_libraries(dem INTERFACE xsimd Eigen3::Eigen fmt::fmt nlohmann_json::nlohmann_json)
# The OpenMP runtime. libgomp ends every barrier (and so every parallel region, two per region)
# with a futex system call, even when no thread sleeps on it: ~7 per 2-thread step. On a kernel
# with page-table isolation and no PCID (this project's VM) each system call empties the TLB,
# and the next pass refills it: the 2-thread sheared cell of issue 5 ran 4276-4418 steps/s on
# libgomp against 4456-4617 on libomp (BENCHMARKS.md session 23), which spins on its barriers
# without system calls. GCC's code calls the runtime through the GOMP_* interface, which libomp
# implements; the trajectories are the same bits.
set(DEM_OPENMP_RUNTIME "libgomp")
if(DEM_LLVM_OPENMP AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  find_library(DEM_LIBOMP NAMES omp PATHS /usr/lib/llvm-16/lib /usr/lib/llvm-15/lib
                                            /usr/lib/llvm-14/lib NO_DEFAULT_PATH)
  if(DEM_LIBOMP)
    find_package(Threads REQUIRED)
    # Compiled with -fopenmp, linked without it (which would add libgomp) and with libomp.
    target_compile_options(dem INTERFACE -fopenmp)
    target_link_libraries(dem INTERFACE ${DEM_LIBOMP} Threads::Threads)
    set(DEM_OPENMP_RUNTIME "${DEM_LIBOMP}")
  else()
    message(STATUS "DEM_LLVM_OPENMP: no libomp found (Debian: libomp-dev); using libgomp")
  endif()
endif()
if(DEM_OPENMP_RUNTIME STREQUAL "libgomp")
  target_link_libraries(dem INTERFACE OpenMP::OpenMP_CXX)
endif()
message(STATUS "OpenMP runtime: ${DEM_OPENMP_RUNTIME}")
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
