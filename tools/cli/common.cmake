# The command line's option checks, scene sources, outputs and reports that the
# Python module shares with it (psys.run gives the same messages and writes the
# same summary as `psys run`; psys.scale and psys.stability plan and run their
# studies as `psys scale` and `psys stability` do): a library of their own,
# linked by psys_cli (tools/CMakeLists.txt) and by the module
# (python/CMakeLists.txt), so that each file is compiled once. Included by
# whichever of the two comes first. No CLI11: what registers options on the
# program's app is psys_cli's (cli/cli_options).
add_library(psys_cli_common STATIC
  ${PROJECT_SOURCE_DIR}/tools/cli/options.cpp
  ${PROJECT_SOURCE_DIR}/tools/cli/scene_source.cpp
  ${PROJECT_SOURCE_DIR}/tools/cli/outputs.cpp
  ${PROJECT_SOURCE_DIR}/tools/cli/profile_report.cpp
  ${PROJECT_SOURCE_DIR}/tools/cli/run_request.cpp
  ${PROJECT_SOURCE_DIR}/tools/cli/run_loop.cpp
  ${PROJECT_SOURCE_DIR}/tools/cli/run_summary.cpp
  ${PROJECT_SOURCE_DIR}/tools/cli/scale_plan.cpp
  ${PROJECT_SOURCE_DIR}/tools/cli/stability_plan.cpp
  ${PROJECT_SOURCE_DIR}/tools/cli/accuracy_runs.cpp
)
psys_target_defaults(psys_cli_common)
psys_unity_build(psys_cli_common 0)
target_include_directories(psys_cli_common PUBLIC ${PROJECT_SOURCE_DIR}/tools)
target_link_libraries(psys_cli_common PUBLIC psys::engine nlohmann_json::nlohmann_json ZLIB::ZLIB)
