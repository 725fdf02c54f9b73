// The work-precision study: what each integrator costs to reach a given accuracy
// on a scene. For each integrator and each step h of a log-spaced range, one run
// to time T; its error at T against a reference, its cost, and per integrator
// the order the errors show.
//
// The study decides which runs it needs and computes from their results; it runs
// nothing itself, so that each front-end runs them its own way (psys accuracy one
// after another with a progress line, psys.accuracy through psys.sweep, a Dask
// client spreading them):
//
//   AccuracyStudy study(settings, initial_positions);
//   while (!study.done()) {
//     std::vector<AccuracyRun> runs = study.next_runs();  // independent of each other
//     std::vector<AccuracyResult> results = ...;           // one per run, in that order
//     study.add_results(std::move(results));
//   }
//   study.rows();
//
// Every figure but the timing is a function of the runs' states, and those are
// the same for any thread count (the engine's determinism), so the rows are too.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <variant>
#include <vector>

#include "psys/integrator.hpp"
#include "psys/math.hpp"

namespace psys {

// Limits of the settings (psys accuracy's options), and the default reference's
// refinement bounds: it starts at a quarter of the smallest step tested and half
// that, and halves no further than kAccuracyMaxHalvings times that first step, nor
// to a run of more than kAccuracyMaxReferenceSteps steps or a step below
// kMinTimeStep.
inline constexpr int kAccuracyMaxPoints = 100, kAccuracyMaxRepeats = 100;
inline constexpr int kAccuracyMaxHalvings = 12;
inline constexpr std::int64_t kAccuracyMaxReferenceSteps = std::int64_t(1) << 23;

struct AccuracySettings {
  std::vector<IntegratorKind> integrators;  // studied, in this order (none: every one, the table's order)
  double dt_min = 1e-4, dt_max = 1e-2;      // the steps' range [s], 0 < dt_min < dt_max
  int points = 5;                           // log-spaced steps in it, both ends included (>= 2)
  double duration = 1.0;                    // T: every run's simulated time [s]
  int repeats = 1;                          // timed runs of each (integrator, step); the median is reported
  // The default reference's refinement stops at these bounds (AccuracyReference::capped).
  int max_halvings = kAccuracyMaxHalvings;
  std::int64_t max_reference_steps = kAccuracyMaxReferenceSteps;
};

// Throws std::invalid_argument naming what is wrong: no integrator twice, a range
// 0 < dt_min < dt_max with finite ends, 2 <= points <= kAccuracyMaxPoints,
// duration > 0 and finite, 1 <= repeats <= kAccuracyMaxRepeats.
void check_accuracy_settings(const AccuracySettings& s);

// One run the study needs: `integrator` for `steps` steps of h = T / steps.
struct AccuracyRun {
  IntegratorKind integrator = IntegratorKind::rk4;
  double h = 0.0;
  std::int64_t steps = 0;
  bool reference = false;  // a run of the reference's refinement (not a row)
};

// What a run gave.
struct AccuracyResult {
  std::vector<Vec2> x;        // positions at T, by increasing particle id (empty after a blow-up)
  double energy = 0.0;        // total energy at T [J]
  bool blew_up = false;       // stopped before T (a blow-up, or a state too dense to sweep)
  double wall_seconds = 0.0;  // of the step loop
  std::int64_t force_evaluations = 0, jacobian_evaluations = 0, cg_iterations = 0;
};

// The reference the errors are measured against.
struct AccuracyReference {
  std::string source;  // the integrator's name, or the file it was read from
  bool from_file = false;
  // The default reference: the run used (at `dt`, `steps` steps) and its error
  // estimate, the max position difference between it and the run at twice its
  // step; refinement stops once that is below `target` (1% of the smallest error
  // measured), or at the bounds of the settings (`capped`).
  double dt = 0.0;
  std::int64_t steps = 0;
  double error_estimate = 0.0;
  double target = 0.0;  // NaN: no stable run with an error to compare with (one halving done)
  bool capped = false;
  int runs = 0;
  std::vector<Vec2> x;  // positions at T by increasing id
  double energy = 0.0;  // total energy at T [J]
};

// One row per (integrator, step). The errors are NaN for a run that blew up.
struct AccuracyRow {
  IntegratorKind integrator = IntegratorKind::rk4;
  double dt_requested = 0.0;  // the log-spaced step
  double dt = 0.0;            // the step used: T / steps, steps = round(T / dt_requested)
  std::int64_t steps = 0;
  bool stable = false;        // reached T without a blow-up
  double max_error = 0.0;     // max over particles of |x - x_ref| at T [m]
  double rms_error = 0.0;     // RMS over particles of |x - x_ref| [m]
  double energy_error = 0.0;  // |E - E_ref| at T [J]
  bool in_fit = false;        // used for the observed order (stable, above round-off, below 10% of the size)
  double wall_per_simulated_second = 0.0;  // median over the repeats of wall seconds / T
  std::int64_t force_evaluations = 0, jacobian_evaluations = 0, cg_iterations = 0;
  double observed_order = 0.0;  // the integrator's fitted order (NaN: fewer than two points in the fit)
};

// The cheapest run that reaches an error level.
struct AccuracyCheapest {
  double level = 0.0;              // max position error at most this [m]
  std::optional<std::size_t> row;  // into rows(); none: no run reached it
};

class AccuracyStudy {
 public:
  // `initial_x`: the scene's positions at t = 0 by increasing id (the particle
  // count, and the scene's size: the larger side of their bounding box, else the
  // largest |x|, else 1 m). `reference`: given (from a file: source, x by id and
  // energy; from_file is set), or none for the default. Throws
  // std::invalid_argument for bad settings (check_accuracy_settings) or a
  // reference with another particle count.
  AccuracyStudy(AccuracySettings settings, std::span<const Vec2> initial_x,
                std::optional<AccuracyReference> reference = std::nullopt);

  // The runs needed next (independent: any order, at once); empty once done().
  // The tested runs come first, each (integrator, step) `repeats` times in a row;
  // then the default reference's refinement, two runs and then one at a time.
  std::vector<AccuracyRun> next_runs() const;
  // The results of next_runs(), in its order. Throws std::invalid_argument for a
  // count that does not match or positions of another particle count. A
  // reference run that blows up restarts the refinement's pairs at the next
  // halving; std::runtime_error if every reference run blew up down to the bound
  // (no reference: the study cannot go on).
  void add_results(std::vector<AccuracyResult> results);
  bool done() const;

  const AccuracySettings& settings() const { return settings_; }
  // The integrator of the default reference: the highest order in the table
  // (the first of those).
  static IntegratorKind reference_integrator();
  double scene_size() const { return size_; }
  // Errors at most this (1e-12 of the size) are round-off: not fitted.
  double round_off() const { return 1e-12 * size_; }
  // Once done():
  const AccuracyReference& reference() const { return reference_; }
  // By integrator (the settings' order), then step (increasing).
  const std::vector<AccuracyRow>& rows() const { return rows_; }
  // The cheapest run (the least wall time per simulated second) among the
  // stable rows with a max error at most each level.
  std::vector<AccuracyCheapest> cheapest(std::span<const double> levels) const;

 private:
  void compute_rows();
  // The smallest max error of the stable tested runs above round-off, against x_ref.
  double smallest_error(const std::vector<Vec2>& x_ref) const;

  AccuracySettings settings_;
  std::size_t particles_ = 0;
  double size_ = 1.0;
  struct Tested {
    AccuracyRun run;
    double dt_requested = 0.0;
    AccuracyResult result;  // the first repeat's
    std::vector<double> walls;
  };
  std::vector<Tested> tested_;
  bool tested_done_ = false;
  bool have_reference_ = false;
  AccuracyReference reference_;
  std::optional<AccuracyResult> previous_;  // the reference refinement's last run
  std::int64_t next_reference_steps_ = 0;   // 0: the first pair is next
  std::int64_t first_reference_steps_ = 0;  // the refinement's first (coarsest) run
  std::vector<AccuracyRow> rows_;
};

// The CSV's columns and a row's cells (accuracy.csv; psys.accuracy's dicts have
// the same keys and values). A cell is empty (NaN errors of a blow-up, no
// estimate for a file reference), a whole number, a number or text.
using AccuracyCell = std::variant<std::monostate, std::int64_t, double, std::string>;
std::span<const std::string_view> accuracy_columns();
std::vector<AccuracyCell> accuracy_cells(const AccuracyStudy& study, const AccuracyRow& row);
// The timing columns (differ between runs; the rest is deterministic).
bool is_accuracy_timing_column(std::string_view column);
// accuracy.csv: the header and a row per rows(), numbers at full precision (%.17g).
std::string accuracy_csv(const AccuracyStudy& study);

}  // namespace psys
