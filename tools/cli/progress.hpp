// The progress line of long work (psys run, scale, stability): one line on
// stderr, redrawn in place at most every 0.25 s, erased when the work ends.
//
//   [PHASE: ]step 1200/5000 (24%), t = 1.2 s, 8.1e3 steps/s, ETA 0:05
//
// Only on a terminal (isatty(2)) and without -q: logs, pipes and CI never see it.
// The per-step cost is an increment and a compare: the clock is read every
// `stride` steps, a stride that adapts so that it is read about every 20 ms
// whatever a step costs (1 us octagon steps or 100 ms large ones).
//
// Whoever prints to stderr while a line may be shown calls clear() first (the
// line is drawn again at the next redraw). With clear_on_signals(), SIGINT and
// SIGTERM erase the line before they kill the process (psys scale and stability,
// which do not catch them; psys run stops its loop and clears itself).
//
// PSYS_PROGRESS_INTERVAL=SECONDS replaces the 0.25 s between redraws (0: at every
// clock reading, for the tests).
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

namespace psys::cli {

class Progress {
 public:
  // Shown only if !quiet and stderr is a terminal.
  explicit Progress(bool quiet);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  bool active() const { return active_; }
  // What is running, shown before the counts ("[3/8] gas n=1000 threads=1 verlet").
  void phase(std::string text);
  // A stretch of work: steps `done`..`total` (done > 0 when resuming); the rate
  // and the ETA count from here.
  void start(std::int64_t total, std::int64_t done = 0);
  // After each step: `done` steps of `total`, at simulated time `time` [s].
  void update(std::int64_t done, double time) {
    if (!active_ || ++count_ < stride_) return;
    count_ = 0;
    tick(done, time);
  }
  // Erases the line if it is shown (before other output on stderr, and at the end).
  void clear();
  // SIGINT / SIGTERM erase the line, then take their default action (kill).
  void clear_on_signals();

  // The escape sequence that erases the line (for the tests: "\r\x1b[K").
  static constexpr const char* kErase = "\r\x1b[K";

 private:
  void tick(std::int64_t done, double time);
  void draw(std::int64_t done, double time, std::chrono::steady_clock::time_point now);

  using Clock = std::chrono::steady_clock;
  bool active_ = false;
  bool shown_ = false;
  bool signals_ = false;
  std::string phase_;
  std::int64_t total_ = 0, first_ = 0;
  std::int64_t count_ = 0, stride_ = 1;
  Clock::duration interval_;
  Clock::time_point started_, last_check_, last_draw_;
};

}  // namespace psys::cli
