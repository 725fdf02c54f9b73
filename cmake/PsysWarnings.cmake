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
