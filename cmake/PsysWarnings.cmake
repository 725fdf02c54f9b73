# Warnings and CPU flags shared by every psys target (applied per target, not globally,
# so that a parent project that add_subdirectory()s psys keeps its own flags).
function(psys_target_defaults target)
  target_compile_features(${target} PUBLIC cxx_std_20)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion)
  # No errno from sqrt and friends (psys never reads errno): lets the compiler
  # vectorise loops that take square roots, such as the repulsion's.
  target_compile_options(${target} PRIVATE -fno-math-errno)
  if(PSYS_NATIVE)
    target_compile_options(${target} PRIVATE -march=native)
  endif()
endfunction()
