#include "thread_pinning.hpp"

#include <pthread.h>

namespace psys::detail {

namespace {
thread_local cpu_set_t saved_mask;
thread_local bool saved = false;
}  // namespace

ThreadPinning::ThreadPinning(tbb::task_arena& arena) : tbb::task_scheduler_observer(arena) {
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  if (sched_getaffinity(0, sizeof allowed, &allowed) == 0)
    for (int c = 0; c < CPU_SETSIZE; ++c)
      if (CPU_ISSET(c, &allowed)) cpus_.push_back(c);
  observe(true);
}

ThreadPinning::~ThreadPinning() { observe(false); }

void ThreadPinning::on_scheduler_entry(bool) {
  const int slot = tbb::this_task_arena::current_thread_index();
  if (cpus_.empty() || slot < 0) return;
  saved = pthread_getaffinity_np(pthread_self(), sizeof saved_mask, &saved_mask) == 0;
  cpu_set_t one;
  CPU_ZERO(&one);
  CPU_SET(cpus_[std::size_t(slot) % cpus_.size()], &one);
  pthread_setaffinity_np(pthread_self(), sizeof one, &one);  // best effort: unpinned on failure
}

void ThreadPinning::on_scheduler_exit(bool) {
  if (saved) pthread_setaffinity_np(pthread_self(), sizeof saved_mask, &saved_mask);
  saved = false;
}

}  // namespace psys::detail
