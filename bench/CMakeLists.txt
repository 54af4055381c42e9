find_package(benchmark REQUIRED)

# Google Benchmark micro-benchmarks (see BENCHMARKS.md for how they are run and what they gave).
# bench_kernels.cpp is compiled once per real type (two object libraries linked into one
# executable): each kernel then sits in a translation unit like the drivers' and is inlined the
# same way (see the note at the end of bench_kernels.cpp).
foreach(real float double)
  add_library(bench_kernels_${real} OBJECT bench_kernels.cpp bench_scene.hpp)
  target_compile_definitions(bench_kernels_${real} PRIVATE DEM_BENCH_REAL=${real})
  target_include_directories(bench_kernels_${real} PRIVATE ${CMAKE_SOURCE_DIR})
  target_link_libraries(bench_kernels_${real} PRIVATE dem benchmark::benchmark)
endforeach()
add_executable(bench_kernels)
add_executable(bench_step bench_step.cpp bench_scene.hpp)
foreach(name bench_kernels bench_step)
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE dem benchmark::benchmark benchmark::benchmark_main)
endforeach()
target_link_libraries(bench_kernels PRIVATE bench_kernels_float bench_kernels_double)

# Smoke runs so CI keeps the benchmarks compiling and running: a very short min time, no timing
# assertions. The step smoke run leaves out the N scan (its large scenes take minutes to build).
if(DEM_BUILD_TESTS)
  add_test(NAME bench_kernels_smoke COMMAND bench_kernels --benchmark_min_time=0.01)
  add_test(NAME bench_step_smoke
           COMMAND bench_step --benchmark_min_time=0.01 "--benchmark_filter=^step/")
  set_tests_properties(bench_kernels_smoke bench_step_smoke PROPERTIES LABELS "bench" TIMEOUT 600)
endif()
