find_package(benchmark REQUIRED)

add_executable(psys_bench bench_step.cpp)
psys_target_defaults(psys_bench)
target_link_libraries(psys_bench PRIVATE psys::engine benchmark::benchmark_main)

# The implicit step's linear algebra against Eigen baselines (Eigen's parallel SpMV
# needs OpenMP, so only this target links it). Has its own main (extra --psys_* flags).
find_package(OpenMP REQUIRED)
add_executable(psys_bench_implicit bench_implicit.cpp)
psys_target_defaults(psys_bench_implicit)
target_link_libraries(psys_bench_implicit PRIVATE psys::engine benchmark::benchmark OpenMP::OpenMP_CXX)

# Neighbour search and repulsion: the grid against all pairs and, if installed, a
# nanoflann k-d tree. Uses internal engine headers (the kernels, the all-pairs oracle,
# for_ranges, thread pinning), like the tests. Has its own main (extra --psys_* flags).
add_executable(psys_bench_grid bench_grid.cpp)
psys_target_defaults(psys_bench_grid)
target_include_directories(psys_bench_grid PRIVATE ${PROJECT_SOURCE_DIR}/engine/src)
target_link_libraries(psys_bench_grid PRIVATE psys::engine benchmark::benchmark)
find_path(NANOFLANN_INCLUDE_DIR nanoflann.hpp)
if(NANOFLANN_INCLUDE_DIR)
  target_include_directories(psys_bench_grid SYSTEM PRIVATE ${NANOFLANN_INCLUDE_DIR})
  target_compile_definitions(psys_bench_grid PRIVATE PSYS_HAVE_NANOFLANN)
else()
  message(STATUS "nanoflann.hpp not found: psys_bench_grid is built without the nanoflann baselines")
endif()

if(PSYS_BUILD_TESTS)
  # Smoke test: every benchmark builds and runs one short iteration (no timing is asserted).
  add_test(NAME bench_smoke COMMAND psys_bench --benchmark_min_time=0.001 --benchmark_format=console)
  # The same on the smallest jelly only; also fails if BM_Verify finds psys and Eigen disagree.
  add_test(NAME bench_implicit_smoke
           COMMAND psys_bench_implicit --psys_sizes=1000 --psys_triad_mib=8 --benchmark_min_time=0.001
                   --benchmark_format=console)
  # The smallest gas only; also fails if the start-up check (n = 10000) finds the grid,
  # nanoflann and all-pairs forces disagree.
  add_test(NAME bench_grid_smoke COMMAND psys_bench_grid --psys_sizes=1000 --benchmark_min_time=0.001
                                         --benchmark_format=console)
endif()
