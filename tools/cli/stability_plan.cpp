#include "cli/stability_plan.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <tuple>
#include <variant>

#include "cli/outputs.hpp"
#include "cli/scene_source.hpp"

namespace psys::cli {

StabilityPlan plan_stability(const StabilityRequest& r) {
  StabilityPlan p;
  for (const std::string& name : split_list("--integrators", r.integrators))
    p.integrators.push_back(parse_integrator_option("--integrators", name));
  std::tie(p.lo, p.hi) = parse_dt_range("--dt-range", r.dt_range);
  const double lo = p.lo, hi = p.hi;
  if (!(std::isfinite(r.duration) && r.duration > 0)) bad_option("--duration", "must be a positive number of seconds");
  if (!(std::isfinite(r.max_growth) && r.max_growth >= 0)) bad_option("--max-growth", "must be >= 0");
  if (!(std::isfinite(r.end_growth) && r.end_growth >= 0)) bad_option("--end-growth", "must be >= 0");
  // The bisection's own bound (find_stability_limit): closer to 1 than 1e-9 it would not end.
  if (!(std::isfinite(r.ratio) && r.ratio > kMinBisectionRatio && r.ratio <= 2.0))
    bad_option("--ratio", "must be in (1 + 1e-9, 2], got " + number_text(r.ratio));
  // Time steps as psys run takes them (check_run_size): at most 10 s.
  if (hi > kMaxTimeStep) bad_option("--dt-range", "B = " + number_text(hi) + " s is above the 10 s a time step may be");
  if (r.plot_dt && !(std::isfinite(*r.plot_dt) && *r.plot_dt > 0 && *r.plot_dt <= kMaxTimeStep))
    bad_option("--plot-dt", "must be a time step in (0, 10] s, got " + number_text(*r.plot_dt));
  check_threads_option("--threads", r.threads);
  if (r.duration / hi > 1e8) bad_option("--duration", "needs more than 10^8 steps per run even at the largest step");
  if (r.duration / lo > 1e8) bad_option("--dt-range", "the smallest step needs more than 10^8 steps per run");
  const ParameterOverrides overrides = parse_overrides(r.overrides, r.sets);
  if (r.plot_dt && r.duration / *r.plot_dt > 1e7) bad_option("--plot-dt", "needs more than 10^7 steps per run");
  p.scene = load_scene_argument(r.scene, overrides, PresetOptions{r.n});
  refuse_too_dense(p.scene, r.scene);
  p.ratio = r.ratio;
  p.plot_dt = r.plot_dt;
  p.criterion.duration = r.duration;
  p.criterion.max_growth = r.max_growth;
  p.criterion.end_growth = r.end_growth;
  p.options.threads = r.threads;
  return p;
}

double shared_step(const StabilityPlan& p, const std::vector<StabilityLimit>& limits) {
  if (p.plot_dt) return *p.plot_dt;
  double shared = 0.0;
  for (std::size_t i = 0; i < p.integrators.size(); ++i)
    if (!integrator_info(p.integrators[i]).implicit) shared = std::max(shared, limits[i].stable_h);
  if (shared == 0.0)
    for (const StabilityLimit& L : limits) shared = std::max(shared, L.stable_h);
  return shared == 0.0 ? p.lo : shared;
}

StabilityResults run_stability(const StabilityPlan& p, StabilityHooks& hooks) {
  const auto& integrators = p.integrators;
  const int bound = max_stability_runs(p.lo, p.hi, p.ratio);
  std::int64_t total_runs = std::int64_t(integrators.size()) * (bound + 1), runs_done = 0;
  StabilityProgress at;  // the run going on
  const StabilityStepObserver on_step = [&](double h, std::int64_t done, std::int64_t steps, double time) {
    if (done == 0) {
      total_runs = std::max(total_runs, runs_done + 1);
      at.run = runs_done + 1;
      at.total_runs = total_runs;
      at.h = h;
      at.steps = steps;
      hooks.run_started(at);
    }
    hooks.stepped(done, time);
  };
  StabilityResults r;
  for (std::size_t i = 0; i < integrators.size(); ++i) {
    at.integrator = i;
    hooks.bisection_started(i);
    r.limits.push_back(find_stability_limit(
        p.scene, integrators[i], p.lo, p.hi, p.criterion, p.ratio, p.options,
        [&](const StabilityRun& run) {
          ++runs_done;
          hooks.bisection_run(i, run);
        },
        on_step));
    total_runs -= bound - r.limits.back().runs;
    hooks.bisection_done(i, r.limits.back());
  }
  r.shared = shared_step(p, r.limits);
  at.shared = true;
  for (std::size_t i = 0; i < integrators.size(); ++i) {
    at.integrator = i;
    r.at_shared.push_back(run_for_stability(p.scene, integrators[i], r.shared, p.criterion, p.options, true, on_step));
    ++runs_done;
  }
  return r;
}

std::string bracket_text(const StabilityLimit& L) {
  switch (L.bracket) {
    case StabilityLimit::Bracket::found: return "found";
    case StabilityLimit::Bracket::stable_at_top: return "stable at the top of the range";
    case StabilityLimit::Bracket::unstable_at_bottom: return "unstable at the bottom of the range";
  }
  return "?";
}

const std::vector<std::string>& stability_columns() {
  static const std::vector<std::string> names = {"integrator", "bracket", "stable_dt", "unstable_dt",     "runs",
                                                 "E0",         "E_end",   "E_max",     "unstable_because"};
  return names;
}

std::vector<StabilityCell> stability_row(const StabilityPlan& p, const StabilityResults& r, std::size_t i) {
  const StabilityLimit& L = r.limits[i];
  const StabilityRun& s = L.at_stable;
  const bool none = L.bracket == StabilityLimit::Bracket::unstable_at_bottom;
  const auto number = [](bool given, double v) { return given ? StabilityCell(v) : StabilityCell(); };
  return {std::string(to_string(p.integrators[i])),
          bracket_text(L),
          number(!none, L.stable_h),
          number(L.bracket != StabilityLimit::Bracket::stable_at_top, L.unstable_h),
          std::int64_t(L.runs),
          number(!none, s.E0),
          number(!none, s.E_end),
          number(!none, s.E_max),
          L.at_unstable.why};
}

std::vector<std::pair<double, double>> shared_energy(const StabilityResults& r, std::size_t i) {
  const StabilityRun& run = r.at_shared[i];
  std::vector<std::pair<double, double>> points;
  points.reserve(run.energy.size() + 1);
  points.emplace_back(0.0, run.E0);
  points.insert(points.end(), run.energy.begin(), run.energy.end());
  return points;
}

std::string limits_csv(const StabilityPlan& p, const StabilityResults& r) {
  const auto text = [](const StabilityCell& c) {
    if (const auto* v = std::get_if<std::int64_t>(&c)) return std::to_string(*v);
    if (const auto* v = std::get_if<double>(&c)) return measured(*v);
    if (const auto* v = std::get_if<std::string>(&c)) return csv_quote(*v);
    return std::string();
  };
  std::string table;
  const auto add_row = [&table](const std::vector<std::string>& fields) {
    for (std::size_t k = 0; k < fields.size(); ++k) {
      if (k > 0) table += ',';
      table += fields[k];
    }
    table += '\n';
  };
  add_row(stability_columns());
  for (std::size_t i = 0; i < p.integrators.size(); ++i) {
    std::vector<std::string> fields;
    for (const StabilityCell& c : stability_row(p, r, i)) fields.push_back(text(c));
    add_row(fields);
  }
  return table;
}

std::string energy_csv(const StabilityPlan& p, const StabilityResults& r) {
  std::string csv = "integrator,dt,time,energy\n";
  for (std::size_t i = 0; i < p.integrators.size(); ++i) {
    const std::string name(to_string(p.integrators[i])), dt = measured(r.shared, 9);
    for (const auto& [t, E] : shared_energy(r, i))
      csv += name + "," + dt + "," + measured(t, 9) + "," + measured(E, 9) + "\n";
  }
  return csv;
}

std::string limits_text(const StabilityPlan& p, const StabilityResults& r, const std::string& energy_path) {
  std::ostringstream text;
  char line[256];
  const std::string note = "(dt in s; runs of " + measured(p.criterion.duration) + " s)";
  std::snprintf(line, sizeof line, "%-18s %14s %14s %6s  %s\n", "integrator", "largest stable", "first unstable",
                "runs", note.c_str());
  text << line;
  for (std::size_t i = 0; i < p.integrators.size(); ++i) {
    const StabilityLimit& L = r.limits[i];
    const std::string name(to_string(p.integrators[i]));
    const std::string stable =
        L.bracket == StabilityLimit::Bracket::unstable_at_bottom ? "< " + measured(p.lo) : measured(L.stable_h);
    const std::string unstable =
        L.bracket == StabilityLimit::Bracket::stable_at_top ? "> " + measured(p.hi) : measured(L.unstable_h);
    std::snprintf(line, sizeof line, "%-18s %14s %14s %6d  %s\n", name.c_str(), stable.c_str(), unstable.c_str(),
                  L.runs, L.bracket == StabilityLimit::Bracket::found ? "" : bracket_text(L).c_str());
    text << line;
  }
  // Every integrator is studied whatever the scene recommends; the note says
  // which of them a run told none would use (resolve_integrator).
  if (const IntegratorChoice run = resolve_integrator(std::nullopt, p.scene); run.source == IntegratorSource::scene)
    text << "the scene's integrator (psys run without --integrator): " << to_string(run.kind) << "\n";
  text << "energy against time at the shared dt = " << measured(r.shared) << " s: " << energy_path << "\n";
  return text.str();
}

}  // namespace psys::cli
