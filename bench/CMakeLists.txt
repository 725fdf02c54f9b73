find_package(benchmark REQUIRED)

# The suite (issue 5): triad, forces and Jacobians per kind, whole steps; tools/bench
# runs it and tools/bench_table.py tabulates it. Has its own main (--psys_* flags);
# uses the engine's internal thread pinning (bench_arena.hpp).
add_executable(psys_bench bench_suite.cpp)
psys_target_defaults(psys_bench)
target_include_directories(psys_bench PRIVATE ${PROJECT_SOURCE_DIR}/engine/src)
target_link_libraries(psys_bench PRIVATE psys::engine benchmark::benchmark)

# The implicit step (psys's preconditioners at h = 0.001 .. 0.05) against Eigen
# baselines (Eigen's parallel SpMV needs OpenMP, so only this target links it) and,
# if installed, PETSc (KSPCG + PCGAMG; tools/install-deps.sh with PSYS_WITH_PETSC=1).
# Has its own main (extra --psys_* flags); uses the engine's internal for_ranges and
# thread pinning (bench_arena.hpp).
find_package(OpenMP REQUIRED)
add_executable(psys_bench_implicit bench_implicit.cpp)
psys_target_defaults(psys_bench_implicit)
target_include_directories(psys_bench_implicit PRIVATE ${PROJECT_SOURCE_DIR}/engine/src)
target_link_libraries(psys_bench_implicit PRIVATE psys::engine benchmark::benchmark OpenMP::OpenMP_CXX)
option(PSYS_BENCH_PETSC "psys_bench_implicit: the PETSc baseline, if PETSc is found" ON)
set(psys_petsc_found FALSE)
if(PSYS_BENCH_PETSC)
  find_package(PkgConfig QUIET)
  if(PkgConfig_FOUND)
    pkg_check_modules(PETSC QUIET IMPORTED_TARGET PETSc)
    if(NOT PETSC_FOUND)
      pkg_check_modules(PETSC QUIET IMPORTED_TARGET petsc)
    endif()
  endif()
  if(PETSC_FOUND)
    # PETSc's headers include mpi.h, which its pkg-config file does not point to (the
    # MPI C API from C++: the project has no C language, and needs no MPI C++ bindings).
    set(MPI_CXX_SKIP_MPICXX TRUE)
    find_package(MPI QUIET COMPONENTS CXX)
    if(MPI_CXX_FOUND)
      set(psys_petsc_found TRUE)
    endif()
  endif()
endif()
if(psys_petsc_found)
  target_link_libraries(psys_bench_implicit PRIVATE PkgConfig::PETSC MPI::MPI_CXX)
  target_compile_definitions(psys_bench_implicit PRIVATE PSYS_HAVE_PETSC)
  message(STATUS "PETSc ${PETSC_VERSION}: psys_bench_implicit has the PETSc baseline")
elseif(PSYS_BENCH_PETSC)
  message(STATUS "PETSc (pkg-config PETSc or petsc, and MPI) not found: psys_bench_implicit is built without the PETSc baseline")
endif()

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
  # Smoke test: every benchmark of the suite runs one short iteration on the smallest
  # size (no timing is asserted).
  add_test(NAME bench_smoke COMMAND psys_bench --psys_sizes=1000 --psys_triad_mib=8 --benchmark_min_time=0.001
                                    --benchmark_format=console)
  # A couple of benchmarks to JSON, then tools/bench_table.py on it: fails if the table
  # tool fails or prints no benchmark rows.
  add_test(NAME bench_table_smoke
           COMMAND bash -c [=[
set -euo pipefail
"$1" --psys_sizes=1000 --psys_triad_mib=8 --benchmark_min_time=0.01 \
  --benchmark_filter='^BM_(Triad|Force/spring|Step/verlet/jelly)/' --benchmark_out="$3" --benchmark_out_format=json \
  >/dev/null
table=$("$2" "$3")
printf '%s\n' "$table"
rows=$(grep -c '^| BM_' <<<"$table" || true)
[ "$rows" -ge 6 ] || { echo "bench_table_smoke: expected >= 6 table rows, got $rows" >&2; exit 1; }
]=] bench_table_smoke $<TARGET_FILE:psys_bench> ${PROJECT_SOURCE_DIR}/tools/bench_table.py
                   ${CMAKE_CURRENT_BINARY_DIR}/bench_table_smoke.json)
  # The same on the smallest jelly only (every h); also fails if BM_Verify finds psys
  # and a baseline disagree.
  add_test(NAME bench_implicit_smoke
           COMMAND psys_bench_implicit --psys_sizes=1000 --psys_triad_mib=8 --benchmark_min_time=0.001
                   --benchmark_format=console)
  # The smallest gas only; also fails if the start-up check (n = 10000) finds the grid,
  # nanoflann and all-pairs forces disagree.
  add_test(NAME bench_grid_smoke COMMAND psys_bench_grid --psys_sizes=1000 --benchmark_min_time=0.001
                                         --benchmark_format=console)
endif()
