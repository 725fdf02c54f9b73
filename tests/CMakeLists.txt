find_package(GTest REQUIRED)
include(GoogleTest)

# Engine tests: the public API plus internal kernels (engine/src).
add_executable(psys_tests
  test_kernels_fd.cpp
  test_forces_fd.cpp
  test_integrators.cpp
  test_determinism.cpp
  test_scene_json.cpp
  test_presets.cpp
  test_implicit.cpp
  test_newton.cpp
  test_amg.cpp
  test_grid.cpp
  test_neighbour_list.cpp
  test_profile.cpp
  test_stability.cpp
  test_accuracy.cpp
  test_checkpoint.cpp
  test_bend.cpp
  test_scene_fields.cpp
)
psys_target_defaults(psys_tests)
psys_unity_build(psys_tests 6)
target_include_directories(psys_tests PRIVATE ${PROJECT_SOURCE_DIR}/engine/src ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(psys_tests PRIVATE PSYS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# A step allocates nothing (replaced global operator new and malloc: its own
# binary, and not under sanitizers, which replace malloc themselves).
if(NOT PSYS_SANITIZE)
  add_executable(psys_alloc_tests test_allocations.cpp)
  psys_target_defaults(psys_alloc_tests)
  target_link_libraries(psys_alloc_tests PRIVATE psys::engine GTest::gtest_main)
  gtest_discover_tests(psys_alloc_tests DISCOVERY_TIMEOUT 60)
endif()

# Sanitizer builds run 10-50x slower: the largest runs (20000-particle presets for
# 1 s, the 65536-particle multigrid size) are left to the release suite there.
if(PSYS_SANITIZE)
  target_compile_definitions(psys_tests PRIVATE PSYS_SANITIZED=1)
endif()
# nlohmann_json: test_scene_fields edits scene files as documents.
target_link_libraries(psys_tests PRIVATE psys::engine GTest::gtest_main nlohmann_json::nlohmann_json)
gtest_discover_tests(psys_tests DISCOVERY_TIMEOUT 60)

# The VTK writer and the frame renderer are the command line's (psys_frame_outputs,
# linked: its objects are not compiled twice); without the tools they are compiled in.
find_package(PkgConfig REQUIRED)
pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
if(TARGET psys_frame_outputs)
  set(psys_vtk_sources "")
  set(psys_render_sources "")
  set(psys_frame_objects psys_frame_outputs)
else()
  set(psys_vtk_sources ${PROJECT_SOURCE_DIR}/tools/cli/vtk_output.cpp)
  set(psys_render_sources ${PROJECT_SOURCE_DIR}/tools/cli/render.cpp ${PROJECT_SOURCE_DIR}/tools/cli/render_layers.cpp
                          ${PROJECT_SOURCE_DIR}/tools/cli/video.cpp)
  set(psys_frame_objects "")
endif()

# VTK export; tests/check_vtk.py (python3's xml.etree) parses and decodes what it writes.
add_executable(psys_vtk_tests test_vtk.cpp ${psys_vtk_sources})
psys_target_defaults(psys_vtk_tests)
target_include_directories(psys_vtk_tests PRIVATE ${PROJECT_SOURCE_DIR}/tools)
target_compile_definitions(psys_vtk_tests PRIVATE PSYS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(psys_vtk_tests PRIVATE ${psys_frame_objects} psys::engine GTest::gtest_main
                                             nlohmann_json::nlohmann_json)
gtest_discover_tests(psys_vtk_tests DISCOVERY_TIMEOUT 60)

# Rendering: the frame renderer and the video assembly; the tests read the PNGs
# back with cairo and check pixel colours.
add_executable(psys_render_tests test_render.cpp ${psys_render_sources})
psys_target_defaults(psys_render_tests)
target_include_directories(psys_render_tests PRIVATE ${PROJECT_SOURCE_DIR}/tools)
target_link_libraries(psys_render_tests PRIVATE ${psys_frame_objects} psys::engine PkgConfig::CAIRO GTest::gtest_main)
gtest_discover_tests(psys_render_tests DISCOVERY_TIMEOUT 60)

# Command-line tests: run the psys program as a user would.
if(TARGET psys)
  add_executable(psys_cli_tests test_cli.cpp test_cli_failures.cpp)
  psys_target_defaults(psys_cli_tests)
  psys_unity_build(psys_cli_tests 0)
  target_compile_definitions(psys_cli_tests PRIVATE PSYS_BINARY="$<TARGET_FILE:psys>"
                                                    PSYS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  # The engine too: tests forge checkpoints past their checksum (decode, edit,
  # encode); util: openpty, for the progress line's pseudo-terminal tests.
  target_link_libraries(psys_cli_tests PRIVATE psys::engine GTest::gtest_main nlohmann_json::nlohmann_json util)
  add_dependencies(psys_cli_tests psys)
  # In a sanitizer build, what these tests check is the psys binary they run
  # (instrumented like every program); their own harness (pipes, pseudo-terminals,
  # file comparisons) is compiled without the sanitizers, which spares the build
  # its two largest files (the engine it links stays instrumented).
  if(PSYS_SANITIZE)
    set_source_files_properties(test_cli.cpp test_cli_failures.cpp TARGET_DIRECTORY psys_cli_tests
                                PROPERTIES COMPILE_OPTIONS "-fno-sanitize=all")
    target_compile_definitions(psys_cli_tests PRIVATE PSYS_SANITIZED=1)
  endif()
  gtest_discover_tests(psys_cli_tests DISCOVERY_TIMEOUT 60)
endif()

# The command-line fuzzer's seeds and saved crashes (tests/fuzz/corpus_cli,
# tests/fuzz/regressions_cli), replayed without libFuzzer: each must give a
# documented exit code (tests/fuzz/fuzz_cli.cpp aborts otherwise).
if(TARGET psys_cli)
  add_executable(psys_cli_fuzz_replay fuzz/fuzz_cli.cpp fuzz/replay_main.cpp
                                      ${PROJECT_SOURCE_DIR}/tools/viewer/view_unavailable.cpp)
  psys_target_defaults(psys_cli_fuzz_replay)
  psys_unity_build(psys_cli_fuzz_replay 0)
  # replay_main.cpp declares the seed writer weak, for the targets that have none:
  # a unit of its own, where the definition is not seen.
  set_source_files_properties(fuzz/replay_main.cpp PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
  target_link_libraries(psys_cli_fuzz_replay PRIVATE psys_cli)
  add_test(NAME CliFuzzRegressions COMMAND psys_cli_fuzz_replay ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus_cli
                                                               ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/regressions_cli)
  set_tests_properties(CliFuzzRegressions PROPERTIES PASS_REGULAR_EXPRESSION "replayed [1-9][0-9]* inputs" TIMEOUT 300)
endif()

# psys is usable from other CMake projects both ways, with the same psys::engine target.
foreach(mode find_package subdirectory)
  add_test(NAME cmake_consumer_${mode}
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cmake_consumer/check.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR} ${mode})
  set_tests_properties(cmake_consumer_${mode} PROPERTIES PASS_REGULAR_EXPRESSION "consumer ok" TIMEOUT 600)
endforeach()

# The viewer (psys view) under Xvfb, driven by xdotool; skips where either is
# missing or psys was built without the viewer. Each test spawns its own X server.
if(TARGET psys)
  add_executable(psys_viewer_tests test_viewer.cpp)
  psys_target_defaults(psys_viewer_tests)
  target_compile_definitions(psys_viewer_tests PRIVATE PSYS_BINARY="$<TARGET_FILE:psys>")
  target_link_libraries(psys_viewer_tests PRIVATE PkgConfig::CAIRO GTest::gtest_main nlohmann_json::nlohmann_json)
  add_dependencies(psys_viewer_tests psys)
  # Serial: X servers, a software renderer and a paced simulation want the CPUs to themselves.
  gtest_discover_tests(psys_viewer_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 180 RUN_SERIAL TRUE)
endif()

# The documentation: every relative link in README.md, docs/ and
# bench/results/README.md resolves (files and headings), and nothing points
# outside the repository.
add_test(NAME Docs.LinksResolve COMMAND python3 ${PROJECT_SOURCE_DIR}/tools/check_docs_links.py ${PROJECT_SOURCE_DIR})

# The Python module (python/): pytest, one ctest test per file, importing the
# build tree's package (PYTHONPATH) and, for the comparisons with the command
# line, running this build's psys. Only where the module is built (never in the
# sanitizer builds). pytest exits 5 when it collects no tests: any exit but 0
# fails the test, so a file whose tests all vanished does not pass silently.
if(PSYS_PYTHON_MODULE_BUILT)
  file(GLOB psys_python_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/test_*.py)
  foreach(file ${psys_python_tests})
    get_filename_component(name ${file} NAME_WE)
    add_test(NAME python_${name}
             COMMAND ${PSYS_PYTHON_EXECUTABLE} -m pytest -q -p no:cacheprovider -rs ${file})
    set(env "PYTHONPATH=${PSYS_PYTHON_PATH}" "PYTHONDONTWRITEBYTECODE=1")
    if(TARGET psys)
      list(APPEND env "PSYS_BINARY=$<TARGET_FILE:psys>")
    endif()
    set_tests_properties(python_${name} PROPERTIES ENVIRONMENT "${env}" TIMEOUT 300
                                                    FAIL_REGULAR_EXPRESSION "no tests ran")
  endforeach()
  if(PSYS_INSTALL)
    add_test(NAME python_install
             COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/python/check_install.sh ${PROJECT_BINARY_DIR} ${PSYS_PYTHON_EXECUTABLE}
                     ${PSYS_PYTHON_INSTALL_DIR})
    set_tests_properties(python_install PROPERTIES PASS_REGULAR_EXPRESSION "installed psys ok" TIMEOUT 120)
  endif()
endif()
