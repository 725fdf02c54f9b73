// How the engine splits work across threads. The thread count itself is the
// task_arena the calls run in (Simulation owns one); these knobs only decide how
// finely a stage is split and when it is not worth splitting at all.
#pragma once

#include <cstddef>

namespace psys {

struct Execution {
  // Items per task. Large enough that a task is a few microseconds of work.
  std::size_t grain = 4096;
  // Stages with fewer items than this run serially on the calling thread: a
  // two-thread fork-join costs 5-13 us here, and below about 16k particles a force
  // stage is under ~50 us of work.
  std::size_t serial_below = 16384;

  // Splits everything it can: for tests that must exercise the parallel paths on
  // small scenes.
  static Execution always_parallel() { return Execution{16, 0}; }
};

// Reductions are summed over fixed blocks of this many items, and the block sums
// added in block order, so that totals do not depend on the thread count.
inline constexpr std::size_t kReductionBlock = 1024;

}  // namespace psys
