add_executable(psys
  cli/main.cpp
  cli/run_command.cpp
  cli/scene_command.cpp
  cli/scene_source.cpp
  cli/outputs.cpp
  cli/profile_report.cpp
  cli/options.cpp
  cli/scale_command.cpp
)
psys_target_defaults(psys)
target_include_directories(psys PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(psys PRIVATE psys::engine CLI11::CLI11 nlohmann_json::nlohmann_json)
