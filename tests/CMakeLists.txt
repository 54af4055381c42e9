find_package(doctest REQUIRED)

# doctest's main, compiled once for every test executable (it takes as long as a test file).
add_library(dem_test_main STATIC test_main.cpp)
target_link_libraries(dem_test_main PUBLIC doctest::doctest PRIVATE dem) # dem's flags

# Each test file is its own executable so ctest can label and time them apart.
function(dem_test name)
  cmake_parse_arguments(T "" "" "LABELS;SHARDS" ${ARGN})
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE dem dem_test_main tomlplusplus::tomlplusplus)
  # A long file can be split into ctest entries by doctest test-case patterns (SHARDS
  # "tag=pattern": entry ${name}_tag; the rest runs as ${name}), so that `ctest -j` spreads it
  # over the cores.
  set(entries ${name})
  set(excluded "")
  foreach(shard IN LISTS T_SHARDS)
    string(REPLACE "=" ";" parts "${shard}")
    list(GET parts 0 tag)
    list(GET parts 1 pattern)
    add_test(NAME ${name}_${tag} COMMAND ${name} "--test-case=${pattern}")
    list(APPEND entries ${name}_${tag})
    list(APPEND excluded "${pattern}")
  endforeach()
  if(excluded)
    list(JOIN excluded "," excluded)
    add_test(NAME ${name} COMMAND ${name} "--test-case-exclude=${excluded}")
  else()
    add_test(NAME ${name} COMMAND ${name})
  endif()
  # One thread per test: ctest runs tests side by side, and oversubscribed OpenMP spins badly.
  # Passive waiting: a thread at a barrier sleeps instead of spinning, which with ctest -j and
  # 2-thread tests on 2 cores halved a thread test's time (results do not depend on it).
  set_tests_properties(${entries} PROPERTIES LABELS "${T_LABELS}"
                       ENVIRONMENT "DEM_BUILD=${CMAKE_BINARY_DIR};DEM_SOURCE=${CMAKE_SOURCE_DIR};OMP_NUM_THREADS=1;OMP_WAIT_POLICY=PASSIVE")
  set_property(GLOBAL APPEND PROPERTY dem_test_executables ${name})
  set_property(GLOBAL PROPERTY dem_test_entries_${name} ${entries})
endfunction()

# Tests labelled sanitize or threads are built by the sanitize and threads presets (through the
# aggregates at the end) and run by their test presets (CMakePresets.json filters on the label).
dem_test(test_pair_list LABELS "core;sanitize" SHARDS
         "threads=a prune gives the same list*,a plane list is its definition*")
set_tests_properties(test_pair_list_threads PROPERTIES LABELS "core;sanitize;threads")
dem_test(test_history LABELS "core;sanitize")
dem_test(test_far_field LABELS "core;sanitize;threads" SHARDS "threads=far field: 1 and 2 threads*")
# The thread test's two dense runs per type took 90 s under ASan: TSan (threads) and release only.
set_tests_properties(test_far_field_threads PROPERTIES LABELS "core;threads")
dem_test(test_integrator LABELS "core;sanitize;threads" SHARDS "pruning=a pruned pair list*"
         "kept=channel forces kept only where asked*,picked batches*")
# 21 dense runs: release only (under ASan it ran past 10 minutes); the other entries prune too
# (the engine's default), so the sanitizers still see every pruning code path. The kept shard
# takes half the rest under ASan (90 s), so that ctest -j spreads the file over both cores.
set_tests_properties(test_integrator_pruning PROPERTIES LABELS "core")
dem_test(test_input LABELS "core;sanitize")
dem_test(test_statistics LABELS "core;sanitize")
dem_test(test_hertz LABELS "models")
dem_test(test_lubrication LABELS "models")
dem_test(test_implicit_damping LABELS "models;sanitize;threads")
dem_test(test_simd LABELS "models;sanitize")
dem_test(test_conservation LABELS "models")
dem_test(test_collide_cli LABELS "drivers")
add_dependencies(test_collide_cli collide)
dem_test(test_shear_cell LABELS "drivers" SHARDS "stability=stability*" "restart=*restart*")
target_link_libraries(test_shear_cell PRIVATE nlohmann_json::nlohmann_json)
add_dependencies(test_shear_cell shear_cell)
dem_test(test_stress LABELS "drivers;stress")
target_link_libraries(test_stress PRIVATE nlohmann_json::nlohmann_json)
add_dependencies(test_stress shear_cell collide)
dem_test(test_sweep LABELS "drivers")
add_dependencies(test_sweep sweep shear_cell)
if(TARGET sweep_mpi)
  add_dependencies(test_sweep sweep_mpi)
  target_compile_definitions(test_sweep PRIVATE DEM_HAVE_MPI)
  # CI runs as root; Open MPI refuses that unless told.
  set_property(TEST test_sweep APPEND PROPERTY ENVIRONMENT
               "OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;OMPI_MCA_rmaps_base_oversubscribe=1;OMPI_MCA_btl_vader_single_copy_mechanism=none")
endif()

# The study's fitting code (tools/rheology.py) against synthetic data of known parameters.
add_test(NAME test_rheology COMMAND /usr/bin/python3 ${CMAKE_SOURCE_DIR}/tools/test_rheology.py)
set_tests_properties(test_rheology PROPERTIES LABELS "tools")

# What the sanitize and threads build presets build: every test executable with an entry labelled
# so. One target each, so that make builds the executables side by side (given several targets, a
# top-level make builds them one at a time).
foreach(label IN ITEMS sanitize threads)
  add_custom_target(dem_${label}_tests)
endforeach()
get_property(executables GLOBAL PROPERTY dem_test_executables)
foreach(executable IN LISTS executables)
  get_property(entries GLOBAL PROPERTY dem_test_entries_${executable})
  foreach(entry IN LISTS entries)
    get_test_property(${entry} LABELS labels)
    foreach(label IN ITEMS sanitize threads)
      if(label IN_LIST labels)
        add_dependencies(dem_${label}_tests ${executable})
      endif()
    endforeach()
  endforeach()
endforeach()
