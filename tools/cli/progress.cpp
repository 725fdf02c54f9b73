#include "cli/progress.hpp"

#include <sys/ioctl.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace psys::cli {

namespace {

// Whether a line is on the terminal now, for the signal handler (one Progress
// at a time is shown).
volatile std::sig_atomic_t g_shown = 0;
struct sigaction g_old_int {
}, g_old_term{};

void write_all(const char* p, std::size_t n) {
  while (n > 0) {
    const ssize_t w = ::write(STDERR_FILENO, p, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return;  // a terminal that went away: nothing more to show
    p += w;
    n -= std::size_t(w);
  }
}

extern "C" void erase_and_die(int sig) {
  if (g_shown) {
    const ssize_t ignored = ::write(STDERR_FILENO, Progress::kErase, std::strlen(Progress::kErase));
    (void)ignored;
  }
  // SA_RESETHAND has restored the default action; the signal is blocked until
  // the handler returns, and then kills the process.
  std::raise(sig);
}

std::chrono::steady_clock::duration redraw_interval() {
  double seconds = 0.25;
  if (const char* env = std::getenv("PSYS_PROGRESS_INTERVAL")) {
    char* end = nullptr;
    const double v = std::strtod(env, &end);
    if (end != env && *end == '\0' && std::isfinite(v) && v >= 0 && v <= 3600) seconds = v;
  }
  return std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(seconds));
}

std::string eta_text(double seconds) {
  const auto s = static_cast<long long>(std::llround(seconds));
  char buf[48];
  if (s >= 3600)
    std::snprintf(buf, sizeof buf, "%lld:%02lld:%02lld", s / 3600, (s / 60) % 60, s % 60);
  else
    std::snprintf(buf, sizeof buf, "%lld:%02lld", s / 60, s % 60);
  return buf;
}

}  // namespace

Progress::Progress(bool quiet) : active_(!quiet && ::isatty(STDERR_FILENO) == 1), interval_(redraw_interval()) {
  started_ = last_check_ = last_draw_ = Clock::now();
}

Progress::~Progress() {
  clear();
  if (signals_) {
    sigaction(SIGINT, &g_old_int, nullptr);
    sigaction(SIGTERM, &g_old_term, nullptr);
  }
}

void Progress::phase(std::string text) { phase_ = std::move(text); }

void Progress::start(std::int64_t total, std::int64_t done) {
  total_ = total;
  first_ = done;
  count_ = 0;
  stride_ = 1;
  started_ = last_check_ = Clock::now();
}

void Progress::clear() {
  if (!shown_) return;
  write_all(kErase, std::strlen(kErase));
  shown_ = false;
  g_shown = 0;
}

void Progress::clear_on_signals() {
  if (!active_ || signals_) return;
  struct sigaction sa {};
  sa.sa_handler = erase_and_die;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESETHAND;
  sigaction(SIGINT, &sa, &g_old_int);
  sigaction(SIGTERM, &sa, &g_old_term);
  signals_ = true;
}

void Progress::tick(std::int64_t done, double time) {
  const Clock::time_point now = Clock::now();
  // About one clock reading every 10-40 ms, whatever a step costs.
  const Clock::duration since = now - last_check_;
  last_check_ = now;
  if (since < std::chrono::milliseconds(10) && stride_ < (std::int64_t(1) << 24))
    stride_ *= 2;
  else if (since > std::chrono::milliseconds(40) && stride_ > 1)
    stride_ /= 2;
  // The first line only once the work has lasted an interval: short work shows none.
  if (now - (shown_ ? last_draw_ : started_) >= interval_) draw(done, time, now);
}

void Progress::draw(std::int64_t done, double time, Clock::time_point now) {
  last_draw_ = now;
  const double elapsed = std::chrono::duration<double>(now - started_).count();
  const double rate = elapsed > 0 ? double(done - first_) / elapsed : 0.0;
  char buf[160];
  std::string line = phase_.empty() ? "" : phase_ + ": ";
  std::snprintf(buf, sizeof buf, "step %lld/%lld (%d%%), t = %.4g s", static_cast<long long>(done),
                static_cast<long long>(total_), total_ > 0 ? int(100.0 * double(done) / double(total_)) : 100, time);
  line += buf;
  if (rate > 0) {
    std::snprintf(buf, sizeof buf, ", %.3g steps/s", rate);
    line += buf;
    if (done < total_) line += ", ETA " + eta_text(double(total_ - done) / rate);
  }
  // Within the terminal's width: a line that wraps could not be erased with \r.
  winsize ws{};
  if (::ioctl(STDERR_FILENO, TIOCGWINSZ, &ws) == 0 && ws.ws_col > 1 && line.size() >= ws.ws_col) {
    std::size_t n = std::size_t(ws.ws_col) - 1;
    while (n > 0 && (static_cast<unsigned char>(line[n]) & 0xC0) == 0x80) --n;  // not inside a UTF-8 character
    line.resize(n);
  }
  const std::string out = "\r" + line + "\x1b[K";
  // Shown from before the write: a signal during or just after it must erase it.
  shown_ = true;
  g_shown = 1;
  write_all(out.data(), out.size());
}

}  // namespace psys::cli
