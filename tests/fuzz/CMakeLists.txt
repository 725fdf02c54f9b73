# The scene-file fuzzer (PSYS_FUZZ=ON, clang only; tools/fuzz configures build/fuzz).
add_executable(psys_fuzz_scene fuzz_scene.cpp)
psys_target_defaults(psys_fuzz_scene)
target_compile_options(psys_fuzz_scene PRIVATE -fsanitize=fuzzer)
target_link_options(psys_fuzz_scene PRIVATE -fsanitize=fuzzer)
target_link_libraries(psys_fuzz_scene PRIVATE psys::engine)

# The checkpoint decoder's fuzzer: inputs are payloads, framed by the target.
add_executable(psys_fuzz_checkpoint fuzz_checkpoint.cpp)
psys_target_defaults(psys_fuzz_checkpoint)
target_compile_options(psys_fuzz_checkpoint PRIVATE -fsanitize=fuzzer)
target_link_options(psys_fuzz_checkpoint PRIVATE -fsanitize=fuzzer)
target_link_libraries(psys_fuzz_checkpoint PRIVATE psys::engine)

# The command line's fuzzer: argument vectors from the program's option table,
# parsed and checked without being run (fuzz_cli.cpp). It needs the command-line
# library (tools/fuzz configures build/fuzz with PSYS_BUILD_TOOLS=ON).
if(TARGET psys_cli)
  add_executable(psys_fuzz_cli fuzz_cli.cpp ${PROJECT_SOURCE_DIR}/tools/viewer/view_unavailable.cpp)
  psys_target_defaults(psys_fuzz_cli)
  target_compile_options(psys_fuzz_cli PRIVATE -fsanitize=fuzzer)
  target_link_options(psys_fuzz_cli PRIVATE -fsanitize=fuzzer)
  target_link_libraries(psys_fuzz_cli PRIVATE psys_cli)
endif()
