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
  test_grid.cpp
  test_profile.cpp
)
psys_target_defaults(psys_tests)
target_include_directories(psys_tests PRIVATE ${PROJECT_SOURCE_DIR}/engine/src ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(psys_tests PRIVATE psys::engine GTest::gtest_main)
gtest_discover_tests(psys_tests DISCOVERY_TIMEOUT 60)

# Command-line tests: run the psys program as a user would.
if(TARGET psys)
  add_executable(psys_cli_tests test_cli.cpp)
  psys_target_defaults(psys_cli_tests)
  target_compile_definitions(psys_cli_tests PRIVATE PSYS_BINARY="$<TARGET_FILE:psys>"
                                                    PSYS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  target_link_libraries(psys_cli_tests PRIVATE GTest::gtest_main nlohmann_json::nlohmann_json)
  add_dependencies(psys_cli_tests psys)
  gtest_discover_tests(psys_cli_tests DISCOVERY_TIMEOUT 60)
endif()

# psys is usable from other CMake projects both ways, with the same psys::engine target.
foreach(mode find_package subdirectory)
  add_test(NAME cmake_consumer_${mode}
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cmake_consumer/check.sh ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR} ${mode})
  set_tests_properties(cmake_consumer_${mode} PROPERTIES PASS_REGULAR_EXPRESSION "consumer ok" TIMEOUT 600)
endforeach()
