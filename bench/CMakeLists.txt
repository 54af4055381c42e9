find_package(benchmark REQUIRED)

# Google Benchmark micro-benchmarks (see BENCHMARKS.md for how they are run and what they gave).
foreach(name bench_kernels bench_step)
  add_executable(${name} ${name}.cpp bench_scene.hpp)
  target_include_directories(${name} PRIVATE ${CMAKE_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE dem benchmark::benchmark benchmark::benchmark_main)
endforeach()

# Smoke runs so CI keeps the benchmarks compiling and running: a very short min time, no timing
# assertions. The step smoke run leaves out the large scans (their scene setup alone takes long).
if(DEM_BUILD_TESTS)
  add_test(NAME bench_kernels_smoke COMMAND bench_kernels --benchmark_min_time=0.01)
  add_test(NAME bench_step_smoke
           COMMAND bench_step --benchmark_min_time=0.01 "--benchmark_filter=^step/")
  set_tests_properties(bench_kernels_smoke bench_step_smoke PROPERTIES LABELS "bench" TIMEOUT 600)
endif()
