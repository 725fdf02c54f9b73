// psys run when things fail: outputs that cannot be written while it runs (the
// file-size limit stands in for a full disk), sizes and traces held to the
// memory limit before they are built, and inputs that cannot be a scene file or
// a checkpoint refused at their first bytes.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "psys/checkpoint.hpp"
#include "psys/presets.hpp"
#include "test_draws.hpp"

namespace fs = std::filesystem;

namespace {

// Peak-memory bounds are for the plain build; a sanitizer's shadow memory and
// allocator multiply a small process's peak (ASan: 80 MB where it is 10 MB).
// In a sanitizer build the psys binary these tests run is instrumented (the
// harness itself is not: tests/CMakeLists.txt).
constexpr long kRssFactor = psys::test::under_sanitizers(4L, 1L);

struct Outcome {
  int code = -1;         // the exit code (-1: killed by a signal)
  std::string err;       // stderr
  long max_rss_kib = 0;  // psys's peak RSS, if measured
};

// Limits of the child process psys runs in.
struct Limits {
  std::optional<rlim_t> file_size;  // RLIMIT_FSIZE in bytes, with SIGXFSZ ignored (writes past it fail with EFBIG)
};

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

class CliFailures : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("psys_fail_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + "_" +
            std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    // A FIFO's writer sees EPIPE when psys stops reading (psys itself runs with the default).
    old_sigpipe_ = std::signal(SIGPIPE, SIG_IGN);
  }
  void TearDown() override {
    std::signal(SIGPIPE, old_sigpipe_);
    fs::remove_all(dir_);
  }

  // psys with `args` in dir_, in a child process under `limits`. Its stderr comes
  // through a pipe (a file would be cut by the file-size limit too), its stdout
  // goes to /dev/null. With `measure`, psys runs under a python3 that reports its
  // peak RSS (a child forked from this process would count this one's pages).
  Outcome psys(const std::vector<std::string>& args, const Limits& limits = {}, bool measure = false) const {
    // Everything the child needs is made before fork: a FIFO's writer thread may be running.
    const std::string rss = (dir_ / "rss.txt").string();
    static const char* const kMeasure =
        "import resource, signal, subprocess, sys\n"
        "signal.signal(signal.SIGPIPE, signal.SIG_DFL)\n"
        "r = subprocess.run(sys.argv[2:], restore_signals=False)\n"
        "open(sys.argv[1], 'w').write(str(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss))\n"
        "sys.exit(r.returncode if r.returncode >= 0 else 128 - r.returncode)\n";
    std::vector<std::string> words;
    if (measure) words = {"python3", "-c", kMeasure, rss};
    words.push_back(PSYS_BINARY);
    words.insert(words.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& w : words) argv.push_back(w.data());
    argv.push_back(nullptr);
    const rlimit rl{limits.file_size.value_or(RLIM_INFINITY), limits.file_size.value_or(RLIM_INFINITY)};
    int pipe_fds[2];
    if (::pipe(pipe_fds) != 0) throw std::runtime_error("pipe failed");
    const pid_t pid = ::fork();
    if (pid == 0) {
      if (::chdir(dir_.c_str()) != 0) ::_exit(127);
      const int null_fd = ::open("/dev/null", O_WRONLY);
      if (null_fd < 0) ::_exit(127);
      ::dup2(null_fd, 1);
      ::dup2(pipe_fds[1], 2);
      ::close(pipe_fds[0]);
      std::signal(SIGPIPE, SIG_DFL);
      if (limits.file_size) {
        std::signal(SIGXFSZ, SIG_IGN);  // inherited by exec: a write past the limit fails instead of killing
        if (::setrlimit(RLIMIT_FSIZE, &rl) != 0) ::_exit(127);
      }
      ::execvp(argv[0], argv.data());
      ::_exit(127);
    }
    ::close(pipe_fds[1]);
    Outcome r;
    char buf[4096];
    for (ssize_t n; (n = ::read(pipe_fds[0], buf, sizeof buf)) != 0;) {
      if (n < 0 && errno == EINTR) continue;
      if (n < 0) break;
      r.err.append(buf, std::size_t(n));
    }
    ::close(pipe_fds[0]);
    int status = 0;
    while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    if (measure) r.max_rss_kib = std::atol(read_file(rss).c_str());
    return r;
  }
  fs::path path(const std::string& name) const { return dir_ / name; }
  std::string write(const std::string& name, const std::string& bytes) const {
    std::ofstream(dir_ / name, std::ios::binary) << bytes;
    return (dir_ / name).string();
  }
  // No temporary (NAME.tmp.PID) left anywhere below dir_.
  void expect_no_temporaries() const {
    for (const auto& e : fs::recursive_directory_iterator(dir_))
      EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << e.path();
  }

  fs::path dir_;
  void (*old_sigpipe_)(int) = SIG_DFL;
};

std::vector<std::string> split_lines(const std::string& text) {
  std::vector<std::string> lines;
  std::stringstream in(text);
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  return lines;
}

// A CSV psys wrote: a header and whole rows, each of `fields` numbers, the last
// ending in a newline. Returns the rows' first fields (the steps, or the ids).
std::vector<long long> whole_rows(const fs::path& p, std::size_t fields) {
  const std::string text = read_file(p);
  EXPECT_FALSE(text.empty()) << p;
  if (text.empty()) return {};
  EXPECT_EQ(text.back(), '\n') << p << " ends inside a row";
  std::vector<long long> first;
  const std::vector<std::string> lines = split_lines(text);
  for (std::size_t k = 1; k < lines.size(); ++k) {
    std::stringstream row(lines[k]);
    std::vector<std::string> cells;
    for (std::string c; std::getline(row, c, ',');) cells.push_back(c);
    EXPECT_EQ(cells.size(), fields) << p << " row " << k << ": " << lines[k];
    for (const std::string& c : cells) {
      char* end = nullptr;
      std::strtod(c.c_str(), &end);
      EXPECT_TRUE(!c.empty() && *end == '\0') << p << " row " << k << ": " << lines[k];
    }
    if (!cells.empty()) first.push_back(std::atoll(cells[0].c_str()));
  }
  return first;
}

nlohmann::json summary_of(const fs::path& dir) { return nlohmann::json::parse(read_file(dir / "summary.json")); }

// Class: a stream that fails while the run goes on (energy.csv, trajectory.csv)
// stops the run cleanly: exit 1 with a message naming the file (not an internal
// error), the failed file cut back to its last whole row, the other stream,
// final.csv and summary.json (with output_error and the checkpoint to resume
// from) written, and the checkpoint resumes to the outputs of a run never
// interrupted.
TEST_F(CliFailures, AStreamThatFailsStopsTheRunAndTheCheckpointResumes) {
  struct Case {
    std::string failing;               // the file that fills up
    std::vector<std::string> options;  // what makes it the largest
    rlim_t limit;
  };
  const std::vector<Case> cases = {
      // Limits past the first checkpoint (step 500): 70 bytes an energy row, 9 of 100 a trajectory step.
      {"energy.csv", {"--energy-every", "1", "--every", "50"}, 100'000},
      {"trajectory.csv", {"--energy-every", "1", "--every", "1"}, 1'500'000},
      {"trajectory.csv", {"--energy-every", "0", "--every", "2"}, 600'000},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.failing + " " + c.options[1] + " " + c.options[3]);
    fs::remove_all(path("o")), fs::remove_all(path("whole"));
    std::vector<std::string> args = {"run", "octagon", "--steps", "20000", "--checkpoint-every", "500", "-q"};
    args.insert(args.end(), c.options.begin(), c.options.end());
    std::vector<std::string> failing = args, whole = args;
    failing.insert(failing.end(), {"--out", "o"});
    whole.insert(whole.end(), {"--out", "whole"});
    const Outcome r = psys(failing, {c.limit});
    EXPECT_EQ(r.code, 1) << r.err;
    EXPECT_NE(r.err.find("an output could not be written: o/" + c.failing + ": write failed: File too large"),
              std::string::npos)
        << r.err;
    EXPECT_EQ(r.err.find("internal error"), std::string::npos) << r.err;

    ASSERT_TRUE(fs::exists(path("o/summary.json"))) << r.err;
    const nlohmann::json s = summary_of(path("o"));
    const long long stopped = s["steps"];
    EXPECT_GT(stopped, 0);
    EXPECT_LT(stopped, 20000);
    ASSERT_TRUE(s.contains("output_error"));
    EXPECT_NE(s["output_error"].get<std::string>().find("o/" + c.failing), std::string::npos) << s["output_error"];
    EXPECT_NE(r.err.find("stopped at step " + std::to_string(stopped) + " of 20000"), std::string::npos) << r.err;

    // Every CSV ends in a whole row; the streams that did not fail, and final.csv,
    // hold the step the run stopped at.
    const std::vector<long long> energy = whole_rows(path("o/energy.csv"), 5);
    const std::vector<long long> trajectory = whole_rows(path("o/trajectory.csv"), 7);
    const std::vector<long long> final_ids = whole_rows(path("o/final.csv"), 5);
    EXPECT_EQ(final_ids.size(), 9u);
    ASSERT_FALSE(energy.empty());
    ASSERT_FALSE(trajectory.empty());
    if (c.failing == "energy.csv") {
      EXPECT_LT(energy.back(), stopped);
      EXPECT_EQ(trajectory.back(), stopped / 50 * 50);
      EXPECT_EQ(trajectory.size() % 9, 0u);
    } else {
      EXPECT_EQ(energy.back(), stopped);  // the closing row of the step it stopped at
      EXPECT_LT(trajectory.back(), stopped);
    }

    // The last checkpoint is where to go on from: the message and summary.json say so.
    ASSERT_TRUE(s.contains("checkpoint"));
    EXPECT_EQ(s["checkpoint"], "o/checkpoint.bin");
    const long long checkpoint_step = stopped / 500 * 500 == stopped ? stopped - 500 : stopped / 500 * 500;
    EXPECT_NE(r.err.find("continue from step " + std::to_string(checkpoint_step) +
                         " with psys run --resume o/checkpoint.bin"),
              std::string::npos)
        << r.err;
    expect_no_temporaries();

    // Resumed with room again, the outputs are those of a run never interrupted.
    const Outcome resumed = psys({"run", "--resume", "o/checkpoint.bin", "-q"});
    ASSERT_EQ(resumed.code, 0) << resumed.err;
    ASSERT_EQ(psys(whole).code, 0);
    for (const char* f : {"energy.csv", "trajectory.csv", "final.csv"})
      EXPECT_EQ(read_file(path("o") / f), read_file(path("whole") / f)) << f;
    EXPECT_FALSE(summary_of(path("o")).contains("output_error"));
  }
}

// The first write can fail too (a header): an output error (exit 1), not bad input.
TEST_F(CliFailures, AFailedFirstWriteIsAnOutputError) {
  const Outcome r = psys({"run", "octagon", "--steps", "100", "--every", "10", "--out", "o"}, {20});
  EXPECT_EQ(r.code, 1) << r.err;
  EXPECT_NE(r.err.find("an output could not be written: o/energy.csv"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("stopped at step 0 of 100"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("internal error"), std::string::npos) << r.err;
  // Cut back to nothing: no partial header.
  EXPECT_EQ(fs::file_size(path("o/energy.csv")), 0u);
  EXPECT_FALSE(fs::exists(path("o/summary.json")));  // too large for 20 bytes as well
  expect_no_temporaries();
}

// The outputs written at the end: each that fails is the run's output error
// (exit 1, named on stderr and, but for itself, in summary.json), is absent (no
// half file, no temporary), and leaves the others written.
TEST_F(CliFailures, AnOutputThatFailsAtTheEndLeavesTheOthers) {
  struct Case {
    std::string failing;  // the file, as psys names it
    std::vector<std::string> args;
    rlim_t limit;
  };
  const std::vector<Case> cases = {
      // summary.json (about 1.5 KB) is the largest of the files here.
      {"o/summary.json", {"run", "octagon", "--steps", "300", "--energy-every", "0", "--out", "o"}, 1024},
      // final.csv of 400 particles (about 30 KB).
      {"o/final.csv", {"run", "jelly", "--n", "400", "--steps", "10", "--energy-every", "0", "--out", "o"}, 8192},
      // The trace of 300 steps (about 600 KB), with --profile in summary.json too.
      {"t.json",
       {"run", "octagon", "--steps", "300", "--energy-every", "0", "--trace", "t.json", "--profile", "--out", "o"},
       100'000},
      // A trace without --out: the error is on stderr.
      {"t.json", {"run", "octagon", "--steps", "300", "--trace", "t.json"}, 100'000},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.failing);
    fs::remove_all(path("o")), fs::remove(path("t.json"));
    const Outcome r = psys(c.args, {c.limit});
    EXPECT_EQ(r.code, 1) << r.err;
    EXPECT_NE(r.err.find("an output could not be written: " + c.failing), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("File too large"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("the run took its"), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("internal error"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(path(c.failing))) << "a half " << c.failing;
    expect_no_temporaries();
    if (c.failing != "o/summary.json" && fs::exists(path("o"))) {
      const nlohmann::json s = summary_of(path("o"));
      ASSERT_TRUE(s.contains("output_error"));
      EXPECT_NE(s["output_error"].get<std::string>().find(c.failing), std::string::npos) << s["output_error"];
      EXPECT_FALSE(s.contains("checkpoint"));  // the run was whole: nothing to resume
    }
    if (c.failing != "o/final.csv" && fs::exists(path("o"))) {
      EXPECT_FALSE(whole_rows(path("o/final.csv"), 5).empty());
    }
  }
}

// psys stability and psys scale: a file that cannot be written is an output
// error (exit 1, named), not an internal error, and leaves no half file.
TEST_F(CliFailures, OtherCommandsReportTheirOutputErrors) {
  const Outcome st =
      psys({"stability", "octagon", "--integrators", "verlet", "--duration", "0.2", "-q", "--out", "st"}, {100});
  EXPECT_EQ(st.code, 1) << st.err;
  EXPECT_NE(st.err.find("an output could not be written: st/stability.csv"), std::string::npos) << st.err;
  EXPECT_EQ(st.err.find("internal error"), std::string::npos) << st.err;
  EXPECT_FALSE(fs::exists(path("st/stability.csv")));

  const Outcome sc = psys({"scale", "gas", "--n", "100,200", "--steps", "2", "--warmup", "0", "--out", "s.csv"}, {100});
  EXPECT_EQ(sc.code, 1) << sc.err;
  EXPECT_NE(sc.err.find("an output could not be written: s.csv"), std::string::npos) << sc.err;
  EXPECT_NE(sc.err.find("stopped after run 1 of 2"), std::string::npos) << sc.err;
  EXPECT_EQ(sc.err.find("internal error"), std::string::npos) << sc.err;
  EXPECT_FALSE(fs::exists(path("s.csv")));

  const Outcome sn = psys({"scene", "jelly", "--n", "2000", "--output", "jelly.json"}, {100});
  EXPECT_EQ(sn.code, 1) << sn.err;
  EXPECT_NE(sn.err.find("--output: "), std::string::npos) << sn.err;
  EXPECT_EQ(sn.err.find("internal error"), std::string::npos) << sn.err;
  EXPECT_FALSE(fs::exists(path("jelly.json")));
  expect_no_temporaries();
}

// Class: a sized preset too large for the memory limit is refused from its size
// before it is built, for every sized preset and with --set; the counts it is
// estimated from are the built preset's own.
TEST_F(CliFailures, SizedPresetsAreRefusedBeforeTheyAreBuilt) {
  for (const char* name : {"jelly", "gas", "bodies"})
    for (psys::Index n : {4, 5, 17, 100, 1000, 2025, 4097}) {
      SCOPED_TRACE(std::string(name) + " " + std::to_string(n));
      const auto size = psys::sized_preset_size(name, n);
      const auto built = psys::make_preset(name, {.n = n});
      ASSERT_TRUE(size && built);
      EXPECT_EQ(size->particles, built->particles.size());
      EXPECT_EQ(size->springs, built->springs.size());
      EXPECT_EQ(size->triangles, built->triangles.size());
    }
  EXPECT_FALSE(psys::sized_preset_size("octagon", 100));

  // Built, these would peak at 0.6 to 2.4 GB; refused, psys stays near its own size.
  const std::vector<std::vector<std::string>> refused = {
      {"run", "jelly", "--n", "5000000", "--max-memory", "0.1"},
      {"run", "jelly", "--n", "5000000", "--max-memory", "0.1", "--integrator", "verlet", "--set", "gravity=-1"},
      {"run", "gas", "--n", "5000000", "--max-memory", "0.1", "--repulsion", "off"},
      {"run", "bodies", "--n", "5000000", "--max-memory", "0.1"},
      {"scale", "jelly", "--n", "1000,5000000", "--max-memory", "0.1"},
  };
  for (const auto& args : refused) {
    SCOPED_TRACE(args[1] + " " + args[2]);
    const Outcome r = psys(args, {}, true);
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_NE(r.err.find("preset " + args[1]), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("refused before building it"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("--max-memory"), std::string::npos) << r.err;
    EXPECT_GT(r.max_rss_kib, 0);
    EXPECT_LT(r.max_rss_kib, kRssFactor * 100 * 1024) << r.err;
  }
  // --set doubles what building it takes (its scene text): a size that fits without fits not with it.
  EXPECT_EQ(
      psys({"run", "jelly", "--n", "160000", "--integrator", "verlet", "--steps", "0", "--max-memory", "0.15"}).code,
      0);
  const Outcome with_set = psys({"run", "jelly", "--n", "160000", "--integrator", "verlet", "--steps", "0",
                                 "--max-memory", "0.15", "--set", "gravity=-1"});
  EXPECT_EQ(with_set.code, 2);
  EXPECT_NE(with_set.err.find("with --set"), std::string::npos) << with_set.err;
  // What passes the least estimate is still checked with its integrator once built.
  const Outcome implicit = psys({"run", "jelly", "--n", "160000", "--steps", "0", "--max-memory", "0.15"});
  EXPECT_EQ(implicit.code, 2);
  EXPECT_NE(implicit.err.find("implicit-euler, more than the 0.15 GiB of --max-memory"), std::string::npos)
      << implicit.err;
}

// --trace holds its events within the memory limit: under --max-memory 0.01 the
// trace grows the run by at most that, is cut short with a warning and
// trace_truncated, and is still a whole trace file.
TEST_F(CliFailures, TheTraceStaysWithinTheMemoryLimit) {
  // 13 intervals a step: 0.01 GiB holds ~12600 steps' and 0.02 GiB ~33200 steps'.
  // The sanitizers' 70000 steps overrun both twice over.
  const std::string steps = psys::test::under_sanitizers<std::string>("70000", "200000");
  const std::vector<std::string> run = {"run", "octagon", "--steps", steps, "-q", "--max-memory", "0.01"};
  const Outcome plain = psys(run, {}, true);
  ASSERT_EQ(plain.code, 0) << plain.err;
  std::vector<std::string> traced = run;
  traced.insert(traced.end(), {"--trace", "t.json"});
  const Outcome r = psys(traced, {}, true);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("the trace kept only the first"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("memory limit"), std::string::npos) << r.err;
  const long limit_kib = long(0.01 * 1024 * 1024);
  EXPECT_GT(plain.max_rss_kib, 0);
  EXPECT_GT(r.max_rss_kib, plain.max_rss_kib);  // the events are there to be measured
  EXPECT_LT(r.max_rss_kib - plain.max_rss_kib, limit_kib) << r.max_rss_kib << " KiB traced, " << plain.max_rss_kib;
  const nlohmann::json trace = nlohmann::json::parse(read_file(path("t.json")));
  EXPECT_EQ(trace["otherData"]["trace_truncated"], true);
  const std::size_t events = trace["traceEvents"].size();
  EXPECT_GT(events, 1000u);
  EXPECT_LT(events, std::size_t(0.01 * double(1 << 30) / 32));
  // A larger limit keeps more.
  traced[6] = "0.02";
  ASSERT_EQ(psys(traced).code, 0);
  EXPECT_GT(nlohmann::json::parse(read_file(path("t.json")))["traceEvents"].size(), events + events / 2);
}

// A writer on a FIFO: opens it (once psys does), writes `head` then `tail`
// repeated until the reader closes it or `max_bytes`, with `pause` between the
// first pieces of `head` (one byte at a time for its first `split` bytes).
class FifoWriter {
 public:
  FifoWriter(const fs::path& fifo, std::string head, std::string tail, std::size_t split = 0,
             std::uint64_t max_bytes = std::uint64_t(1) << 32)
      : fifo_(fifo) {
    if (::mkfifo(fifo.c_str(), 0644) != 0) throw std::runtime_error("mkfifo failed");
    thread_ = std::thread([this, head = std::move(head), tail = std::move(tail), split, max_bytes] {
      // Waits for a reader without blocking in open(), so that the destructor can
      // stop a writer whose reader never came.
      int fd = -1;
      while (fd < 0 && !stop_) {
        fd = ::open(fifo_.c_str(), O_WRONLY | O_NONBLOCK);
        if (fd < 0) std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
      if (fd < 0) return;
      ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);
      auto put = [&](const char* p, std::size_t n) {
        while (n > 0) {
          const ssize_t w = ::write(fd, p, n);
          if (w < 0 && errno == EINTR) continue;
          if (w <= 0) return false;
          written_ += std::uint64_t(w);
          p += w, n -= std::size_t(w);
        }
        return true;
      };
      bool open = true;
      for (std::size_t k = 0; open && k < head.size(); ++k) {
        if (k < split) {
          open = put(&head[k], 1);
          std::this_thread::sleep_for(std::chrono::milliseconds(20));
        } else {
          open = put(head.data() + k, head.size() - k);
          break;
        }
      }
      while (open && !stop_ && !tail.empty() && written_ < max_bytes) open = put(tail.data(), tail.size());
      ::close(fd);
    });
  }
  // After the reader (psys) has exited: a writer it left is stopped by EPIPE, one
  // that never had a reader by stop_.
  ~FifoWriter() {
    stop_ = true;
    thread_.join();
  }
  std::uint64_t written() const { return written_.load(); }

 private:
  fs::path fifo_;
  std::atomic<std::uint64_t> written_{0};
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

std::string random_bytes(std::size_t n, unsigned seed) {
  std::mt19937 gen(seed);
  std::string s(n, '\0');
  for (char& c : s) c = char(gen() & 0xff);
  if (s[0] == '{' || s[0] == 'P' || s[0] == ' ') s[0] = char(0x80);  // not a valid start by chance
  return s;
}

// Class: what cannot be a scene file or a checkpoint is refused after its first
// bytes, naming the file and what was expected, whatever its size and whether or
// not it ends: devices, FIFOs fed without end, files of random bytes, text that
// is not JSON. Refused, psys has read at most a chunk and stays near its own size.
TEST_F(CliFailures, InputsThatCannotBeValidAreRefusedAtTheirFirstBytes) {
  // A checkpoint's header: signature, version, byte-order marker, payload bytes.
  auto header = [](std::uint32_t version, std::uint32_t marker, std::uint64_t payload) {
    std::string h(psys::kCheckpointMagic);
    h.append(reinterpret_cast<const char*>(&version), 4);
    h.append(reinterpret_cast<const char*>(&marker), 4);
    h.append(reinterpret_cast<const char*>(&payload), 8);
    return h;
  };
  const std::uint32_t version = psys::kCheckpointFormatVersion;
  const std::string random_file = write("random.bin", random_bytes(8 << 20, 1));
  const std::string text_file = write("notes.txt", "These are notes, not JSON: {\"x\": 1}\n");
  const std::string json_array = write("array.json", "[{\"version\": 1}]");
  struct Case {
    std::vector<std::string> args;
    std::vector<std::string> expected;
  };
  const std::string scene_msg = "not a scene file: a scene file is a JSON object, starting with '{'";
  const std::string ckpt_msg = "not a psys checkpoint: it does not start with PSYSCKPT";
  const std::vector<Case> cases = {
      {{"run", "/dev/urandom", "--steps", "1"}, {"/dev/urandom", scene_msg}},
      {{"run", "/dev/zero", "--steps", "1"}, {"/dev/zero", scene_msg, "\"\\x00\""}},
      {{"run", random_file, "--steps", "1"}, {"random.bin", scene_msg}},
      {{"run", text_file, "--steps", "1"}, {"notes.txt", scene_msg, "starts with \"T\""}},
      {{"run", json_array, "--steps", "1"}, {"array.json", scene_msg, "starts with \"[\""}},
      {{"stability", "/dev/urandom"}, {"/dev/urandom", scene_msg}},
      {{"run", "--resume", "/dev/urandom"}, {"/dev/urandom", ckpt_msg}},
      {{"run", "--resume", "/dev/zero"}, {"/dev/zero", ckpt_msg, "\"\\x00\\x00"}},
      {{"run", "--resume", random_file}, {"random.bin", ckpt_msg}},
      {{"run", "--resume", text_file}, {"notes.txt", ckpt_msg, "\"These ar\""}},
      // The signature, but another format version or byte order: refused at the header's end.
      {{"run", "--resume", write("v9.bin", header(9, 0x01020304, 100) + random_bytes(1 << 20, 2))},
       {"v9.bin", "format version 9"}},
      {{"run", "--resume", write("swapped.bin", header(version, 0x04030201, 100) + random_bytes(1 << 20, 2))},
       {"swapped.bin", "other byte order"}},
  };
  for (const Case& c : cases) {
    std::string args;
    for (const std::string& a : c.args) args += a + " ";
    SCOPED_TRACE(args);
    const Outcome r = psys(c.args, {}, true);
    EXPECT_EQ(r.code, 2) << r.err;
    for (const std::string& e : c.expected) EXPECT_NE(r.err.find(e), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("without ending"), std::string::npos) << r.err;
    EXPECT_GT(r.max_rss_kib, 0);
    EXPECT_LT(r.max_rss_kib, kRssFactor * 64 * 1024) << r.err;
  }

  // FIFOs fed garbage without end: psys stops reading after its first chunk.
  struct FifoCase {
    bool checkpoint;
    std::string head, tail, expected;
  };
  const std::vector<FifoCase> fifos = {
      {false, "", random_bytes(1 << 16, 3), scene_msg},
      {false, "\xEF\xBB\xBF  \n\t", "garbage ", "this one starts with \"g\""},
      // A '{' and then what no JSON document has (as /dev/urandom gives 1 time in 256).
      {false, "{", random_bytes(1 << 16, 5), "is not JSON at byte 1"},
      {false, " {\"version\": 1, \"particles\"", ": [x", "is not JSON at byte 30 (\"x\")"},
      {false, "{\"a\": 1", " 2 3 4 ", "is not JSON at byte 8 (\"2\")"},
      {true, "", random_bytes(1 << 16, 4), ckpt_msg},
      {true, "PSYSC", "garbage ", ckpt_msg},
      // A header that announces more than the limit.
      {true, header(version, 0x01020304, std::uint64_t(1) << 50), std::string(4096, '\0'),
       "(its header says) needs about 3 times that"},
  };
  int k = 0;
  for (const FifoCase& f : fifos) {
    SCOPED_TRACE(f.expected);
    const fs::path fifo = path("fifo" + std::to_string(k++));
    std::uint64_t written = 0;
    Outcome r;
    {
      FifoWriter writer(fifo, f.head, f.tail, f.head.size());
      r = f.checkpoint ? psys({"run", "--resume", fifo.string()}) : psys({"run", fifo.string(), "--steps", "1"});
      written = writer.written();
    }
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_NE(r.err.find(fifo.string()), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(f.expected), std::string::npos) << r.err;
    EXPECT_LT(written, std::uint64_t(8) << 20) << "psys read on after refusing";
  }
  EXPECT_FALSE(fs::exists(path("o")));
}

// What can be a scene file or a checkpoint is read on: a scene with a
// byte-order mark and blanks before its '{' (also when the pipe brings them a
// byte at a time), a checkpoint through a pipe in small pieces; a valid start
// that does not end is still read only to the limit.
TEST_F(CliFailures, ValidStartsAreReadOn) {
  ASSERT_EQ(psys({"scene", "octagon", "-o", "octagon.json"}).code, 0);
  const std::string scene = read_file(path("octagon.json"));
  for (const std::string& prefix :
       {std::string("\xEF\xBB\xBF"), std::string(" \n\t\r "), std::string("\xEF\xBB\xBF\n  ")}) {
    const std::string file = write("prefixed.json", prefix + scene);
    const Outcome r = psys({"run", file, "--steps", "20", "-q", "--out", "p"});
    EXPECT_EQ(r.code, 0) << r.err;
    // Through a FIFO, the prefix a byte at a time.
    fs::remove(path("fifo"));
    {
      FifoWriter writer(path("fifo"), prefix + scene, "", prefix.size() + 1, 0);
      const Outcome piped = psys({"run", path("fifo").string(), "--steps", "20", "-q", "--out", "q"});
      EXPECT_EQ(piped.code, 0) << piped.err;
    }
    EXPECT_EQ(read_file(path("p/final.csv")), read_file(path("q/final.csv")));
  }
  // A blank before the byte-order mark is not what the parser takes: refused, at once.
  const Outcome late_bom = psys({"run", write("late.json", " \xEF\xBB\xBF" + scene), "--steps", "1"});
  EXPECT_EQ(late_bom.code, 2);
  EXPECT_NE(late_bom.err.find("not a scene file"), std::string::npos) << late_bom.err;

  ASSERT_EQ(psys({"run", "octagon", "--steps", "40", "--checkpoint-every", "20", "-q", "--out", "c"}).code, 0);
  const std::string checkpoint = read_file(path("c/checkpoint.bin"));
  {
    FifoWriter writer(path("ckfifo"), checkpoint, "", psys::kCheckpointHeaderBytes + 2, 0);
    const Outcome r = psys({"run", "--resume", path("ckfifo").string(), "-q", "--out", "d"});
    EXPECT_EQ(r.code, 0) << r.err;
  }
  EXPECT_EQ(read_file(path("c/final.csv")), read_file(path("d/final.csv")));
  // A whole checkpoint that a pipe goes on after: refused once it passes the length its header says.
  {
    FifoWriter writer(path("trailing"), checkpoint, std::string(4096, 'x'));
    const Outcome r = psys({"run", "--resume", path("trailing").string(), "-q", "--out", "e"});
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_NE(r.err.find("trailing data"), std::string::npos) << r.err;
    EXPECT_LT(writer.written(), checkpoint.size() + (std::uint64_t(8) << 20));
  }
  // A scene's '{' followed by blanks without end: read to the limit, no further.
  {
    FifoWriter writer(path("endless"), "{", std::string(1 << 16, ' '));
    const Outcome r = psys({"run", path("endless").string(), "--steps", "1", "--max-memory", "0.01"});
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_NE(r.err.find("without ending"), std::string::npos) << r.err;
    EXPECT_LT(writer.written(), std::uint64_t(16) << 20);
  }
}

}  // namespace
