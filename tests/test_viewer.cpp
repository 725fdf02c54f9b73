// psys view driven as a user would, under Xvfb (Mesa's software renderer): real X
// input events from xdotool (XTEST), so that GLFW's callbacks run. A particle at
// rest at the origin is dragged with the mouse towards a point and let go; it must
// end there, and a run without the drag must leave it where it was. Key presses
// must change the settings the viewer reports, and the screenshot must show the
// particle where final.csv says it is (pixel checks, no golden image).
//
// Skips where Xvfb or xdotool is not installed, or psys was built without the viewer.
#include <cairo.h>
#include <fcntl.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

namespace fs = std::filesystem;

namespace {

std::optional<fs::path> on_path(const std::string& name) {
  const char* env = std::getenv("PATH");
  std::stringstream dirs(env ? env : "/usr/local/bin:/usr/bin:/bin");
  for (std::string dir; std::getline(dirs, dir, ':');) {
    const fs::path p = fs::path(dir.empty() ? "." : dir) / name;
    if (::access(p.c_str(), X_OK) == 0) return p;
  }
  return std::nullopt;
}

std::string read_file(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// A child process, killed (SIGTERM, then SIGKILL) if still running at destruction,
// and (SIGTERM) if the test process dies first: a crash or ctest's timeout must not
// leave an X server behind.
class Child {
 public:
  // argv[0] is a path; stdout and stderr go to the given files; `fd3` (if >= 0)
  // becomes the child's descriptor 3.
  Child(const std::vector<std::string>& argv, const fs::path& out, const fs::path& err, int fd3 = -1,
        const std::vector<std::string>& extra_env = {}) {
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    // The environment, with NAME=VALUE of `extra_env` replacing NAME.
    std::vector<std::string> env_strings;
    for (char** e = environ; *e; ++e) {
      const std::string entry(*e);
      bool replaced = false;
      for (const auto& x : extra_env)
        replaced = replaced || entry.substr(0, entry.find('=') + 1) == x.substr(0, x.find('=') + 1);
      if (!replaced) env_strings.push_back(entry);
    }
    for (const auto& e : extra_env) env_strings.push_back(e);
    std::vector<char*> env;
    for (auto& e : env_strings) env.push_back(e.data());
    env.push_back(nullptr);
    // After fork only async-signal-safe calls: everything else is made above.
    const pid_t parent = ::getpid();
    pid_ = ::fork();
    if (pid_ == 0) {
      if (::prctl(PR_SET_PDEATHSIG, SIGTERM) != 0 || ::getppid() != parent) ::_exit(127);      // already orphaned
      if (fd3 >= 0 && (fd3 == 3 ? ::fcntl(3, F_SETFD, 0) : ::dup2(fd3, 3)) < 0) ::_exit(127);  // dup2 drops CLOEXEC
      const std::pair<const char*, int> files[] = {{"/dev/null", O_RDONLY},
                                                   {out.c_str(), O_WRONLY | O_CREAT | O_TRUNC},
                                                   {err.c_str(), O_WRONLY | O_CREAT | O_TRUNC}};
      for (int k = 0; k < 3; ++k) {
        const int fd = ::open(files[k].first, files[k].second, 0644);
        if (fd < 0 || (fd != k && ::dup2(fd, k) < 0)) ::_exit(127);
        if (fd != k) ::close(fd);
      }
      ::execve(args[0], args.data(), env.data());
      ::_exit(127);
    }
  }
  ~Child() {
    if (pid_ <= 0 || status_) return;
    ::kill(pid_, SIGTERM);
    if (!wait_for(std::chrono::seconds(3))) {
      ::kill(pid_, SIGKILL);
      wait_for(std::chrono::seconds(3));
    }
  }
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;
  bool started() const { return pid_ > 0; }
  bool running() {
    if (status_ || pid_ <= 0) return false;
    int st = 0;
    if (::waitpid(pid_, &st, WNOHANG) == pid_) status_ = st;
    return !status_;
  }
  // Waits for the exit; true if it came within `limit`.
  bool wait_for(std::chrono::milliseconds limit) {
    const auto end = std::chrono::steady_clock::now() + limit;
    while (running()) {
      if (std::chrono::steady_clock::now() > end) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return true;
  }
  int exit_code() const { return status_ && WIFEXITED(*status_) ? WEXITSTATUS(*status_) : -1; }

 private:
  pid_t pid_ = -1;
  std::optional<int> status_;
};

// An X server of its own, on the display it picks (-displayfd).
class Xvfb {
 public:
  Xvfb(const fs::path& xvfb, const fs::path& dir) {
    int fds[2];
    if (::pipe2(fds, O_CLOEXEC) != 0) return;  // only the copy made descriptor 3 reaches Xvfb
    server_.emplace(std::vector<std::string>{xvfb.string(), "-displayfd", "3", "-screen", "0", "1280x800x24",
                                             "-nolisten", "tcp", "-noreset"},
                    dir / "xvfb.out", dir / "xvfb.err", fds[1]);
    ::close(fds[1]);
    std::string number;
    pollfd p{fds[0], POLLIN, 0};
    while (::poll(&p, 1, 15000) > 0) {
      char c = 0;
      if (::read(fds[0], &c, 1) != 1 || c == '\n') break;
      number += c;
    }
    ::close(fds[0]);
    if (!number.empty()) display_ = ":" + number;
  }
  const std::string& display() const { return display_; }

 private:
  std::optional<Child> server_;
  std::string display_;
};

// A PNG read back through cairo (RGB24 / ARGB32: 0xAARRGGBB words).
class Image {
 public:
  explicit Image(const fs::path& png) : s_(cairo_image_surface_create_from_png(png.c_str())) {}
  ~Image() { cairo_surface_destroy(s_); }
  Image(const Image&) = delete;
  Image& operator=(const Image&) = delete;
  bool ok() const { return cairo_surface_status(s_) == CAIRO_STATUS_SUCCESS; }
  int width() const { return cairo_image_surface_get_width(s_); }
  int height() const { return cairo_image_surface_get_height(s_); }
  std::array<int, 3> rgb(int x, int y) const {
    const auto* row = cairo_image_surface_get_data(s_) + std::ptrdiff_t(y) * cairo_image_surface_get_stride(s_);
    const std::uint32_t v = reinterpret_cast<const std::uint32_t*>(row)[x];
    return {int((v >> 16) & 0xff), int((v >> 8) & 0xff), int(v & 0xff)};
  }
  // The top-left w x h pixels (clipped to the image), row by row.
  std::vector<std::uint32_t> pixels(int w, int h) const {
    std::vector<std::uint32_t> out;
    for (int y = 0; y < std::min(h, height()); ++y) {
      const auto* row = cairo_image_surface_get_data(s_) + std::ptrdiff_t(y) * cairo_image_surface_get_stride(s_);
      const auto* words = reinterpret_cast<const std::uint32_t*>(row);
      out.insert(out.end(), words, words + std::min(w, width()));
    }
    return out;
  }

 private:
  cairo_surface_t* s_;
};

// What the viewer prints about its view: framebuffer px = x0 + scale x, py = y0 - scale y.
struct ViewLine {
  double scale = 0, x0 = 0, y0 = 0;
  int window_w = 0, framebuffer_w = 0, canvas_w = 0, canvas_h = 0;
  double ratio() const { return window_w > 0 ? double(framebuffer_w) / window_w : 1.0; }
  std::array<double, 2> pixel(double x, double y) const { return {x0 + scale * x, y0 - scale * y}; }
  std::array<double, 2> world(double px, double py) const { return {(px - x0) / scale, (y0 - py) / scale}; }
};
std::optional<ViewLine> parse_view(const std::string& out) {
  const auto at = out.rfind("psys view: view scale");
  if (at == std::string::npos) return std::nullopt;
  ViewLine v;
  int wh = 0, fh = 0;
  if (std::sscanf(out.c_str() + at,
                  "psys view: view scale %lf x0 %lf y0 %lf (framebuffer px = x0 + scale x, py = y0 - scale y); "
                  "window %dx%d, framebuffer %dx%d, canvas %dx%d",
                  &v.scale, &v.x0, &v.y0, &v.window_w, &wh, &v.framebuffer_w, &fh, &v.canvas_w, &v.canvas_h) != 9)
    return std::nullopt;
  return v;
}

// id -> (x, y) from final.csv.
std::map<long, std::array<double, 2>> read_final(const fs::path& p) {
  std::map<long, std::array<double, 2>> out;
  std::ifstream in(p);
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    long id = 0;
    double x = 0, y = 0, vx = 0, vy = 0;
    if (std::sscanf(line.c_str(), "%ld,%lf,%lf,%lf,%lf", &id, &x, &y, &vx, &vy) == 5) out[id] = {x, y};
  }
  return out;
}

// In a sanitizer build (tools/test-sanitizers), no leak check in the viewer
// process: Mesa's driver, unloaded when the window closes, leaves allocations that
// LeakSanitizer cannot attribute to any module, so no suppression can name them.
// Memory errors and undefined behaviour are still reported.
std::string asan_options() {
  const char* old = std::getenv("ASAN_OPTIONS");
  return std::string("ASAN_OPTIONS=") + (old && *old ? std::string(old) + ":" : std::string()) + "detect_leaks=0";
}

double distance(const std::array<double, 2>& a, const std::array<double, 2>& b) {
  return std::hypot(a[0] - b[0], a[1] - b[1]);
}

// Pixels of the particle colour (teal, cli/render.cpp's kParticle) in the canvas, and their centroid.
struct Blob {
  long count = 0;
  double cx = 0, cy = 0;
};
Blob particle_pixels(const Image& img, const ViewLine& v) {
  Blob b;
  for (int y = 0; y < std::min(img.height(), v.canvas_h); ++y)
    for (int x = 0; x < std::min(img.width(), v.canvas_w); ++x) {
      const auto c = img.rgb(x, y);
      if (std::abs(c[0] - 26) < 30 && std::abs(c[1] - 128) < 30 && std::abs(c[2] - 115) < 30)
        ++b.count, b.cx += x + 0.5, b.cy += y + 0.5;
    }
  if (b.count > 0) b.cx /= double(b.count), b.cy /= double(b.count);
  return b;
}

class Viewer : public ::testing::Test {
 protected:
  void SetUp() override {
    xvfb_ = on_path("Xvfb");
    xdotool_ = on_path("xdotool");
    if (!xvfb_) GTEST_SKIP() << "Xvfb is not installed (Debian: apt-get install xvfb); the viewer test needs it";
    if (!xdotool_)
      GTEST_SKIP() << "xdotool is not installed (Debian: apt-get install xdotool); the viewer test needs it";
    dir_ = fs::temp_directory_path() /
           ("psys_viewer_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + "_" +
            std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    std::string help = "'";  // appended piece by piece: GCC 12 warns (-Wrestrict) on the chained operator+
    help.append(PSYS_BINARY).append("' view --help > '").append((dir_ / "help.txt").string()).append("' 2>&1");
    if (std::system(help.c_str()) != 0 || read_file(dir_ / "help.txt").find("--screenshot") == std::string::npos)
      GTEST_SKIP() << "psys was built without the viewer (GLFW, OpenGL or Dear ImGui missing)";
    x_.emplace(*xvfb_, dir_);
    ASSERT_FALSE(x_->display().empty()) << "Xvfb did not start: " << read_file(dir_ / "xvfb.err");
  }
  void TearDown() override {
    x_.reset();
    if (!HasFailure() && !std::getenv("PSYS_VIEWER_TEST_KEEP")) fs::remove_all(dir_);  // kept for a look
  }

  // xdotool on our display; returns its exit status and stdout.
  std::pair<int, std::string> xdo(const std::string& args) const {
    const fs::path out = dir_ / "xdotool.out";
    const std::string cmd = "DISPLAY=" + x_->display() + " timeout 20 '" + xdotool_->string() + "' " + args + " > '" +
                            out.string() + "' 2>&1";
    const int st = std::system(cmd.c_str());
    return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, read_file(out)};
  }
  // The same, failing the test unless it succeeds.
  void xdo_ok(const std::string& args) const {
    const auto [code, out] = xdo(args);
    ASSERT_EQ(code, 0) << "xdotool " << args << ": " << out;
  }
  void move(const ViewLine& v, double px, double py) const {
    // Framebuffer pixels to window coordinates (the same under Xvfb: no HiDPI).
    xdo_ok("mousemove --window " + window_ + " " + std::to_string(std::lround(px / v.ratio())) + " " +
           std::to_string(std::lround(py / v.ratio())));
  }
  // A screenshot now (the p key writes the --screenshot file, through a rename).
  void snapshot(const fs::path& png) const {
    fs::remove(png);
    ASSERT_NO_FATAL_FAILURE(xdo_ok("key p"));
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(15);
    while (!fs::exists(png)) {
      ASSERT_LT(std::chrono::steady_clock::now(), end) << "no screenshot came on the p key";
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }

  struct Session {
    int exit_code = -1;
    nlohmann::json view;
    std::map<long, std::array<double, 2>> final_x;
    ViewLine line;
    std::array<double, 2> target{};  // the world point the cursor was released at
    fs::path screenshot, out;
  };

  // One viewer session on the `origin` preset (one particle at rest at the origin,
  // no external force): keys i v a t, then (if `drag`) a drag from the particle to
  // (0.5, 0.4) held until the particle rests there and let go; space pauses, q quits.
  void session(const std::string& name, bool drag, Session& s) {
    s.out = dir_ / name;
    s.screenshot = dir_ / (name + "-shot.png");  // beside --out: a file output may not lie in an output directory
    fs::create_directories(s.out);
    // A thick medium (viscous damping 20/s): the drag spring's own damping acts only
    // along the spring, so without it the particle would keep orbiting the cursor.
    Child viewer({PSYS_BINARY, "view", "origin", "--external", "none", "--set", "viscous_damping=2", "--size",
                  "900x600", "--threads", "1", "--exit-after-seconds", "90", "--out", s.out.string(), "--screenshot",
                  s.screenshot.string()},
                 s.out / "stdout.txt", s.out / "stderr.txt", -1, {"DISPLAY=" + x_->display(), asan_options()});
    ASSERT_TRUE(viewer.started());
    std::optional<ViewLine> v;
    for (int k = 0; k < 400 && !v && viewer.running(); ++k) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      v = parse_view(read_file(s.out / "stdout.txt"));
    }
    ASSERT_TRUE(v) << "the viewer did not report its view: " << read_file(s.out / "stderr.txt");
    s.line = *v;
    const auto [code, wid] = xdo("search --sync --onlyvisible --name 'psys view'");
    window_ = wid.substr(0, wid.find('\n'));
    ASSERT_TRUE(code == 0 && !window_.empty()) << "xdotool found no viewer window: " << wid;
    // Keys go to the window under the pointer (no window manager: focus follows it).
    // The worker applies commands in the order sent: no waiting between them.
    const auto centre = v->pixel(-0.5, -0.5);
    ASSERT_NO_FATAL_FAILURE(move(*v, centre[0], centre[1]));
    ASSERT_NO_FATAL_FAILURE(xdo_ok("key --delay 80 i v a t"));
    const auto from = v->pixel(0.0, 0.0);
    const auto to = v->pixel(0.5, 0.4);
    ASSERT_NO_FATAL_FAILURE(move(*v, from[0], from[1]));
    if (drag) {
      ASSERT_NO_FATAL_FAILURE(xdo_ok("mousedown 1"));
    }
    for (int k = 1; k <= 10; ++k) {
      ASSERT_NO_FATAL_FAILURE(move(*v, from[0] + (to[0] - from[0]) * k / 10.0, from[1] + (to[1] - from[1]) * k / 10.0));
      std::this_thread::sleep_for(std::chrono::milliseconds(40));
    }
    // The cursor sits on whole window pixels: the target is where it really is.
    const double r = v->ratio();
    s.target = v->world(double(std::lround(to[0] / r)) * r, double(std::lround(to[1] / r)) * r);
    // Some wall time for steps either way (the run without the drag has nothing to wait for).
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    if (drag) {
      // Held until screenshots show the particle resting at the target: simulated
      // time need not keep up with wall time on a busy machine.
      const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(30);
      double d = -1;
      for (int near = 0; near < 2;) {
        ASSERT_LT(std::chrono::steady_clock::now(), end)
            << "the particle did not come to the cursor: last seen " << d << " m from it";
        ASSERT_NO_FATAL_FAILURE(snapshot(s.screenshot));
        const Image img(s.screenshot);
        ASSERT_TRUE(img.ok()) << s.screenshot;
        const Blob b = particle_pixels(img, *v);
        d = b.count >= 10 ? distance(v->world(b.cx, b.cy), s.target) : -1;
        near = d >= 0 && d < 0.02 ? near + 1 : 0;  // twice in a row: near and slow
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
      ASSERT_NO_FATAL_FAILURE(xdo_ok("mouseup 1"));
    }
    // Paused: the screenshot at exit shows the state final.csv holds, once the
    // paused frame is drawn (the canvas no longer changes).
    ASSERT_NO_FATAL_FAILURE(xdo_ok("key space"));
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(15);
    for (std::vector<std::uint32_t> last;;) {
      ASSERT_LT(std::chrono::steady_clock::now(), end) << "the canvas kept changing after the pause";
      ASSERT_NO_FATAL_FAILURE(snapshot(s.screenshot));
      const Image img(s.screenshot);
      ASSERT_TRUE(img.ok()) << s.screenshot;
      std::vector<std::uint32_t> canvas = img.pixels(v->canvas_w, v->canvas_h);
      if (canvas == last) break;
      last = std::move(canvas);
      std::this_thread::sleep_for(std::chrono::milliseconds(150));
    }
    ASSERT_NO_FATAL_FAILURE(xdo_ok("key q"));
    ASSERT_TRUE(viewer.wait_for(std::chrono::seconds(30))) << "the viewer did not quit on q";
    s.exit_code = viewer.exit_code();
    ASSERT_TRUE(fs::exists(s.out / "view.json")) << read_file(s.out / "stderr.txt");
    s.view = nlohmann::json::parse(read_file(s.out / "view.json"));
    s.final_x = read_final(s.out / "final.csv");
  }
  std::optional<fs::path> xvfb_, xdotool_;
  fs::path dir_;
  std::optional<Xvfb> x_;
  std::string window_;
};

// psys view jelly starts with the jelly's own integrator (implicit Euler; the
// default symplectic Euler blows it up within 22 steps) and runs without stopping.
TEST_F(Viewer, TheJellyStartsWithTheScenesIntegratorAndStaysStable) {
  const fs::path out = dir_ / "jelly";
  fs::create_directories(out);
  // Steps are counted in wall time: 8 s give about 150 even under ASan on a loaded
  // machine (75 in 4 s were measured there), far above the 50 asked.
  Child viewer({PSYS_BINARY, "view", "jelly", "--size", "900x600", "--threads", "1", "--exit-after-seconds", "8",
                "--out", out.string()},
               out / "stdout.txt", out / "stderr.txt", -1, {"DISPLAY=" + x_->display(), asan_options()});
  ASSERT_TRUE(viewer.started());
  ASSERT_TRUE(viewer.wait_for(std::chrono::seconds(90))) << "the viewer did not exit by itself";
  ASSERT_EQ(viewer.exit_code(), 0) << read_file(out / "stderr.txt");
  const nlohmann::json j = nlohmann::json::parse(read_file(out / "view.json"));
  EXPECT_EQ(j.at("integrator"), "implicit-euler");
  EXPECT_EQ(j.at("integrator_source"), "scene");
  EXPECT_TRUE(j.at("stopped").is_null()) << j.at("stopped");
  EXPECT_GT(j.at("steps").get<long>(), 50);
}

TEST_F(Viewer, MouseDragPullsTheParticleToTheCursorAndKeysChangeTheSettings) {
  Session with, without;
  ASSERT_NO_FATAL_FAILURE(session("drag", true, with));
  ASSERT_EQ(with.exit_code, 0) << read_file(with.out / "stderr.txt");
  ASSERT_NO_FATAL_FAILURE(session("nodrag", false, without));
  ASSERT_EQ(without.exit_code, 0) << read_file(without.out / "stderr.txt");

  // at(): a missing key is a failure (json's const operator[] would be undefined behaviour).
  for (const Session* s : {&with, &without}) {
    SCOPED_TRACE(s == &with ? "with the drag" : "without the drag");
    const nlohmann::json& j = s->view;
    ASSERT_TRUE(j.is_object()) << j.dump();
    for (const char* key : {"integrator", "show_forces", "toggles", "dt", "paused", "steps", "drags"})
      ASSERT_TRUE(j.contains(key)) << key << " missing in " << j.dump();
    // The keys: i (symplectic Euler -> midpoint), v (show forces), a (area on), t (halve h), space (pause).
    EXPECT_EQ(j.at("integrator"), "midpoint");
    EXPECT_EQ(j.at("show_forces"), true);
    EXPECT_EQ(j.at("toggles").at("area"), true);
    EXPECT_DOUBLE_EQ(j.at("dt").get<double>(), 0.0005);
    EXPECT_EQ(j.at("paused"), true);  // space
    EXPECT_GT(j.at("steps").get<long>(), 1000);
    ASSERT_EQ(s->final_x.size(), 1u);
  }
  EXPECT_EQ(with.view.at("drags"), 1);
  EXPECT_EQ(without.view.at("drags"), 0);
  // The drag spring's target is where the cursor was (the window's pixel mapping is right).
  ASSERT_TRUE(with.view.contains("last_drag")) << with.view.dump();
  const auto reported = with.view.at("last_drag").at("target").get<std::array<double, 2>>();
  EXPECT_LT(distance(reported, with.target), 1.5 / with.line.scale);

  const auto moved = with.final_x.at(0), stayed = without.final_x.at(0);
  // Pulled to the cursor (0.64 m away), left there, and the run without the drag did not move.
  EXPECT_LT(distance(moved, with.target), 0.05) << moved[0] << ", " << moved[1];
  EXPECT_LT(distance(stayed, {0.0, 0.0}), 1e-9) << stayed[0] << ", " << stayed[1];
  EXPECT_GT(distance(moved, stayed), 0.5);

  // The screenshots show the particle where final.csv has it.
  for (const Session* s : {&with, &without}) {
    SCOPED_TRACE(s == &with ? "screenshot with the drag" : "screenshot without the drag");
    const Image img(s->screenshot);
    ASSERT_TRUE(img.ok()) << s->screenshot;
    EXPECT_EQ(img.width(), s->line.framebuffer_w);
    const Blob b = particle_pixels(img, s->line);
    const double r_px = 0.03 * s->line.scale;  // the origin preset's radius
    EXPECT_GT(double(b.count), 0.5 * 3.14159 * r_px * r_px);
    EXPECT_LT(double(b.count), 2.0 * 3.14159 * (r_px + 1) * (r_px + 1));
    const auto at = s->final_x.at(0);
    const auto p = s->line.pixel(at[0], at[1]);
    EXPECT_LT(std::hypot(b.cx - p[0], b.cy - p[1]), 3.0)
        << "particle pixels at " << b.cx << ", " << b.cy << "; final.csv puts it at " << p[0] << ", " << p[1];
    // The canvas is mostly the white background, and the walls' shading shows.
    long white = 0, wall = 0;
    for (int y = 0; y < s->line.canvas_h; ++y)
      for (int x = 0; x < s->line.canvas_w; ++x) {
        const auto c = img.rgb(x, y);
        white += c[0] > 250 && c[1] > 250 && c[2] > 250;
        wall += std::abs(c[0] - 237) < 4 && std::abs(c[2] - 240) < 4;
      }
    EXPECT_GT(white, long(s->line.canvas_w) * s->line.canvas_h / 2);
    EXPECT_GT(wall, 1000);
  }
}

}  // namespace
