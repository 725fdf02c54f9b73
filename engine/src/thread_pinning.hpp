// Pins the threads of a task arena to CPUs: slot i runs on the i-th CPU the process
// may use. On these VMs oneTBB's worker has been seen sharing one vCPU with the
// main thread while another process was busy (2 threads then ran 1.8x slower than
// 1); pinned, they keep their own CPUs. A thread's previous affinity is restored
// when it leaves the arena, so the calling thread is not left pinned.
#pragma once

#include <oneapi/tbb/task_arena.h>
#include <oneapi/tbb/task_scheduler_observer.h>
#include <sched.h>

#include <vector>

namespace psys::detail {

class ThreadPinning final : public tbb::task_scheduler_observer {
 public:
  explicit ThreadPinning(tbb::task_arena& arena);
  ~ThreadPinning() override;
  void on_scheduler_entry(bool worker) override;
  void on_scheduler_exit(bool worker) override;

 private:
  std::vector<int> cpus_;  // the CPUs the process may run on, in order
};

}  // namespace psys::detail
