# Warnings and CPU flags shared by every psys target (applied per target, not globally,
# so that a parent project that add_subdirectory()s psys keeps its own flags).
function(psys_target_defaults target)
  target_compile_features(${target} PUBLIC cxx_std_20)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
  # No errno from sqrt and friends (psys never reads errno): lets the compiler
  # vectorise loops that take square roots, such as the repulsion's. No fused
  # multiply-adds behind our back: a build with -march=native computes the same
  # numbers as the portable one, and scalar and SIMD paths agree bit for bit.
  target_compile_options(${target} PRIVATE -fno-math-errno -ffp-contract=off)
  if(PSYS_NATIVE)
    target_compile_options(${target} PRIVATE -march=native)
  endif()
  # Sanitizer builds (presets asan, tsan): every psys target instrumented, and any
  # report fatal, so that a test that triggers one fails.
  if(PSYS_SANITIZE)
    target_compile_options(${target} PRIVATE -fsanitize=${PSYS_SANITIZE} -fno-omit-frame-pointer
                                             -fno-sanitize-recover=all)
    target_link_options(${target} PRIVATE -fsanitize=${PSYS_SANITIZE})
  endif()
  # Fuzzing builds: the engine too carries libFuzzer's coverage counters, so that
  # the fuzzers are guided by the parser's and decoder's branches, not only by
  # their own few lines.
  if(PSYS_FUZZ)
    target_compile_options(${target} PRIVATE -fsanitize=fuzzer-no-link)
  endif()
endfunction()

# Unity builds (PSYS_UNITY_BUILD, on by default): a target's sources compiled
# `batch` at a time (0: all) as one unit. The command line's, the tests' and the
# Python module's files each include the same heavy headers (CLI11, which
# compiles its validators and its app anew in every file that includes it,
# GoogleTest, pybind11, nlohmann_json), which a unit then compiles once. The
# engine's sources stay units of their own: the code the benchmarks measure is
# compiled the same way in every configuration. Off, every file is its own unit
# (quicker to rebuild after editing one file).
function(psys_unity_build target batch)
  if(PSYS_UNITY_BUILD)
    set_target_properties(${target} PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE ${batch})
  endif()
endfunction()
