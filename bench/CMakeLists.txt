find_package(benchmark REQUIRED)

add_executable(psys_bench bench_step.cpp)
psys_target_defaults(psys_bench)
target_link_libraries(psys_bench PRIVATE psys::engine benchmark::benchmark_main)

if(PSYS_BUILD_TESTS)
  # Smoke test: every benchmark builds and runs one short iteration (no timing is asserted).
  add_test(NAME bench_smoke COMMAND psys_bench --benchmark_min_time=0.001 --benchmark_format=console)
endif()
