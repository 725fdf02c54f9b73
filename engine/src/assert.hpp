// PSYS_ASSERT(condition, what): a stage's precondition, checked in builds without
// NDEBUG (Debug, and the sanitizer and fuzz builds, which compile with -O1 -g) and
// compiled out of Release. A failure prints the condition, `what` and where, and
// aborts: it is a bug in psys or in a caller of the engine, never bad input (input
// is refused with a SceneError before it reaches a stage).
#pragma once

#include <cstdio>
#include <cstdlib>

namespace psys::detail {
[[noreturn]] inline void assert_failed(const char* condition, const char* what, const char* file, int line) {
  std::fprintf(stderr, "psys: internal check failed at %s:%d: %s (%s)\n", file, line, what, condition);
  std::abort();
}
}  // namespace psys::detail

#ifdef NDEBUG
#define PSYS_ASSERT(condition, what) ((void)0)
#else
#define PSYS_ASSERT(condition, what) \
  ((condition) ? (void)0 : ::psys::detail::assert_failed(#condition, what, __FILE__, __LINE__))
#endif
