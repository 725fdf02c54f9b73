#include "cli/options.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "cli/outputs.hpp"
#include "cli/scene_source.hpp"
#include "psys/checkpoint.hpp"
#include "psys/implicit.hpp"
#include "psys/presets.hpp"

namespace psys::cli {

namespace {
std::string bound_text(std::int64_t v) {
  if (v == kMaxSteps) return "10^12";
  for (int k = 20; k < 63; ++k) {
    if (v == std::int64_t(1) << k) return "2^" + std::to_string(k);
    if (v == (std::int64_t(1) << k) - 1) return "2^" + std::to_string(k) + " - 1";
  }
  return std::to_string(v);
}
}  // namespace

std::string range_text(const IntRange& range) {
  std::string text = "[";
  text += bound_text(range.min) + ", " + bound_text(range.max) + "]";
  if (!range.meaning.empty()) text += " (" + range.meaning + ")";
  return text;
}

std::int64_t parse_int_option(const std::string& option, const std::string& text, const IntRange& range) {
  return parse_int_option(option, text, range, range);
}

std::int64_t parse_int_option(const std::string& option, const std::string& text, const IntRange& range,
                              const IntRange& accepted) {
  if (text.empty()) bad_option(option, kEmptyValue);
  const std::size_t digits = text[0] == '+' || text[0] == '-' ? 1 : 0;
  if (text.size() == digits || text.find_first_not_of("0123456789", digits) != std::string::npos)
    bad_option(option, "expected a whole number in " + range_text(range) + ", got \"" + text + "\"");
  std::int64_t v = 0;
  // from_chars takes a minus sign but no plus sign.
  const auto [end, ec] = std::from_chars(text.data() + (text[0] == '+'), text.data() + text.size(), v);
  if (ec == std::errc::result_out_of_range) bad_option(option, "must be in " + range_text(range) + ", got " + text);
  if (v < accepted.min || v > accepted.max) check_int_option(option, v, range);
  return v;
}

std::string sized_preset_names(const std::string& separator) {
  std::string names;
  for (const PresetInfo& p : presets())
    if (p.sized) names += (names.empty() ? "" : separator) + std::string(p.name);
  return names;
}

std::string integrator_names(const std::string& separator) {
  std::string names;
  for (const IntegratorInfo& i : integrators()) names += (names.empty() ? "" : separator) + std::string(i.name);
  return names;
}

std::optional<IntegratorKind> requested_integrator(const std::string& option, const std::optional<std::string>& value) {
  if (!value) return std::nullopt;
  return parse_integrator_option(option, *value);
}

bool parse_on_off(const std::string& option, const std::string& value) {
  if (value == "on") return true;
  if (value == "off") return false;
  bad_option(option, "expected on or off, got \"" + value + "\"");
}

int parse_toggle(const std::string& option, const ToggleInfo& t, const std::string& value) {
  if (t.on_off()) return parse_on_off(option, value) ? 1 : 0;
  for (std::size_t k = 0; k < t.choices.size(); ++k)
    if (t.choices[k] == value) return int(k);
  bad_option(option, "unknown value \"" + value + "\" (expected " + toggle_values_text(t) + ")");
}

std::string toggle_values_text(const ToggleInfo& t) {
  if (t.on_off()) return "on|off";
  std::string list;
  for (std::string_view c : t.choices) {
    if (!list.empty()) list += '|';
    list += c;
  }
  return list;
}

void check_threads_option(const std::string& option, std::int64_t threads) {
  check_int_option(option, threads, kThreadsRange);
}

int parse_newton(const std::string& option, const std::string& value) {
  if (value == "auto") return kNewtonAuto;
  std::int64_t k = 0;
  const auto [end, ec] = std::from_chars(value.data(), value.data() + value.size(), k);
  if (value.empty() || ec != std::errc() || end != value.data() + value.size())
    bad_option(option, "expected auto or a whole number of linear solves in [1, " +
                           std::to_string(kMaxNewtonIterations) + "], got \"" + value + "\"");
  check_int_option(option, k, 1, kMaxNewtonIterations, "1: the linearised step");
  return int(k);
}

void check_int_option(const std::string& option, std::int64_t value, std::int64_t min, std::int64_t max,
                      const std::string& meaning) {
  if (value < min || value > max)
    bad_option(option, "must be in " + range_text({min, max, meaning}) + ", got " + std::to_string(value));
}

std::int64_t duration_steps(const std::string& option, double duration, double h) {
  if (!(std::isfinite(duration) && duration >= 0))
    bad_option(option, "must be a non-negative finite number of seconds");
  const double steps = std::round(duration / h);  // in double first: llround of a huge value wraps
  if (!(steps <= double(kMaxSteps)))
    bad_option(option, measured(duration) + " s at h = " + measured(h) + " s is more than 10^12 steps");
  return std::int64_t(steps);
}

void check_dt_option(const std::optional<double>& dt) {
  if (dt && !(std::isfinite(*dt) && *dt > 0)) bad_option("--dt", "must be a positive finite number");
}

std::pair<int, int> parse_size(const std::string& option, const std::string& text, int min_w, int min_h) {
  int w = 0, h = 0;
  char x = 0;
  std::istringstream in(text);
  if (!(in >> w >> x >> h) || x != 'x' || !in.eof() || w < min_w || h < min_h || w > 16384 || h > 16384)
    bad_option(option, "expected WxH with " + std::to_string(min_w) + " <= W <= 16384 and " + std::to_string(min_h) +
                           " <= H <= 16384, got \"" + text + "\"");
  return {w, h};
}

Scene load_scene_args(const SceneArgs& a, double max_memory_gib) {
  check_dt_option(a.dt);
  ParameterOverrides overrides;
  for (const auto& s : a.sets) overrides.push_back(parse_override(s));
  if (a.dt) overrides.emplace_back("time_step", *a.dt);
  Scene scene = load_scene_argument(a.scene, overrides, PresetOptions{a.n}, max_memory_gib);
  for (std::size_t k = 0; k < toggle_table().size(); ++k) {
    const ToggleInfo& t = toggle_table()[k];
    if (!a.toggles[k].empty()) t.set(scene.toggles, parse_toggle("--" + std::string(t.name), t, a.toggles[k]));
  }
  return scene;
}

std::string auto_preconditioner_rule() {
  const std::string cost = number_text(kAmgRefreshCost) + " + " + number_text(kAmgIterationCost) + " k";
  return "each solve takes block-Jacobi while its running average of iterations is at most an AMG solve's cost, " +
         cost + " block-Jacobi iterations for AMG's average k (" + number_text(kAmgIterationsGuess) +
         " before its first solve), " + number_text(kAmgSetupCost) +
         " more with repulsion pairs; a block-Jacobi solve that reaches twice that cost goes on with AMG, which "
         "stays chosen; on AMG, block-Jacobi is tried again every " +
         std::to_string(kAutoProbeEvery) + " to " + std::to_string(4 * kAutoProbeEvery) +
         " solves, capped at one AMG solve's cost";
}

void check_max_memory_option(const std::string& option, double gib) {
  if (!(std::isfinite(gib) && gib >= 0 && gib <= kMaxMemoryGiB))
    bad_option(option, "must be a number of GiB in [0, 2^20] (0: the memory available now), got " + number_text(gib));
}

SimulationOptions engine_options(const EngineArgs& a) {
  // Both unsigned: past INT64_MAX they are past their ranges too.
  check_int_option("--grain", std::int64_t(std::min<std::size_t>(a.grain, INT64_MAX)), kGrainRange);
  check_int_option("--serial-below", std::int64_t(std::min<std::size_t>(a.serial_below, INT64_MAX)), kSerialBelowRange);
  check_max_memory_option("--max-memory", a.max_memory_gib);
  check_int_option("--reorder-every", a.reorder_every, kReorderEveryRange);
  const int newton = parse_newton("--newton", a.newton);
  if (!(a.newton_tolerance >= 1e-12 && a.newton_tolerance <= 0.5))
    bad_option("--newton-tolerance", "must be a number in [1e-12, 0.5], got " + number_text(a.newton_tolerance));
  if (a.matrix_precision != "double" && a.matrix_precision != "float")
    bad_option("--matrix-precision", "expected double or float, got \"" + a.matrix_precision + "\"");
  using Warm = ImplicitSettings::WarmStart;
  SimulationOptions o;
  o.pin_threads = a.pin_threads;
  o.reorder_every = a.reorder_every;
  o.execution = Execution{a.grain, a.serial_below};
  o.implicit.preconditioner = parse_choice<Preconditioner>(
      "--preconditioner", a.preconditioner,
      std::array{Preconditioner::none, Preconditioner::jacobi, Preconditioner::block_jacobi, Preconditioner::amg,
                 Preconditioner::automatic});
  o.implicit.newton_iterations = newton;
  o.implicit.newton_tolerance = a.newton_tolerance;
  o.implicit.single_precision_matrix = a.matrix_precision == "float";
  o.implicit.warm_start =
      parse_choice<Warm>("--warm-start", a.warm_start, std::array{Warm::none, Warm::previous, Warm::extrapolated});
  o.require_convergence = a.require_convergence;
  return o;
}

std::uint64_t estimated_run_bytes(std::uint64_t particles, std::uint64_t springs, std::uint64_t triangles,
                                  bool repulsion, IntegratorKind integrator) {
  // Bytes per element, fitted to the peak RSS of 100k-particle runs (psys run
  // ... --steps 5 under /usr/bin/time): jelly (4 springs and 2 triangles per
  // particle) 344 MB implicit and 63 MB symplectic, gas (repulsion, about 12
  // partners each) 241 MB implicit and 44 MB verlet. Denser repulsion needs more.
  const bool implicit = integrator_info(integrator).implicit;
  const std::uint64_t per_particle = (implicit ? 1000 : 300) + (repulsion ? (implicit ? 1400 : 150) : 0);
  const std::uint64_t per_spring = implicit ? 400 : 60;
  const std::uint64_t per_triangle = implicit ? 420 : 50;
  return particles * per_particle + springs * per_spring + triangles * per_triangle;
}

std::uint64_t estimated_run_bytes(const Scene& scene, IntegratorKind integrator) {
  return estimated_run_bytes(scene.particles.size(), scene.springs.size(), scene.triangles.size(),
                             scene.toggles.repulsion, integrator);
}

std::uint64_t available_memory_bytes() {
  std::ifstream in("/proc/meminfo");
  std::string key;
  std::uint64_t kib = 0;
  std::string unit;
  while (in >> key >> kib >> unit)
    if (key == "MemAvailable:") return kib * 1024;
  return std::uint64_t(sysconf(_SC_PHYS_PAGES)) * std::uint64_t(sysconf(_SC_PAGESIZE));
}

std::uint64_t memory_limit_bytes(double max_memory_gib) {
  return max_memory_gib > 0 ? std::uint64_t(max_memory_gib * double(1 << 30)) : available_memory_bytes();
}

namespace {
std::string errno_reason(int err) {
  switch (err) {
    case ENOENT: return "no such file";
    case EACCES: return "permission denied";
    case EISDIR: return "is a directory";
    case ENOTDIR: return "a component of the path is not a directory";
    default: return std::strerror(err);
  }
}
std::string gib(double bytes, int digits) { return measured(bytes / double(1 << 30), digits); }
}  // namespace

bool names_a_file(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 || (errno != ENOENT && errno != ENOTDIR);
}

namespace {
// The first byte of `text` that no JSON document starting with it could have,
// if any: a syntax error before the end (one at the end only means the text is
// unfinished).
std::optional<std::size_t> first_invalid_json_byte(std::string_view text) {
  struct Probe : nlohmann::json_sax<nlohmann::json> {
    std::size_t at = 0;  // the parser's position of its error: 1 + the byte it stopped at
    bool null() override { return true; }
    bool boolean(bool) override { return true; }
    bool number_integer(number_integer_t) override { return true; }
    bool number_unsigned(number_unsigned_t) override { return true; }
    bool number_float(number_float_t, const string_t&) override { return true; }
    bool string(string_t&) override { return true; }
    bool binary(binary_t&) override { return true; }
    bool start_object(std::size_t) override { return true; }
    bool key(string_t&) override { return true; }
    bool end_object() override { return true; }
    bool start_array(std::size_t) override { return true; }
    bool end_array() override { return true; }
    bool parse_error(std::size_t position, const std::string&, const nlohmann::detail::exception&) override {
      at = position;
      return false;
    }
  } probe;
  nlohmann::json::sax_parse(text.begin(), text.end(), &probe);
  if (probe.at == 0 || probe.at > text.size()) return std::nullopt;
  return probe.at - 1;
}

// What an input must start with, known from its first bytes, so that something
// that cannot be one (/dev/urandom, a binary file, a text that is not JSON) is
// refused there instead of being read to the memory limit first.
class InputStart {
 public:
  static constexpr std::size_t kJsonProbeBytes = std::size_t(1) << 20;
  // The format from read_input_file's `what`: "checkpoint", "scene file", else none.
  // `stream`: an input without a size (a pipe, a device), read to the memory
  // limit if nothing stops it; a regular file's size is checked before it is
  // read, and the parser reads it whole.
  InputStart(const std::string& what, bool stream)
      : format_(what == "checkpoint"   ? Format::checkpoint
                : what == "scene file" ? Format::scene
                                       : Format::any),
        stream_(stream) {}

  // The bytes read so far, `text`, checked as far as they go (SceneError naming
  // `path` if they cannot start such a file). True once the start is known good.
  bool check(std::string_view text, const std::string& path) {
    if (format_ == Format::any) return true;
    if (format_ == Format::checkpoint) {
      const std::size_t n = std::min(text.size(), kCheckpointMagic.size());
      if (text.substr(0, n) != kCheckpointMagic.substr(0, n))
        throw SceneError(path, "header",
                         "not a psys checkpoint: it does not start with " + std::string(kCheckpointMagic) +
                             " (its first bytes: " + shown(text.substr(0, kCheckpointMagic.size())) + ")");
      if (text.size() < kCheckpointHeaderBytes) return false;
      length_ = checkpoint_length(text.substr(0, kCheckpointHeaderBytes), path);  // version, byte order
      return true;
    }
    // A scene file is a JSON object. The parser skips a UTF-8 byte-order mark at
    // the very start and JSON's blanks (space, tab, CR, LF): '{' comes next.
    constexpr std::string_view bom = "\xEF\xBB\xBF";
    std::size_t i = 0;
    if (text.size() < bom.size() && bom.starts_with(text)) return false;
    if (text.starts_with(bom)) i = bom.size();
    i = text.find_first_not_of(" \t\r\n", i);
    if (i == std::string_view::npos) return false;
    if (text[i] != '{')
      throw SceneError(path, "",
                       "not a scene file: a scene file is a JSON object, starting with '{' (after any blanks), and "
                       "this one starts with " +
                           shown(text.substr(i, 1)));
    // A '{' can begin anything (1 in 256 random streams): a stream's JSON so far
    // must be the start of a document too.
    if (!stream_) return true;
    if (const std::optional<std::size_t> bad = first_invalid_json_byte(text))
      throw SceneError(path, "",
                       "not a scene file: a scene file is a JSON object, starting with '{' (after any blanks), and "
                       "this one is not JSON at byte " +
                           std::to_string(*bad) + " (" + shown(text.substr(*bad, 1)) + ")");
    return true;
  }
  // Whether check() still reads the JSON of a scene that has `bytes` so far:
  // over its first kJsonProbeBytes (a document's first bytes decide whether it
  // can be JSON; past them only its end does).
  bool probing(std::size_t bytes) const { return stream_ && format_ == Format::scene && bytes <= kJsonProbeBytes; }
  // A checkpoint's whole length, from its header (0: not known).
  std::uint64_t length() const { return length_; }

 private:
  enum class Format { any, scene, checkpoint };
  // Bytes as a message shows them: in quotes, printable ASCII as it is and any
  // other byte (and the quote, the backslash) as \xNN.
  static std::string shown(std::string_view bytes) {
    std::string out = "\"";
    char buf[8];
    for (char c : bytes) {
      const auto b = static_cast<unsigned char>(c);
      if (b >= 0x20 && b < 0x7f && c != '"' && c != '\\') {
        out += c;
      } else {
        std::snprintf(buf, sizeof buf, "\\x%02x", unsigned(b));
        out += buf;
      }
    }
    return out + "\"";
  }
  Format format_;
  bool stream_;
  std::uint64_t length_ = 0;
};
}  // namespace

std::string read_input_file(const std::string& path, const std::string& what, double max_memory_gib,
                            double peak_factor) {
  const std::uint64_t have = memory_limit_bytes(max_memory_gib);
  const std::string of = max_memory_gib > 0 ? " GiB of --max-memory" : " GiB available";
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0)
    throw SceneError(path, "", "cannot read the " + what + ": " + errno_reason(errno));
  if (S_ISDIR(st.st_mode)) throw SceneError(path, "", "is a directory, not a " + what);
  // A pipe, a terminal or a character device (/dev/zero) has no size to check
  // first: it is read up to the limit and refused past it.
  const bool regular = S_ISREG(st.st_mode);
  if (!regular && !S_ISFIFO(st.st_mode) && !S_ISCHR(st.st_mode))
    throw SceneError(path, "", "not a regular file (nor a pipe): cannot be read as a " + what);
  auto too_large = [&](double bytes, const std::string& said) {
    throw SceneError(path, "",
                     "a " + gib(bytes, 4) + " GiB " + what + said + " needs about " + measured(peak_factor, 2) +
                         " times that to read, more than the " + gib(double(have), 3) + of);
  };
  if (regular && double(st.st_size) * peak_factor > double(have)) too_large(double(st.st_size), "");
  const std::uint64_t limit = std::uint64_t(double(have) / peak_factor);
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw SceneError(path, "", "cannot open the " + what + ": " + errno_reason(errno));
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  std::string text;
  if (regular) text.reserve(std::size_t(st.st_size));
  InputStart start(what, !regular);
  bool started = false;  // the first bytes are known to be what `what` starts with
  std::vector<char> chunk(std::size_t(1) << 20);
  while (true) {
    const ssize_t got = ::read(fd, chunk.data(), chunk.size());
    if (got < 0 && errno == EINTR) continue;
    if (got < 0) throw SceneError(path, "", "cannot read the " + what + ": " + errno_reason(errno));
    if (got == 0) break;
    // The start is checked on what has come before the limit is: what cannot be
    // such a file is refused after its first bytes, whatever its size.
    const std::size_t fits = std::size_t(std::min<std::uint64_t>(std::uint64_t(got), limit - text.size()));
    text.append(chunk.data(), fits);
    const bool was_started = started;
    if (!started || start.probing(text.size())) started = start.check(text, path);
    if (!was_started && started && start.length() > 0) {
      // A checkpoint's header says how long it is: a stream that announces more
      // than the limit is refused now, one that goes on past its length at once.
      if (double(start.length()) * peak_factor > double(have)) too_large(double(start.length()), " (its header says)");
    }
    if (!regular && start.length() > 0 && text.size() > start.length())
      throw SceneError(
          path, "header",
          "trailing data: the stream goes on past the " + std::to_string(start.length()) + " bytes its header says");
    if (fits < std::size_t(got))
      throw SceneError(path, "",
                       std::string(regular ? "grew" : "is not a regular file and gave") + " more than " +
                           gib(double(limit), 3) + " GiB without ending; reading it needs about " +
                           measured(peak_factor, 2) + " times that, more than the " + gib(double(have), 3) + of);
  }
  return text;
}

void check_scene_parse_size(std::string_view text, const std::string& source, double max_memory_gib) {
  const std::uint64_t need = scene_parse_bytes(text), have = memory_limit_bytes(max_memory_gib);
  if (need > have)
    throw SceneError(source, "",
                     "reading this " + gib(double(text.size()), 3) + " GiB scene needs about " + gib(double(need), 3) +
                         " GiB (the text, its JSON tree and the scene), more than the " + gib(double(have), 3) +
                         (max_memory_gib > 0 ? " GiB of --max-memory" : " GiB available"));
}

void refuse_too_dense(const Scene& scene, const std::string& source, const std::vector<Vec2>* x,
                      const std::string& where) {
  try {
    (void)ForceSystem(scene).energy(ForceState{0.0, x ? *x : scene.particles.x, scene.particles.v});
  } catch (const TooManyPairs& e) {
    throw SceneError(source, where, e.what());
  }
}

void refuse_too_dense_resumed(const Scene& scene, const std::vector<Vec2>& list_x, const std::string& source) {
  if (!scene.toggles.repulsion) return;
  refuse_too_dense(scene, source);
  if (!list_x.empty()) refuse_too_dense(scene, source, &list_x, "neighbour_list");
}

void check_time_step(double h, const std::string& source) {
  if (h < kMinTimeStep || h > kMaxTimeStep)
    throw SceneError(source, "parameters.time_step",
                     "time step " + number_text(h) + " s is outside [1e-9, 10] s (a step that size is a typo)");
}

void check_preset_size(const std::string& name, Index n, bool overrides, double max_memory_gib) {
  if (n < 4 || n > kMaxPresetParticles) return;  // make_preset's own error
  const std::optional<PresetSize> size = sized_preset_size(name, n);
  if (!size) return;  // not a sized preset: make_preset's own error
  // The least any run of it is estimated to need: an explicit integrator, no repulsion.
  const std::uint64_t least = estimated_run_bytes(std::uint64_t(size->particles), std::uint64_t(size->springs),
                                                  std::uint64_t(size->triangles), false, IntegratorKind::verlet);
  const std::uint64_t need = least * (overrides ? 2 : 1), have = memory_limit_bytes(max_memory_gib);
  if (need > have)
    throw SceneError("preset " + name, "",
                     "--n " + std::to_string(n) + " makes " + std::to_string(size->particles) + " particles, " +
                         std::to_string(size->springs) + " springs and " + std::to_string(size->triangles) +
                         " triangles, which need at least " + gib(double(need), 3) + " GiB" +
                         (overrides ? " with --set (the preset goes through its scene file)" : "") +
                         " whatever the integrator, more than the " + gib(double(have), 3) +
                         (max_memory_gib > 0 ? " GiB of --max-memory" : " GiB available") +
                         "; refused before building it");
}

void check_run_size(const Scene& scene, IntegratorKind integrator, std::int64_t steps, double max_memory_gib,
                    const std::string& source, int copies) {
  check_time_step(scene.params.time_step, source);
  if (steps > kMaxSteps) throw SceneError(source, "", std::to_string(steps) + " steps: more than 10^12");
  const std::uint64_t need = estimated_run_bytes(scene, integrator) * std::uint64_t(copies);
  const std::uint64_t have = memory_limit_bytes(max_memory_gib);
  if (need > have)
    throw SceneError(source, "",
                     std::to_string(scene.particles.size()) + " particles, " + std::to_string(scene.springs.size()) +
                         " springs and " + std::to_string(scene.triangles.size()) + " triangles need about " +
                         measured(double(need) / double(1 << 30), 3) + " GiB with " +
                         std::string(to_string(integrator)) + ", more than the " +
                         measured(double(have) / double(1 << 30), 3) +
                         (max_memory_gib > 0 ? " GiB of --max-memory" : " GiB available"));
}

std::vector<std::string> split_list(const std::string& option, const std::string& text) {
  std::vector<std::string> out;
  std::size_t begin = 0;
  while (true) {
    const std::size_t comma = text.find(',', begin);
    const std::string item = text.substr(begin, comma == std::string::npos ? std::string::npos : comma - begin);
    if (item.empty()) bad_option(option, "empty item in the list \"" + text + "\"");
    out.push_back(item);
    if (comma == std::string::npos) return out;
    begin = comma + 1;
  }
}

namespace {
// An item of an integer list: a whole number, also written as 1e5; not one: SceneError.
double list_item(const std::string& option, const std::string& item) {
  char* end = nullptr;
  const double v = std::strtod(item.c_str(), &end);  // accepts 1e5 as well as 100000
  if (end == item.c_str() || *end != '\0' || !std::isfinite(v) || v != std::floor(v))
    bad_option(option, "\"" + item + "\" is not an integer");
  return v;
}
}  // namespace

std::vector<std::int64_t> parse_int_list(const std::string& option, const std::string& text, std::int64_t min) {
  std::vector<std::int64_t> out;
  for (const std::string& item : split_list(option, text)) {
    const double v = list_item(option, item);
    if (std::abs(v) > 9e15) bad_option(option, "\"" + item + "\" is not an integer");
    if (v < double(min)) bad_option(option, "\"" + item + "\" must be >= " + std::to_string(min));
    out.push_back(std::int64_t(v));
  }
  return out;
}

std::vector<std::int64_t> parse_int_list(const std::string& option, const std::string& text, const IntRange& range) {
  std::vector<std::int64_t> out;
  for (const std::string& item : split_list(option, text)) {
    const double v = list_item(option, item);
    if (v < double(range.min) || v > double(range.max))
      bad_option(option, "\"" + item + "\" must be in " + range_text(range));
    out.push_back(std::int64_t(v));
  }
  return out;
}

std::pair<double, double> parse_dt_range(const std::string& option, const std::string& text) {
  const auto colon = text.find(':');
  if (colon == std::string::npos) bad_option(option, "expected A:B, got \"" + text + "\"");
  double a = 0, b = 0;
  try {
    std::size_t ea = 0, eb = 0;
    a = std::stod(text.substr(0, colon), &ea);
    b = std::stod(text.substr(colon + 1), &eb);
    if (ea != colon || eb != text.size() - colon - 1) throw std::invalid_argument("trailing");
  } catch (const std::exception&) {
    bad_option(option, "expected two numbers A:B, got \"" + text + "\"");
  }
  if (!(std::isfinite(a) && std::isfinite(b) && a > 0 && b > a))
    bad_option(option, "needs 0 < A < B, got \"" + text + "\"");
  return {a, b};
}

}  // namespace psys::cli
