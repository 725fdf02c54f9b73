# The part the Python module shares (psys_cli_common: options, scene sources,
# outputs, reports).
include(${CMAKE_CURRENT_SOURCE_DIR}/cli/common.cmake)

# psys run's frame outputs: ParaView files (vtk_output), PNG frames drawn with
# cairo (render, render_layers) and their video (video). A library of their
# own, which the VTK and rendering tests link without the command line.
find_package(PkgConfig REQUIRED)
pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
add_library(psys_frame_outputs STATIC cli/render.cpp cli/render_layers.cpp cli/video.cpp cli/vtk_output.cpp)
psys_target_defaults(psys_frame_outputs)
target_include_directories(psys_frame_outputs PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(psys_frame_outputs PUBLIC psys_cli_common psys::engine ZLIB::ZLIB PkgConfig::CAIRO)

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
)
psys_target_defaults(psys_cli)
psys_unity_build(psys_cli 0)
target_include_directories(psys_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(psys_cli PUBLIC psys_frame_outputs psys_cli_common psys::engine CLI11::CLI11
                                      nlohmann_json::nlohmann_json ZLIB::ZLIB)

add_executable(psys cli/main.cpp)
psys_target_defaults(psys)
psys_unity_build(psys 0)
target_include_directories(psys PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(psys PRIVATE psys_cli)

# The interactive viewer (psys view), optional: see viewer/viewer.cmake.
include(${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer.cmake)
