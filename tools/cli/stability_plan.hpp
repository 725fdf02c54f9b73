// psys stability's study, checked whole: what the command line
// (stability_command.cpp) and Python's psys.stability both build from their
// options, so that every option is checked in one place, in one order, with one
// message; the study's runs, with what a front-end shows of them as hooks; and
// what both report (stability.csv's rows, energy.csv, the table).
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "cli/options.hpp"
#include "psys/stability.hpp"

namespace psys::cli {

// What a front-end asks for, as its options spell it.
struct StabilityRequest {
  std::string scene;  // a preset name or a scene file
  std::optional<Index> n;
  std::string integrators = integrator_names(",");  // comma-separated; every one, in the table's order
  std::string dt_range = "1e-5:0.1";                // A:B
  double duration = StabilityCriterion{}.duration;
  double max_growth = StabilityCriterion{}.max_growth;
  double end_growth = StabilityCriterion{}.end_growth;
  double ratio = 1.01;
  std::optional<double> plot_dt;  // none: shared_step's choice
  ParameterOverrides overrides;   // Python's set={name: value}; the plan checks the values
  std::vector<std::string> sets;  // KEY=VALUE (--set), parsed after them
  int threads = 1;
};

// The request checked, the scene loaded.
struct StabilityPlan {
  std::vector<IntegratorKind> integrators;
  double lo = 0, hi = 0;  // --dt-range
  double ratio = 0;
  std::optional<double> plot_dt;
  Scene scene;
  StabilityCriterion criterion;
  SimulationOptions options;
};

// Every check (SceneError naming the option, or the scene), the scene loaded
// and refused if packed too densely for the pair sweep, before anything runs.
StabilityPlan plan_stability(const StabilityRequest& r);

// What the study found: each integrator's limit, and its run at the shared step
// (its energy recorded).
struct StabilityResults {
  std::vector<StabilityLimit> limits;
  double shared = 0;
  std::vector<StabilityRun> at_shared;
};

// Where the study is, for a progress display: a run of integrators[integrator]
// starting, a bisection's or the one at the shared step.
struct StabilityProgress {
  std::size_t integrator = 0;
  bool shared = false;  // the run at the shared step
  // This run's number (from 1) of at most `total_runs`: every bisection's bound
  // (lowered as each bisection ends), then one run per integrator at the shared
  // step.
  std::int64_t run = 0, total_runs = 0;
  double h = 0;
  std::int64_t steps = 0;  // of this run
};

// What a front-end does while the study runs. Every hook has a default that
// does nothing; a hook may throw to stop the study (Python's Ctrl-C).
class StabilityHooks {
 public:
  virtual ~StabilityHooks() = default;
  // integrators[i]'s bisection starts.
  virtual void bisection_started(std::size_t i) { (void)i; }
  // A run starts (before its first step).
  virtual void run_started(const StabilityProgress& p) { (void)p; }
  // After every step of a run, and once before its first (`done` 0): `done`
  // steps taken, at simulated time `time`.
  virtual void stepped(std::int64_t done, double time) { (void)done, (void)time; }
  // A run of integrators[i]'s bisection ended.
  virtual void bisection_run(std::size_t i, const StabilityRun& run) { (void)i, (void)run; }
  // integrators[i]'s bisection ended: its limit.
  virtual void bisection_done(std::size_t i, const StabilityLimit& limit) { (void)i, (void)limit; }
};

// The study: each integrator's bisection in turn, then every integrator's run at
// the shared step.
StabilityResults run_stability(const StabilityPlan& p, StabilityHooks& hooks);

// The shared step of the energy series: --plot-dt if given, else the largest
// stable step of the explicit methods (where the others fail and the implicit
// one is well inside its range); with only implicit ones, theirs; with none
// stable, the bottom of the range.
double shared_step(const StabilityPlan& p, const std::vector<StabilityLimit>& limits);

// A limit's bracket as stability.csv and the table say it: "found", "stable at
// the top of the range", "unstable at the bottom of the range".
std::string bracket_text(const StabilityLimit& limit);

// stability.csv's columns, and integrators[i]'s row as cells in their order (an
// empty cell: none): the energies are those of the run at the largest stable
// step (none if there is none).
using StabilityCell = AccuracyCell;  // empty, an integer, a number or text
const std::vector<std::string>& stability_columns();
std::vector<StabilityCell> stability_row(const StabilityPlan& p, const StabilityResults& r, std::size_t i);

// energy.csv's points of integrators[i] at the shared step: (0, E0), then
// (time, total energy) after every step.
std::vector<std::pair<double, double>> shared_energy(const StabilityResults& r, std::size_t i);

// stability.csv: a row per integrator.
std::string limits_csv(const StabilityPlan& p, const StabilityResults& r);
// energy.csv: each integrator's energy against time at the shared step.
std::string energy_csv(const StabilityPlan& p, const StabilityResults& r);
// The table psys stability prints: a line per integrator, the integrator a run
// of the scene without --integrator takes (if the scene names one), and where
// the energy series is (`energy_path`).
std::string limits_text(const StabilityPlan& p, const StabilityResults& r, const std::string& energy_path);

}  // namespace psys::cli
