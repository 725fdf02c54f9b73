// Assembly of rendered frames into a video with ffmpeg (video.hpp).
#include "cli/video.hpp"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <string_view>
#include <system_error>
#include <vector>

#include "cli/render.hpp"

extern char** environ;

namespace psys::cli {

std::optional<std::filesystem::path> find_ffmpeg() {
  const char* env = std::getenv("PATH");
  // No PATH: the search path execvp would use.
  const std::string_view path = env ? env : "/usr/local/bin:/usr/bin:/bin";
  std::size_t begin = 0;
  while (begin <= path.size()) {
    std::size_t end = path.find(':', begin);
    if (end == std::string_view::npos) end = path.size();
    std::filesystem::path dir(std::string(path.substr(begin, end - begin)));
    if (dir.empty()) dir = ".";  // an empty PATH entry is the current directory
    std::filesystem::path candidate = dir / "ffmpeg";
    std::error_code ec;
    if (std::filesystem::is_regular_file(candidate, ec) && ::access(candidate.c_str(), X_OK) == 0) return candidate;
    begin = end + 1;
  }
  return std::nullopt;
}

namespace {

// Runs `argv` (argv[0] a path) with stdin from /dev/null and stdout and stderr
// into `output`. Returns the exit status, or -1 if it could not start or died
// from a signal (then `output` says so).
int run_program(const std::vector<std::string>& argv, std::string& output) {
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) {
    output = std::string("pipe: ") + std::strerror(errno);
    return -1;
  }
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_adddup2(&actions, fds[1], 1);
  posix_spawn_file_actions_adddup2(&actions, fds[1], 2);
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = 0;
  const int err = posix_spawn(&pid, argv[0].c_str(), &actions, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  ::close(fds[1]);
  if (err != 0) {
    ::close(fds[0]);
    output = "cannot start " + argv[0] + ": " + std::strerror(err);
    return -1;
  }
  output.clear();
  char buf[4096];
  for (;;) {
    const ssize_t got = ::read(fds[0], buf, sizeof buf);
    if (got > 0) {
      output.append(buf, static_cast<std::size_t>(got));
    } else if (got == 0 || errno != EINTR) {
      break;
    }
  }
  ::close(fds[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  output += "\n(killed by signal " + std::to_string(WTERMSIG(status)) + ")";
  return -1;
}

// The last `lines` lines of `text` (ffmpeg's last words are the ones that matter).
std::string tail(const std::string& text, int lines) {
  const std::size_t end = text.find_last_not_of(" \n\r\t");
  if (end == std::string::npos) return "(no output)";
  std::size_t begin = end + 1;
  for (int k = 0; k < lines && begin > 0; ++k) {
    const std::size_t nl = text.rfind('\n', begin - 1);
    begin = nl == std::string::npos ? 0 : nl;
  }
  if (text[begin] == '\n') ++begin;
  return text.substr(begin, end + 1 - begin);
}

// frame_NNNNNN.png -> NNNNNN (any number of digits, at least 6), else -1.
std::int64_t frame_number(const std::string& name) {
  constexpr std::string_view prefix = "frame_", suffix = ".png";
  if (name.size() < prefix.size() + 6 + suffix.size() || !name.starts_with(prefix) || !name.ends_with(suffix))
    return -1;
  const std::string digits = name.substr(prefix.size(), name.size() - prefix.size() - suffix.size());
  if (digits.size() > 15 || !std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return -1;
  return std::stoll(digits);
}

}  // namespace

bool assemble_video(const std::filesystem::path& frames_dir, const std::filesystem::path& out, int fps,
                    std::string& why) {
  std::string ext = out.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  if (ext != ".mp4" && ext != ".gif") {
    why = out.string() + ": unsupported video format '" + ext + "' (use .mp4 or .gif)";
    return false;
  }
  if (fps < 1) {
    why = "the frame rate must be at least 1 per second, got " + std::to_string(fps);
    return false;
  }
  // ffmpeg's image2 input stops at the first missing number: check up front and say which.
  std::vector<std::int64_t> numbers;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(frames_dir, ec)) {
    const std::int64_t k = frame_number(entry.path().filename().string());
    if (k >= 0) numbers.push_back(k);
  }
  if (ec) {
    why = frames_dir.string() + ": " + ec.message();
    return false;
  }
  if (numbers.empty()) {
    why = frames_dir.string() + ": no frames (frame_NNNNNN.png) to assemble";
    return false;
  }
  std::sort(numbers.begin(), numbers.end());
  for (std::size_t k = 1; k < numbers.size(); ++k)
    if (numbers[k] != numbers[k - 1] + 1) {
      why = frames_dir.string() + ": frames are not numbered consecutively (" +
            frame_path(frames_dir, numbers[k - 1] + 1).filename().string() + " is missing)";
      return false;
    }

  const std::optional<std::filesystem::path> ffmpeg = find_ffmpeg();
  if (!ffmpeg) {
    why = "ffmpeg is not installed (not found on PATH), so no video was made; the PNG frames are in " +
          frames_dir.string() + " (on Debian: apt-get install ffmpeg)";
    return false;
  }

  // The input pattern; a '%' in the directory itself must not read as a format.
  std::string pattern;
  for (char c : frames_dir.string()) pattern += c == '%' ? std::string("%%") : std::string(1, c);
  pattern = (std::filesystem::path(pattern) / "frame_%06d.png").string();

  std::filesystem::path tmp = out;
  tmp.replace_extension(".partial" + ext);  // keeps the extension ffmpeg picks the format from
  if (out.has_parent_path()) std::filesystem::create_directories(out.parent_path(), ec);

  std::vector<std::string> argv = {ffmpeg->string(),
                                   "-nostdin",
                                   "-hide_banner",
                                   "-loglevel",
                                   "error",
                                   "-y",
                                   "-framerate",
                                   std::to_string(fps),
                                   "-start_number",
                                   std::to_string(numbers.front()),
                                   "-i",
                                   pattern};
  std::string output;
  if (ext == ".mp4") {
    std::string encoders;
    const bool x264 = run_program({ffmpeg->string(), "-hide_banner", "-encoders"}, encoders) == 0 &&
                      encoders.find(" libx264 ") != std::string::npos;
    // yuv420p (what players expect) needs even sides: pad with the background.
    argv.insert(argv.end(), {"-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2:color=white", "-pix_fmt", "yuv420p"});
    if (x264)
      argv.insert(argv.end(), {"-c:v", "libx264", "-crf", "20", "-preset", "medium"});
    else
      argv.insert(argv.end(), {"-c:v", "mpeg4", "-q:v", "3"});
    argv.insert(argv.end(), {"-movflags", "+faststart"});
  } else {
    // One palette from all frames; ordered dithering keeps flat colours flat and
    // does not crawl from frame to frame.
    argv.insert(argv.end(),
                {"-vf", "split[a][b];[a]palettegen[p];[b][p]paletteuse=dither=bayer:bayer_scale=4", "-loop", "0"});
  }
  argv.push_back(tmp.string());
  const int status = run_program(argv, output);
  if (status != 0) {
    std::filesystem::remove(tmp, ec);
    why = "ffmpeg failed" + (status > 0 ? " (exit status " + std::to_string(status) + ")" : std::string()) +
          " making " + out.string() + ":\n" + tail(output, 12);
    return false;
  }
  std::filesystem::rename(tmp, out, ec);
  if (ec) {
    why = out.string() + ": " + ec.message();
    return false;
  }
  why.clear();
  return true;
}

}  // namespace psys::cli
