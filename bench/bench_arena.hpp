// A task arena of a fixed thread count for the benchmarks, optionally pinned
// (the engine's ThreadPinning: arena slot i on the i-th allowed CPU), that does
// not start timing before its threads are really in it: on these VMs a freshly
// created arena often gets its second thread only 50+ ms after the first parallel
// stage, and a "2-thread" measurement would quietly run on one.
#pragma once

#include <oneapi/tbb/info.h>
#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/partitioner.h>
#include <oneapi/tbb/task_arena.h>

#include <atomic>
#include <chrono>
#include <optional>
#include <utility>

#include "thread_pinning.hpp"  // internal engine header (engine/src)

namespace psys::bench {

// Inside an arena: one parallel_for task per arena thread, each spinning until all
// have started one (or `timeout` seconds passed), so that every thread is in the
// arena when it returns. Returns how many threads arrived.
inline int join_all_threads(double timeout = 1.0) {
  const int threads = tbb::this_task_arena::max_concurrency();
  if (threads < 2) return threads;
  // TBB never gives an arena more threads than the machine has: do not wait for them.
  if (tbb::info::default_concurrency() < threads) timeout = 0.0;
  std::atomic<int> arrived{0};
  const auto t0 = std::chrono::steady_clock::now();
  tbb::parallel_for(
      0, threads,
      [&](int) {
        arrived.fetch_add(1);
        while (arrived.load() < threads &&
               std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() < timeout) {
        }
      },
      tbb::simple_partitioner());  // one task per index: a thread cannot take two
  return arrived.load();
}

class Arena {
 public:
  Arena(int threads, bool pin) : arena_(threads) {
    arena_.initialize();  // an observer needs an initialised arena
    if (pin) pinning_.emplace(arena_);
  }
  int threads() const { return arena_.max_concurrency(); }

  // Runs f() in the arena once all its threads have joined (or after the timeout);
  // returns how many had.
  template <class F>
  int run(F&& f) {
    int joined = 0;
    arena_.execute([&] {
      joined = join_all_threads();
      std::forward<F>(f)();
    });
    return joined;
  }

 private:
  tbb::task_arena arena_;
  std::optional<detail::ThreadPinning> pinning_;  // declared after the arena: destroyed before it
};

}  // namespace psys::bench
