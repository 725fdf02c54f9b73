#include "psys/accuracy.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <tuple>

#include "psys/simulation.hpp"

namespace psys {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Max and RMS over particles of |x - y|.
std::pair<double, double> position_errors(const std::vector<Vec2>& x, const std::vector<Vec2>& y) {
  double max = 0.0, sum = 0.0;
  for (std::size_t i = 0; i < x.size(); ++i) {
    const double d = (x[i] - y[i]).norm();
    max = std::max(max, d);
    sum += d * d;
  }
  return {max, x.empty() ? 0.0 : std::sqrt(sum / double(x.size()))};
}

double median(std::vector<double> v) {
  if (v.empty()) return kNaN;
  std::sort(v.begin(), v.end());
  const std::size_t m = v.size() / 2;
  return v.size() % 2 ? v[m] : 0.5 * (v[m - 1] + v[m]);
}

std::string number(double v) {
  char text[32];
  std::snprintf(text, sizeof text, "%.17g", v);
  return text;
}

}  // namespace

void check_accuracy_settings(const AccuracySettings& s) {
  for (std::size_t i = 0; i < s.integrators.size(); ++i)
    for (std::size_t j = 0; j < i; ++j)
      if (s.integrators[i] == s.integrators[j])
        throw std::invalid_argument("integrator " + std::string(to_string(s.integrators[i])) + " is given twice");
  if (!(std::isfinite(s.dt_min) && std::isfinite(s.dt_max) && s.dt_min > 0 && s.dt_max > s.dt_min))
    throw std::invalid_argument("the range of steps needs 0 < A < B, got " + number(s.dt_min) + ":" + number(s.dt_max));
  if (s.points < 2 || s.points > kAccuracyMaxPoints)
    throw std::invalid_argument("points must be in [2, " + std::to_string(kAccuracyMaxPoints) + "], got " +
                                std::to_string(s.points));
  if (!(std::isfinite(s.duration) && s.duration > 0))
    throw std::invalid_argument("the duration must be a positive number of seconds, got " + number(s.duration));
  if (s.repeats < 1 || s.repeats > kAccuracyMaxRepeats)
    throw std::invalid_argument("repeats must be in [1, " + std::to_string(kAccuracyMaxRepeats) + "], got " +
                                std::to_string(s.repeats));
}

IntegratorKind AccuracyStudy::reference_integrator() {
  const IntegratorInfo* best = &integrators().front();
  for (const IntegratorInfo& i : integrators())
    if (i.order > best->order) best = &i;
  return best->kind;
}

AccuracyStudy::AccuracyStudy(AccuracySettings settings, std::span<const Vec2> initial_x,
                             std::optional<AccuracyReference> reference)
    : settings_(std::move(settings)), particles_(initial_x.size()) {
  if (settings_.integrators.empty())
    settings_.integrators.assign(std::begin(kAllIntegrators), std::end(kAllIntegrators));
  check_accuracy_settings(settings_);
  // The size errors are compared with: the larger side of the bounding box.
  if (!initial_x.empty()) {
    Vec2 lo = initial_x[0], hi = initial_x[0];
    double far = 0.0;
    for (const Vec2& x : initial_x) {
      lo = lo.cwiseMin(x);
      hi = hi.cwiseMax(x);
      far = std::max(far, x.norm());
    }
    size_ = (hi - lo).maxCoeff();
    if (!(size_ > 0)) size_ = far;
    if (!(size_ > 0 && std::isfinite(size_))) size_ = 1.0;
  }
  if (reference) {
    if (reference->x.size() != particles_)
      throw std::invalid_argument(reference->source + ": has " + std::to_string(reference->x.size()) +
                                  " particles, the scene " + std::to_string(particles_));
    reference_ = std::move(*reference);
    reference_.from_file = true;
    reference_.dt = kNaN;
    reference_.error_estimate = kNaN;
    reference_.target = kNaN;
    have_reference_ = true;
  }
  // The tested runs: each step rounded to a whole number of steps in T; steps
  // that round to the same count are run once.
  const double T = settings_.duration;
  for (IntegratorKind k : settings_.integrators) {
    std::int64_t last = -1;
    for (int i = 0; i < settings_.points; ++i) {
      const double requested =
          i == 0 ? settings_.dt_min
          : i == settings_.points - 1
              ? settings_.dt_max
              : settings_.dt_min * std::pow(settings_.dt_max / settings_.dt_min, double(i) / (settings_.points - 1));
      const std::int64_t steps = std::max<std::int64_t>(1, std::llround(T / requested));
      if (steps == last) continue;
      last = steps;
      Tested t;
      t.run = AccuracyRun{k, T / double(steps), steps, false};
      t.dt_requested = requested;
      tested_.push_back(std::move(t));
    }
  }
}

std::vector<AccuracyRun> AccuracyStudy::next_runs() const {
  std::vector<AccuracyRun> runs;
  if (done()) return runs;
  if (!tested_done_) {
    for (const Tested& t : tested_)
      for (int r = 0; r < settings_.repeats; ++r) runs.push_back(t.run);
    return runs;
  }
  const IntegratorKind k = reference_integrator();
  const double T = settings_.duration;
  auto run = [&](std::int64_t steps) { return AccuracyRun{k, T / double(steps), steps, true}; };
  if (next_reference_steps_ == 0) {
    // A step well below the smallest tested: a quarter of it, and half that.
    std::int64_t most = 1;
    for (const Tested& t : tested_) most = std::max(most, t.run.steps);
    runs.push_back(run(4 * most));
    runs.push_back(run(8 * most));
  } else {
    runs.push_back(run(next_reference_steps_));
  }
  return runs;
}

bool AccuracyStudy::done() const { return tested_done_ && have_reference_; }

double AccuracyStudy::smallest_error(const std::vector<Vec2>& x_ref) const {
  double smallest = kNaN;
  for (const Tested& t : tested_) {
    if (t.result.blew_up) continue;
    const double e = position_errors(t.result.x, x_ref).first;
    if (e > round_off() && !(e >= smallest)) smallest = e;
  }
  return smallest;
}

void AccuracyStudy::add_results(std::vector<AccuracyResult> results) {
  const std::vector<AccuracyRun> runs = next_runs();
  if (runs.empty()) throw std::invalid_argument("add_results: the study needs no more runs");
  if (results.size() != runs.size())
    throw std::invalid_argument("add_results: " + std::to_string(results.size()) + " results for " +
                                std::to_string(runs.size()) + " runs");
  for (const AccuracyResult& r : results)
    if (!r.blew_up && r.x.size() != particles_)
      throw std::invalid_argument("add_results: a result has " + std::to_string(r.x.size()) + " positions, the scene " +
                                  std::to_string(particles_) + " particles");
  if (!tested_done_) {
    std::size_t i = 0;
    for (Tested& t : tested_)
      for (int r = 0; r < settings_.repeats; ++r, ++i) {
        t.walls.push_back(results[i].wall_seconds);
        if (r == 0) t.result = std::move(results[i]);
      }
    tested_done_ = true;
    if (have_reference_) compute_rows();
    return;
  }
  // The default reference's refinement: each run against the one at twice its
  // step. A run that blew up (too large a step for a stiff scene) starts the
  // pairs again at the next halving.
  if (next_reference_steps_ == 0) first_reference_steps_ = runs.front().steps;
  reference_.runs += int(results.size());
  for (std::size_t i = 0; i < results.size(); ++i) {
    const AccuracyRun& run = runs[i];
    AccuracyResult& r = results[i];
    if (r.blew_up) {
      previous_.reset();
    } else {
      if (previous_) {
        reference_.source = std::string(to_string(run.integrator));
        reference_.dt = run.h;
        reference_.steps = run.steps;
        reference_.error_estimate = position_errors(r.x, previous_->x).first;
        const double smallest = smallest_error(r.x);
        reference_.target = 0.01 * smallest;
        reference_.x = r.x;
        reference_.energy = r.energy;
        if (std::isnan(smallest) || reference_.error_estimate < reference_.target) {
          reference_.capped = false;
          have_reference_ = true;
          compute_rows();
          return;
        }
      }
      previous_ = std::move(r);
    }
    if (i + 1 < results.size()) continue;
    // The bounds: at most max_halvings halvings of the first step, no run of more
    // than max_reference_steps steps, no step below the least a run may take.
    const bool at_bound = run.steps >= first_reference_steps_ * (std::int64_t(1) << settings_.max_halvings) ||
                          2 * run.steps > settings_.max_reference_steps || run.h / 2 < kMinTimeStep;
    if (!at_bound) break;
    if (reference_.steps == 0)
      throw std::runtime_error("the reference runs (" + std::string(to_string(run.integrator)) +
                               ") blew up at every step tried, down to h = " + number(run.h) +
                               " s: no reference to measure errors against (give one with a reference file)");
    reference_.capped = true;
    have_reference_ = true;
    compute_rows();
    return;
  }
  next_reference_steps_ = 2 * runs.back().steps;
}

void AccuracyStudy::compute_rows() {
  rows_.clear();
  const double T = settings_.duration;
  for (const Tested& t : tested_) {
    AccuracyRow r;
    r.integrator = t.run.integrator;
    r.dt_requested = t.dt_requested;
    r.dt = t.run.h;
    r.steps = t.run.steps;
    r.stable = !t.result.blew_up;
    if (r.stable) {
      std::tie(r.max_error, r.rms_error) = position_errors(t.result.x, reference_.x);
      r.energy_error = std::abs(t.result.energy - reference_.energy);
      r.in_fit = r.max_error > round_off() && r.max_error < 0.1 * size_ && std::isfinite(r.max_error);
    } else {
      r.max_error = r.rms_error = r.energy_error = kNaN;
    }
    std::vector<double> per_second;
    for (double w : t.walls) per_second.push_back(w / T);
    r.wall_per_simulated_second = median(per_second);
    r.force_evaluations = t.result.force_evaluations;
    r.jacobian_evaluations = t.result.jacobian_evaluations;
    r.cg_iterations = t.result.cg_iterations;
    rows_.push_back(r);
  }
  // The observed order: the least-squares slope of log(max error) against log(h).
  for (IntegratorKind k : settings_.integrators) {
    double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
    for (const AccuracyRow& r : rows_)
      if (r.integrator == k && r.in_fit) {
        const double x = std::log(r.dt), y = std::log(r.max_error);
        n += 1;
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
      }
    const double d = n * sxx - sx * sx;
    const double slope = n >= 2 && d > 0 ? (n * sxy - sx * sy) / d : kNaN;
    for (AccuracyRow& r : rows_)
      if (r.integrator == k) r.observed_order = slope;
  }
}

std::vector<AccuracyCheapest> AccuracyStudy::cheapest(std::span<const double> levels) const {
  std::vector<AccuracyCheapest> out;
  for (double level : levels) {
    AccuracyCheapest c{level, std::nullopt};
    for (std::size_t i = 0; i < rows_.size(); ++i) {
      const AccuracyRow& r = rows_[i];
      if (!r.stable || !(r.max_error <= level)) continue;
      if (!c.row || r.wall_per_simulated_second < rows_[*c.row].wall_per_simulated_second) c.row = i;
    }
    out.push_back(c);
  }
  return out;
}

namespace {
constexpr std::array<std::string_view, 22> kColumns = {"integrator",
                                                       "table_order",
                                                       "dt_requested",
                                                       "dt",
                                                       "steps",
                                                       "stable",
                                                       "max_error",
                                                       "rms_error",
                                                       "energy_error",
                                                       "in_fit",
                                                       "observed_order",
                                                       "wall_per_simulated_second",
                                                       "force_evaluations",
                                                       "jacobian_evaluations",
                                                       "cg_iterations",
                                                       "scene_size",
                                                       "duration",
                                                       "reference",
                                                       "reference_dt",
                                                       "reference_error_estimate",
                                                       "reference_target",
                                                       "reference_capped"};
}  // namespace

std::span<const std::string_view> accuracy_columns() { return kColumns; }

bool is_accuracy_timing_column(std::string_view column) { return column == "wall_per_simulated_second"; }

std::vector<AccuracyCell> accuracy_cells(const AccuracyStudy& study, const AccuracyRow& r) {
  auto num = [](double v) -> AccuracyCell {
    if (std::isnan(v)) return std::monostate{};
    return v;
  };
  const AccuracyReference& ref = study.reference();
  return {std::string(to_string(r.integrator)),
          std::int64_t(order_of_accuracy(r.integrator)),
          r.dt_requested,
          r.dt,
          r.steps,
          std::int64_t(r.stable),
          num(r.max_error),
          num(r.rms_error),
          num(r.energy_error),
          std::int64_t(r.in_fit),
          num(r.observed_order),
          num(r.wall_per_simulated_second),
          r.force_evaluations,
          r.jacobian_evaluations,
          r.cg_iterations,
          study.scene_size(),
          study.settings().duration,
          ref.source,
          num(ref.dt),
          num(ref.error_estimate),
          num(ref.target),
          std::int64_t(ref.capped)};
}

std::string accuracy_csv(const AccuracyStudy& study) {
  std::string out;
  for (std::size_t i = 0; i < kColumns.size(); ++i) {
    if (i) out += ',';
    out += kColumns[i];
  }
  out += "\n";
  for (const AccuracyRow& r : study.rows()) {
    const std::vector<AccuracyCell> cells = accuracy_cells(study, r);
    for (std::size_t i = 0; i < cells.size(); ++i) {
      if (i) out += ",";
      const AccuracyCell& c = cells[i];
      if (const auto* v = std::get_if<std::int64_t>(&c)) out += std::to_string(*v);
      if (const auto* v = std::get_if<double>(&c)) out += number(*v);
      if (const auto* v = std::get_if<std::string>(&c)) {
        // Quoted if it holds a comma, a quote or a line break (a reference file's path).
        if (v->find_first_of(",\"\n\r") == std::string::npos) {
          out += *v;
        } else {
          out += '"';
          for (char ch : *v) out += ch == '"' ? std::string("\"\"") : std::string(1, ch);
          out += '"';
        }
      }
    }
    out += "\n";
  }
  return out;
}

}  // namespace psys
