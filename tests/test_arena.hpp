// Task arenas for tests that compare thread counts: a fresh arena's worker may
// join only after the work it was made for is over (seen on these VMs), and a
// "2-thread" comparison would then quietly run on one thread.
#pragma once

#include <oneapi/tbb/info.h>
#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/partitioner.h>
#include <oneapi/tbb/task_arena.h>

#include <atomic>
#include <chrono>

namespace psys::test_support {

// Returns once every thread of the current arena is running (or after timeout
// seconds): a fresh arena's workers may otherwise join only after the work it was
// made for is over, and a "2-thread" test would run on one thread.
inline bool all_threads_running(double timeout = 0.25) {
  const int threads = tbb::this_task_arena::max_concurrency();
  if (threads < 2 || tbb::info::default_concurrency() < threads) return false;
  std::atomic<int> arrived{0};
  std::atomic<bool> all{false};
  const auto t0 = std::chrono::steady_clock::now();
  tbb::parallel_for(
      0, threads,
      [&](int) {
        ++arrived;
        while (arrived.load() < threads &&
               std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < timeout) {
        }
        if (arrived.load() >= threads) all = true;
      },
      tbb::simple_partitioner());
  return all;
}

// Every thread of the current arena spins for `seconds`: the workers stay awake and
// take part in the next parallel stage at once, as between the stages of a step.
inline void keep_threads_busy(double seconds) {
  const auto t0 = std::chrono::steady_clock::now();
  tbb::parallel_for(
      0, tbb::this_task_arena::max_concurrency(),
      [&](int) {
        while (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < seconds) {
        }
      },
      tbb::simple_partitioner());
}

template <class Fn>
void in_arena(int threads, Fn&& fn) {
  tbb::task_arena arena(threads);
  arena.execute([&] {
    all_threads_running();
    fn();
  });
}

}  // namespace psys::test_support
