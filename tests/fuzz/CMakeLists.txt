# The libFuzzer targets (PSYS_FUZZ=ON, clang only): the asan preset builds them
# beside the suite, in build/asan (tools/fuzz).
#
# The code they reach carries libFuzzer's coverage counters, so that they are
# guided by the parser's, the decoder's and the command line's branches, not only
# by their own few lines: the libraries they link (the engine, the command line)
# and the command-line target's objects. Nothing else is instrumented for
# coverage (the test executables, psys's main() and viewer): in the programs
# linked without libFuzzer (psys, the tests) the counters are updated and read by
# no one (the sanitizer runtime's empty hooks).
foreach(lib psys_engine psys_cli_common psys_cli psys_fuzz_cli_target)
  if(TARGET ${lib})
    target_compile_options(${lib} PRIVATE -fsanitize=fuzzer-no-link)
  endif()
endforeach()

# The scene-file fuzzer.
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
# parsed and checked in a dry run (fuzz_cli.cpp). It needs the command-line
# library (PSYS_BUILD_TOOLS=ON). With the tests, its objects are the replay's
# (psys_fuzz_cli_target, tests/CMakeLists.txt), compiled once.
if(TARGET psys_fuzz_cli_target)
  add_executable(psys_fuzz_cli)
  target_link_libraries(psys_fuzz_cli PRIVATE psys_fuzz_cli_target)
elseif(TARGET psys_cli)
  add_executable(psys_fuzz_cli fuzz_cli.cpp ${PROJECT_SOURCE_DIR}/tools/viewer/view_unavailable.cpp)
  target_compile_options(psys_fuzz_cli PRIVATE -fsanitize=fuzzer-no-link)
  target_link_libraries(psys_fuzz_cli PRIVATE psys_cli)
endif()
if(TARGET psys_fuzz_cli)
  psys_target_defaults(psys_fuzz_cli)
  target_link_options(psys_fuzz_cli PRIVATE -fsanitize=fuzzer)
endif()
