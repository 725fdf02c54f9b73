// Reports of a Profiler (psys/profile.hpp): the phase table printed by
// `psys run --profile`, its summary.json form, and the Chrome / Perfetto
// trace-event file of `--trace FILE`.
#pragma once

#include <array>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <ostream>
#include <string>

#include "psys/profile.hpp"
#include "psys/simulation.hpp"

namespace psys::cli {

// What the phases are measured against: the wall time of the timed loop and the
// number of steps it took.
struct ProfiledRun {
  double wall_seconds = 0.0;
  std::int64_t steps = 0;
};

// One run of `psys scale` (and `psys.scale`): `warmup` untimed steps, then
// `steps` steps timed with the phase profiler. `after_step` is called after
// every step, warm-up included (progress, signals). A blow-up ends the run with
// its description as the status.
struct TimedRun {
  Index particles = 0;
  int threads = 0;
  std::int64_t steps = 0;
  double wall = 0.0;  // of the timed steps
  double cg_per_step = 0.0;
  std::string status = "ok";
  std::array<double, kPhaseCount> seconds{};
};
TimedRun time_steps(Scene scene, const SimulationOptions& opts, std::int64_t warmup, std::int64_t steps,
                    const std::function<void(const Simulation&)>& after_step);

// {"wall_seconds", "steps", "step_seconds", "unattributed_seconds",
//  "phases": {"force/spring": {"seconds", "per_step_seconds", "share", "calls"}, ...}}
// with every phase that was entered, in Phase order; share = seconds / wall;
// calls = timed intervals (force/spring and force/area have two per evaluation:
// the element stage and the gather).
nlohmann::ordered_json profile_json(const Profiler& p, const ProfiledRun& run);

// The same as a table, largest phase first.
void print_profile_table(std::ostream& out, const Profiler& p, const ProfiledRun& run);

// The trace as Chrome trace-event JSON ("X" complete events on one track, times in
// microseconds; metadata goes to "otherData"), written atomically.
void write_chrome_trace(const std::filesystem::path& path, const Profiler& p, const nlohmann::ordered_json& metadata);

}  // namespace psys::cli
