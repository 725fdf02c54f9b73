// psys scale's study, checked whole: what the command line (scale_command.cpp)
// and Python's psys.scale both build from their options, so that every option is
// checked in one place, in one order, with one message; and the rows both
// report.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "cli/options.hpp"
#include "cli/profile_report.hpp"
#include "cli/scene_source.hpp"
#include "psys/simulation.hpp"

namespace psys::cli {

// What a front-end asks for, as its options spell it.
struct ScaleRequest {
  std::string scene;                       // a sized preset
  std::string sizes;                       // particle counts, comma-separated (--n)
  std::optional<std::string> integrators;  // comma-separated; none: the preset's, else the default
  std::string threads = "0";               // thread counts, comma-separated
  std::int64_t steps = 20, warmup = 2;
  std::optional<double> dt;
  ParameterOverrides overrides;   // Python's set={name: value}; the plan checks the values
  std::vector<std::string> sets;  // KEY=VALUE (--set), parsed after them
  EngineArgs engine;
};

// The request checked: each (integrator, size, thread count) is one run, in that
// nesting order.
struct ScalePlan {
  std::string scene;
  std::vector<std::optional<IntegratorKind>> integrators;
  std::vector<std::int64_t> sizes;
  // The integrator each run takes: resolved[i][j] for integrators[i] at sizes[j]
  // (a preset's own where none was asked for).
  std::vector<std::vector<IntegratorKind>> resolved;
  std::vector<int> threads;
  std::int64_t steps = 0, warmup = 0;
  ParameterOverrides overrides;  // the request's, then time_step = dt
  SimulationOptions engine;
  double max_memory_gib = 0.0;
  std::size_t runs() const { return integrators.size() * sizes.size() * threads.size(); }
};

// Every check (SceneError naming the option, or the scene and size), with every
// size built once, before anything runs.
ScalePlan plan_scale(const ScaleRequest& r);

// One row of the study: a run and what it measured. A run that blew up keeps
// its counts and status, and its figures are NaN (they would time a broken
// simulation).
struct ScaleRow {
  std::string scene;
  IntegratorKind integrator = kDefaultIntegrator;
  std::int64_t n = 0, particles = 0, steps = 0;
  int threads = 0;
  double wall = 0.0;  // seconds of the timed steps (also of a run that blew up)
  std::string status;
  // seconds_per_step, particle_steps_per_second, seconds_per_particle_step,
  // cg_iterations_per_step
  std::vector<double> timing;
  // share_<phase> in Phase order, then share_unattributed
  std::vector<double> shares;
  bool ok() const { return status == "ok"; }
};
// The names of ScaleRow::timing and ScaleRow::shares, in their order.
const std::vector<std::string>& scale_timing_names();
const std::vector<std::string>& scale_share_names();

// The run of integrators[i] at sizes[j] on `threads` threads; `after_step` as
// time_steps'.
ScaleRow run_scale(const ScalePlan& p, std::size_t i, std::size_t j, int threads,
                   const std::function<void(const Simulation&)>& after_step);

}  // namespace psys::cli
