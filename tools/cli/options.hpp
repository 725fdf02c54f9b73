// The requests the subcommands (and the Python module, python/src) are given and
// the checks of their values: every rejection is a SceneError naming the option
// (exit 2, nothing written). Free of CLI11: registering these options on the
// program's app is cli_options.hpp's.
#pragma once

#include <cstdint>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "psys/accuracy.hpp"
#include "psys/integrator.hpp"
#include "psys/presets.hpp"
#include "psys/scene_io.hpp"
#include "psys/simulation.hpp"
#include "psys/toggles.hpp"

namespace psys::cli {

[[noreturn]] inline void bad_option(const std::string& option, const std::string& what) {
  throw SceneError(option, "", what);
}

// What an empty value (`--dt ''`, `--out=`) is told.
inline constexpr const char* kEmptyValue = "empty value (give a value, or leave the option out)";

// An integer option's range [min, max]; `meaning` says what its bounds mean ("0: never").
struct IntRange {
  std::int64_t min, max;
  std::string meaning;
};
// "[0, 10^12] (0: never)": the bounds as the documentation writes them (10^12,
// 2^30, 2^31 - 1; others in full).
std::string range_text(const IntRange& range);
// `text` as an integer option's value: a whole number in decimal (an optional
// sign, then digits), in `range`. SceneError naming the option otherwise, with the
// range: for a value that is no whole number, one past 64 bits and one outside it.
std::int64_t parse_int_option(const std::string& option, const std::string& text, const IntRange& range);
// As above, but refusing only values outside `accepted` (a wider interval: what
// the option's variable can hold), still naming `range` in every message.
std::int64_t parse_int_option(const std::string& option, const std::string& text, const IntRange& range,
                              const IntRange& accepted);

// The sized presets (those that take --n), from the presets table: "jelly, gas,
// bodies" with `separator` ", ".
std::string sized_preset_names(const std::string& separator = ", ");
// The integrators' names, from the integrators table, in its order:
// "euler|symplectic-euler|..." with `separator` "|".
std::string integrator_names(const std::string& separator);

// The value of `values` whose to_string is `value`; otherwise an error listing them.
template <class E, class Values>
E parse_choice(const std::string& option, const std::string& value, const Values& values) {
  std::string list;
  for (E e : values) {
    if (to_string(e) == value) return e;
    if (!list.empty()) list += '|';
    list += to_string(e);
  }
  bad_option(option, "unknown value \"" + value + "\" (expected " + list + ")");
}

inline IntegratorKind parse_integrator_option(const std::string& option, const std::string& name) {
  return parse_choice<IntegratorKind>(option, name, kAllIntegrators);
}

// The integrator asked for, if any (SceneError naming `option` for an unknown name).
std::optional<IntegratorKind> requested_integrator(const std::string& option, const std::optional<std::string>& value);

// The scene a command works on and the changes the command line makes to it
// (psys run, psys view). SCENE itself is each command's own positional.
struct SceneArgs {
  std::string scene;
  std::optional<Index> n;
  std::optional<double> dt;
  std::vector<std::string> sets;
  // --external, --collisions, ...: the value of each row of toggle_table(), empty
  // for as the scene says.
  std::vector<std::string> toggles = std::vector<std::string>(toggle_table().size());
};
// SCENE (a preset or a scene file) with --n, --set, --dt and the toggles applied;
// SceneError naming the file or the option otherwise.
// `max_memory_gib`: --max-memory (0: the memory available), the limit of the
// scene file's read (read_input_file).
Scene load_scene_args(const SceneArgs& a, double max_memory_gib = 0.0);
bool parse_on_off(const std::string& option, const std::string& value);
// A value of toggle `t` as --NAME takes it: one of its choices, or on|off.
int parse_toggle(const std::string& option, const ToggleInfo& t, const std::string& value);
// Its values for the help: "none|center|gravity", "on|off".
std::string toggle_values_text(const ToggleInfo& t);
// Ranges of the numeric options (README, "psys run options"), checked before
// anything runs; SceneError naming the option outside them.
inline constexpr int kMaxThreads = 1024;          // --threads: [0, 1024]
inline constexpr double kMaxMemoryGiB = 1 << 20;  // --max-memory: [0, 2^20] GiB (1 PiB)
// --max-memory (or Python's max_memory): a finite number of GiB in [0, kMaxMemoryGiB].
void check_max_memory_option(const std::string& option, double gib);
// The integer options' ranges (app.cpp checks every integer option's value
// against its range as it is parsed).
inline const IntRange kThreadsRange{0, kMaxThreads, "0: all cores"};
inline const IntRange kPresetSizeRange{4, kMaxPresetParticles, ""};  // --n
inline const IntRange kReorderEveryRange{0, std::numeric_limits<int>::max(), "0: never"};
inline const IntRange kGrainRange{1, std::int64_t(1) << 30, ""};
inline const IntRange kSerialBelowRange{0, std::int64_t(1) << 40, ""};
// psys run.
inline const IntRange kRunStepsRange{0, kMaxSteps, ""};
inline const IntRange kEveryRange{0, kMaxSteps, "0: no trajectory"};
inline const IntRange kEnergyEveryRange{0, kMaxSteps, "0: first and last step only"};
inline const IntRange kCheckpointEveryRange{0, kMaxSteps, "0: only at a signal or a blow-up"};
inline const IntRange kFrameEveryRange{0, kMaxSteps, "0: every 1/30 s of simulated time"};
inline const IntRange kFpsRange{1, 240, ""};
// psys scale.
inline const IntRange kScaleStepsRange{1, kMaxSteps, ""};
inline const IntRange kWarmupRange{0, kMaxSteps, ""};
// psys accuracy.
inline const IntRange kAccuracyPointsRange{2, kAccuracyMaxPoints, ""};
inline const IntRange kAccuracyRepeatsRange{1, kAccuracyMaxRepeats, ""};
// --threads: [0, kMaxThreads] (0: all cores).
void check_threads_option(const std::string& option, std::int64_t threads);
// --newton: "auto" (kNewtonAuto) or a count in [1, 100].
int parse_newton(const std::string& option, const std::string& value);
// An integer option in [min, max]; `meaning` says what its bounds mean ("0: never").
void check_int_option(const std::string& option, std::int64_t value, std::int64_t min, std::int64_t max,
                      const std::string& meaning = "");
inline void check_int_option(const std::string& option, std::int64_t value, const IntRange& range) {
  check_int_option(option, value, range.min, range.max, range.meaning);
}
// --duration: finite, >= 0, and at most kMaxSteps steps of h (rounded); the steps.
std::int64_t duration_steps(const std::string& option, double duration, double h);
// --dt, if given: a positive finite number.
void check_dt_option(const std::optional<double>& dt);
// "WxH" with min_w <= W <= 16384 and min_h <= H <= 16384.
std::pair<int, int> parse_size(const std::string& option, const std::string& text, int min_w, int min_h);

// How the engine runs, whatever is simulated (psys run and psys scale): thread
// pinning, reordering, task sizes and the implicit step's settings. The thread
// count is each command's own (one value for run, a list for scale).
struct EngineArgs {
  bool pin_threads = false;
  int reorder_every = SimulationOptions{}.reorder_every;
  std::size_t grain = Execution{}.grain;
  std::size_t serial_below = Execution{}.serial_below;
  std::string preconditioner = "auto";
  std::string newton = "auto";
  double newton_tolerance = kDefaultNewtonTolerance;
  std::string matrix_precision = "double";
  std::string warm_start = "extrapolated";
  bool require_convergence = false;
  double max_memory_gib = 0.0;  // 0: the memory the machine has available
};
// How --preconditioner auto chooses (linear_solver.cpp), with the cost model's
// numbers (implicit.hpp): the end of the option's help.
std::string auto_preconditioner_rule();
// Checks the values (SceneError naming the option) and returns the simulation
// options they make (integrator and threads left at their defaults).
SimulationOptions engine_options(const EngineArgs& a);

// h in [kMinTimeStep, kMaxTimeStep] (check_run_size's first test): SceneError
// naming `source` and parameters.time_step otherwise.
void check_time_step(double h, const std::string& source);
// Limits, checked before a run starts: a time step below 1 ns or above 10 s,
// more than 10^12 steps, or a scene whose simulation would need more memory than
// the machine has available (an estimate from its element counts and the
// integrator) are refused with SceneError naming `source`. `max_memory_gib` > 0
// replaces what the machine has available (--max-memory). `copies`: how many
// such simulations the caller holds at once (the viewer keeps one to reset to).
void check_run_size(const Scene& scene, IntegratorKind integrator, std::int64_t steps, double max_memory_gib,
                    const std::string& source, int copies = 1);
// A scene packed too densely for the repulsion's pair sweep (TooManyPairs) is
// bad input: SceneError naming `source` (and `where`). `x`: the positions the
// sweep starts from (default: the particles'; a checkpoint's neighbour list's).
void refuse_too_dense(const Scene& scene, const std::string& source, const std::vector<Vec2>* x = nullptr,
                      const std::string& where = "");
// A resumed run skips the first sweep: the same guard on what its first step will
// sweep, the positions and (if the checkpoint has one) the neighbour list's build
// positions `list_x`. Nothing to check with the repulsion off.
void refuse_too_dense_resumed(const Scene& scene, const std::vector<Vec2>& list_x, const std::string& source);
// Bytes a simulation of this scene holds while it runs, roughly (at least).
std::uint64_t estimated_run_bytes(const Scene& scene, IntegratorKind integrator);
// The same from the element counts (a scene not built yet).
std::uint64_t estimated_run_bytes(std::uint64_t particles, std::uint64_t springs, std::uint64_t triangles,
                                  bool repulsion, IntegratorKind integrator);
// A sized preset at size `n` (--n) is refused before it is built (SceneError
// naming the preset) if the least a run of it is estimated to need (an explicit
// integrator, no repulsion; more than building it takes) is more than the memory
// limit; with `overrides` (--set), twice that, since the preset then goes
// through its scene text, about as large again. check_run_size checks the built
// scene with its integrator after.
void check_preset_size(const std::string& name, Index n, bool overrides, double max_memory_gib);
// MemAvailable of /proc/meminfo, or the physical memory where that is missing.
std::uint64_t available_memory_bytes();

// --max-memory in bytes if given (> 0), else available_memory_bytes().
std::uint64_t memory_limit_bytes(double max_memory_gib);

// Reading an input peaks at least at this many times its size: a scene file holds
// its text and a JSON tree at least as large (check_scene_parse_size then
// estimates the real peak from the text), a checkpoint its bytes, the scene and
// state decoded from them and the simulation's copy (measured: README, "Limits").
inline constexpr double kSceneReadFactor = 2.0;
inline constexpr double kCheckpointReadFactor = 3.0;
// Reads a scene file or a checkpoint (`what`, for the messages) whole. Refused
// with SceneError naming the path and the reason: a path that cannot be read (no
// such file, permission denied, ...), a directory, anything but a regular file, a
// pipe or a character device, a regular file whose size times `peak_factor`
// exceeds the memory limit (memory_limit_bytes), and a stream that gives more
// than that limit / `peak_factor` bytes (a pipe, /dev/zero): it is read in chunks
// and stopped there, never read without end. What `what` names decides what the
// first bytes must be, so that what cannot be one is refused after them, not at
// the limit: a "checkpoint" starts with its header (kCheckpointMagic, this
// version and byte order; a length that fits the limit, and a stream ends
// there), a "scene file" with '{' (after a UTF-8 byte-order mark and blanks,
// which the parser skips).
std::string read_input_file(const std::string& path, const std::string& what, double max_memory_gib,
                            double peak_factor);
// A scene text whose parse would peak above the memory limit (scene_parse_bytes)
// is refused before it is parsed: SceneError naming `source`.
void check_scene_parse_size(std::string_view text, const std::string& source, double max_memory_gib);
// Whether `path` names something on disk (or something that exists but cannot be
// examined): SCENE is then a file, not a preset name.
bool names_a_file(const std::string& path);

// "A:B", a range of time steps (--dt-range of psys stability and psys accuracy):
// two finite numbers with 0 < A < B; SceneError naming `option` otherwise.
std::pair<double, double> parse_dt_range(const std::string& option, const std::string& text);

// "a,b,c" -> {"a", "b", "c"}; empty items are an error.
std::vector<std::string> split_list(const std::string& option, const std::string& text);
// "1000,1e4,100000" -> integers >= `min`, each an exact integer.
std::vector<std::int64_t> parse_int_list(const std::string& option, const std::string& text, std::int64_t min);
// The same, each in `range` (SceneError naming the option and the range otherwise).
std::vector<std::int64_t> parse_int_list(const std::string& option, const std::string& text, const IntRange& range);

}  // namespace psys::cli
