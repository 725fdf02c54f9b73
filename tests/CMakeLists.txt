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
)
psys_target_defaults(psys_tests)
target_include_directories(psys_tests PRIVATE ${PROJECT_SOURCE_DIR}/engine/src ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(psys_tests PRIVATE psys::engine GTest::gtest_main)
gtest_discover_tests(psys_tests DISCOVERY_TIMEOUT 60)
