# The case-file fuzz target (libFuzzer, clang only): `cmake --preset fuzz`, then ctest runs it for
# a bounded time from a seed corpus of the shipped case files.
add_executable(fuzz_case_reader fuzz_case_reader.cpp)
target_include_directories(fuzz_case_reader PRIVATE ${CMAKE_SOURCE_DIR})
target_link_libraries(fuzz_case_reader PRIVATE fmt::fmt tomlplusplus::tomlplusplus
                                               nlohmann_json::nlohmann_json)
target_compile_options(fuzz_case_reader PRIVATE -fsanitize=fuzzer,address,undefined
                                                -fno-sanitize-recover=undefined -g -O1)
target_link_options(fuzz_case_reader PRIVATE -fsanitize=fuzzer,address,undefined)

file(GLOB seeds ${CMAKE_SOURCE_DIR}/cases/*.toml ${CMAKE_SOURCE_DIR}/cases/sweeps/*.toml)
file(MAKE_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz_corpus)
file(COPY ${seeds} DESTINATION ${CMAKE_BINARY_DIR}/fuzz_corpus)
set(DEM_FUZZ_SECONDS 60 CACHE STRING "how long ctest fuzzes the case-file reader")
add_test(NAME fuzz_case_reader
         COMMAND fuzz_case_reader -max_total_time=${DEM_FUZZ_SECONDS} -seed=1 -timeout=10
                 -rss_limit_mb=2048 ${CMAKE_BINARY_DIR}/fuzz_corpus)
set_tests_properties(fuzz_case_reader PROPERTIES LABELS "fuzz")
