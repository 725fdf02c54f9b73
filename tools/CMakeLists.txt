# The part the Python module shares (psys_cli_common: options, scene sources,
# outputs, reports).
include(${CMAKE_CURRENT_SOURCE_DIR}/cli/common.cmake)

# The command line (everything but main() and the viewer): a library, so that
# the command-line fuzzer (tests/fuzz/fuzz_cli.cpp) and its regression replay
# run the same parse and checks as the program.
add_library(psys_cli STATIC
  cli/app.cpp
  cli/cli_options.cpp
  cli/run_command.cpp
  cli/run_plan.cpp
  cli/run_outputs.cpp
  cli/scene_command.cpp
  cli/progress.cpp
  cli/scale_command.cpp
  cli/stability_command.cpp
  cli/accuracy_command.cpp
  cli/render.cpp
  cli/render_layers.cpp
  cli/video.cpp
  cli/vtk_output.cpp
)
psys_target_defaults(psys_cli)
target_include_directories(psys_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(psys_cli PUBLIC psys_cli_common psys::engine CLI11::CLI11 nlohmann_json::nlohmann_json ZLIB::ZLIB)
# Rendered frames (cli/render.cpp) are drawn with cairo.
find_package(PkgConfig REQUIRED)
pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
target_link_libraries(psys_cli PUBLIC PkgConfig::CAIRO)

add_executable(psys cli/main.cpp)
psys_target_defaults(psys)
target_include_directories(psys PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(psys PRIVATE psys_cli)

# The interactive viewer (psys view), optional: see viewer/viewer.cmake.
include(${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer.cmake)
