// The stability study of the report as code: does a fixed-length run at step h
// stay stable, and what is the largest stable h of an integrator on a scene.
//
// "Stable" (StabilityCriterion): the run reaches `duration` without a blow-up
// (non-finite or escaped particle, a pair sweep refused), and its total energy
// never rises above E0 + max_growth |E0| and ends at most E0 + end_growth |E0|.
// The bounds scale with |E0|, so they depend on where the potential's zero is
// (gravity's is y = 0): a scene with E0 near 0 needs its own bounds.
// A damped scene loses energy when it is integrated stably, so the defaults (50%
// transient, 1% at the end) separate the two cleanly; an undamped one keeps it
// only up to the method's bounded oscillation (Verlet: E_max / E0 up to
// 1 / (1 - (omega h)^2 / 4)), so looser bounds are its criterion.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "psys/integrator.hpp"
#include "psys/scene.hpp"
#include "psys/simulation.hpp"

namespace psys {

struct StabilityCriterion {
  double duration = 2.0;     // simulated time of every run [s]
  double max_growth = 0.5;   // E_max <= E0 + max_growth |E0|
  double end_growth = 0.01;  // E_end <= E0 + end_growth |E0|
};

struct StabilityRun {
  double h = 0.0;
  bool finished = false;   // no blow-up over the duration
  std::int64_t steps = 0;  // steps taken
  double E0 = 0.0, E_end = 0.0, E_max = 0.0;
  bool stable = false;  // finished and within the energy bounds
  std::string why;      // why it is not stable ("" if it is)
  // (time, total energy) after every step, when asked for.
  std::vector<std::pair<double, double>> energy;
};

// Sees a run as it goes: (h, steps taken, steps of the run, simulated time),
// once with 0 steps taken before the first step and then after every step (a
// progress display; psys stability).
using StabilityStepObserver = std::function<void(double h, std::int64_t done, std::int64_t steps, double time)>;

// One run of `scene` at step h (the scene's time_step is replaced). `options`
// gives everything but the step (threads, implicit settings); its integrator is
// replaced by `kind`. `on_step` (optional) sees every step.
StabilityRun run_for_stability(const Scene& scene, IntegratorKind kind, double h, const StabilityCriterion& criterion,
                               SimulationOptions options = {}, bool record_energy = false,
                               const StabilityStepObserver& on_step = {});

struct StabilityLimit {
  enum class Bracket { found, stable_at_top, unstable_at_bottom };
  Bracket bracket = Bracket::found;
  double stable_h = 0.0;    // the largest h found stable (0 if unstable at the bottom)
  double unstable_h = 0.0;  // the smallest h found unstable (0 if stable at the top)
  int runs = 0;
  StabilityRun at_stable, at_unstable;  // the runs at stable_h and unstable_h (energy not recorded)
};

// The largest stable step in [lo, hi], by bisection on a log scale until
// unstable_h / stable_h <= ratio. Stability is assumed to hold below the limit and
// fail above it (true of the methods here on these scenes; a scene where it is not
// monotone gives one of its limits). `progress` (optional) sees every run as it
// ends, `on_step` (optional) every step of every run.
// Throws std::invalid_argument unless 0 < lo < hi and ratio > kMinBisectionRatio
// (closer to 1, the bisection would not end).
inline constexpr double kMinBisectionRatio = 1.0 + 1e-9;
StabilityLimit find_stability_limit(const Scene& scene, IntegratorKind kind, double lo, double hi,
                                    const StabilityCriterion& criterion, double ratio = 1.01,
                                    SimulationOptions options = {},
                                    const std::function<void(const StabilityRun&)>& progress = {},
                                    const StabilityStepObserver& on_step = {});
// The most runs find_stability_limit makes for these bounds: the two ends and
// the bisection's midpoints (fewer when a bracket ends at an end).
int max_stability_runs(double lo, double hi, double ratio);

}  // namespace psys
