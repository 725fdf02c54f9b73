// What a run says at its end: summary.json's fields (psys run writes them,
// psys.run returns them), and psys run's closing line and exit code.
#pragma once

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "cli/run_loop.hpp"
#include "psys/profile.hpp"
#include "psys/simulation.hpp"

namespace psys::cli {

// A finished run, as summary.json describes it.
struct RunSummary {
  std::string source;  // the scene argument (or the resumed run's)
  IntegratorSource integrator_source = IntegratorSource::default_integrator;
  double dt = 0.0;
  std::int64_t steps_requested = 0;
  std::int64_t first_step = 0;        // the step the run started from (a resume: the checkpoint's)
  double wall_seconds = 0.0;          // of the step loop
  const Profiler* profile = nullptr;  // with --profile: its phases go into "profile"
  EnergyBreakdown initial_energy, final_energy;
  std::optional<BlowUp> blow_up;
  // psys run's files (null or empty: left out; psys.run has none of them).
  nlohmann::ordered_json resumed_from, frames;
  std::string checkpoint, output_error;
  int signal = 0;  // the signal that stopped the run (0: none)
};

// The steps the loop's wall time covers: those from the run's first step (a
// resume's checkpoint) on, and the one that blew up (its time is in the wall and
// the phases too, not in steps_taken()). What seconds_per_step and the profile's
// per-step times divide by.
inline std::int64_t steps_timed(const Simulation& sim, const RunSummary& r) {
  return sim.steps_taken() - r.first_step + (r.blow_up ? 1 : 0);
}

// summary.json's fields, in its order.
nlohmann::ordered_json summary_json(const Simulation& sim, const RunSummary& r);
// summary.json's "neighbour_lists": {"builds", "steps_per_list": {"mean", "min", "max", "lists"}},
// and the line --profile prints under its table.
nlohmann::ordered_json neighbour_lists_json(const NeighbourListSummary& l);
std::string describe(const NeighbourListSummary& l);

// After the loop: the --trace file, from `profiler` (it traced the run); throws
// std::runtime_error naming the file if it cannot be written (an output error).
// `memory_bound`: the profiler's event limit came from the memory limit (the
// warning of a truncated trace says so).
void write_trace(const Simulation& sim, const RunSummary& r, const Profiler& profiler, const std::string& trace,
                 bool memory_bound);
// The --profile table on stdout, from `profiler` (null: not asked for).
void print_profile_report(const Simulation& sim, const RunSummary& r, const Profiler* profiler);

// SIGINT or SIGTERM.
const char* signal_name(int signal);

// psys run's closing line on stderr and its exit code: an output error, a
// signal, a blow-up, or (unless `quiet`) what ran and what it wrote.
struct RunEnd {
  std::int64_t steps = 0;         // the run's end
  std::filesystem::path out_dir;  // empty: no --out
  std::string stop_checkpoint;    // the checkpoint left by an early stop (empty: none)
  bool quiet = false;
  // After an output error that stopped the run: the last checkpoint it wrote, to
  // resume from (empty: none), and its step.
  std::string resume_checkpoint;
  std::int64_t resume_step = 0;
};
int close_run(const Simulation& sim, const RunSummary& r, const RunEnd& end);

}  // namespace psys::cli
