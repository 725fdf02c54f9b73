// psys stability SCENE [--integrators a,b,...] [--dt-range A:B]: the report's
// stability study. For each integrator, the largest step at which a fixed-length
// run stays stable (psys/stability.hpp), by bisection on a log scale; then every
// integrator once more at one shared step with its energy recorded, for a plot
// (tools/plot_stability.py).
//
// Outputs (DIR, default out/stability-SCENE): stability.csv (one row per
// integrator), energy.csv (time series at the shared step). The table goes to
// stdout. Every option and the output directory are checked before anything runs
// or is written.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <sstream>
#include <tuple>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "cli/progress.hpp"
#include "cli/scene_source.hpp"
#include "psys/stability.hpp"

namespace psys::cli {

namespace {

struct StabilityArgs {
  std::string scene;
  std::optional<Index> n;
  std::string integrators = integrator_names(",");  // every one, in the table's order
  std::string dt_range = "1e-5:0.1";
  double duration = StabilityCriterion{}.duration;
  double max_growth = StabilityCriterion{}.max_growth;
  double end_growth = StabilityCriterion{}.end_growth;
  double ratio = 1.01;
  std::optional<double> plot_dt;
  std::vector<std::string> sets;
  int threads = 1;
  std::string out;
  bool quiet = false;
};

std::string bracket_text(const StabilityLimit& L) {
  switch (L.bracket) {
    case StabilityLimit::Bracket::found: return "found";
    case StabilityLimit::Bracket::stable_at_top: return "stable at the top of the range";
    case StabilityLimit::Bracket::unstable_at_bottom: return "unstable at the bottom of the range";
  }
  return "?";
}

// A study, checked whole before anything runs or is written.
struct StabilityPlan {
  std::vector<IntegratorKind> integrators;
  double lo = 0, hi = 0;  // --dt-range
  Scene scene;
  std::filesystem::path dir;
  StabilityCriterion criterion;
  SimulationOptions options;
};

// What the study found: each integrator's limit, and its run at the shared step.
struct StabilityResults {
  std::vector<StabilityLimit> limits;
  double shared = 0;
  std::vector<StabilityRun> at_shared;
};

StabilityPlan plan_stability(const StabilityArgs& a) {
  StabilityPlan p;
  for (const std::string& name : split_list("--integrators", a.integrators))
    p.integrators.push_back(parse_integrator_option("--integrators", name));
  std::tie(p.lo, p.hi) = parse_dt_range("--dt-range", a.dt_range);
  const double lo = p.lo, hi = p.hi;
  if (!(std::isfinite(a.duration) && a.duration > 0)) bad_option("--duration", "must be a positive number of seconds");
  if (!(std::isfinite(a.max_growth) && a.max_growth >= 0)) bad_option("--max-growth", "must be >= 0");
  if (!(std::isfinite(a.end_growth) && a.end_growth >= 0)) bad_option("--end-growth", "must be >= 0");
  // The bisection's own bound (find_stability_limit): closer to 1 than 1e-9 it would not end.
  if (!(std::isfinite(a.ratio) && a.ratio > kMinBisectionRatio && a.ratio <= 2.0))
    bad_option("--ratio", "must be in (1 + 1e-9, 2], got " + number_text(a.ratio));
  // Time steps as psys run takes them (check_run_size): at most 10 s.
  if (hi > kMaxTimeStep) bad_option("--dt-range", "B = " + number_text(hi) + " s is above the 10 s a time step may be");
  if (a.plot_dt && !(std::isfinite(*a.plot_dt) && *a.plot_dt > 0 && *a.plot_dt <= kMaxTimeStep))
    bad_option("--plot-dt", "must be a time step in (0, 10] s, got " + number_text(*a.plot_dt));
  check_threads_option("--threads", a.threads);
  if (a.duration / hi > 1e8) bad_option("--duration", "needs more than 10^8 steps per run even at the largest step");
  if (a.duration / lo > 1e8) bad_option("--dt-range", "the smallest step needs more than 10^8 steps per run");
  ParameterOverrides overrides;
  for (const auto& s : a.sets) overrides.push_back(parse_override(s));
  if (a.plot_dt && a.duration / *a.plot_dt > 1e7) bad_option("--plot-dt", "needs more than 10^7 steps per run");
  p.scene = load_scene_argument(a.scene, overrides, PresetOptions{a.n});
  refuse_too_dense(p.scene, a.scene);
  p.dir = a.out.empty() ? default_output_dir("stability", p.scene.name) : std::filesystem::path(a.out);
  const std::vector<std::string_view> files = {"stability.csv", "energy.csv"};
  check_output_dir("--out", p.dir, files);
  OutputPaths paths;
  if (names_a_file(a.scene)) paths.scene_inputs.push_back({"SCENE", a.scene});
  paths.dirs.push_back({"--out", p.dir, files});
  check_output_conflicts(paths);
  p.criterion.duration = a.duration;
  p.criterion.max_growth = a.max_growth;
  p.criterion.end_growth = a.end_growth;
  p.options.threads = a.threads;
  return p;
}

// The shared step of the energy plot: the largest stable step of the explicit
// methods (where the others fail and the implicit one is well inside its range);
// with only implicit ones, theirs.
double shared_step(const StabilityArgs& a, const StabilityPlan& p, const std::vector<StabilityLimit>& limits) {
  if (a.plot_dt) return *a.plot_dt;
  double shared = 0.0;
  for (std::size_t i = 0; i < p.integrators.size(); ++i)
    if (!integrator_info(p.integrators[i]).implicit) shared = std::max(shared, limits[i].stable_h);
  if (shared == 0.0)
    for (const StabilityLimit& L : limits) shared = std::max(shared, L.stable_h);
  return shared == 0.0 ? p.lo : shared;
}

// The bisections, then the runs at the shared step.
// Progress: on a terminal, a line with the integrator, the run (of at most
// `total_runs`: every bisection's bound, then one energy run per integrator)
// and its steps; each integrator's line of steps tried is printed whole when
// it is done. Elsewhere that line is printed as the runs end.
StabilityResults run_stability(const StabilityArgs& a, const StabilityPlan& p, Progress& progress) {
  const auto& integrators = p.integrators;
  const int bound = max_stability_runs(p.lo, p.hi, a.ratio);
  std::int64_t total_runs = std::int64_t(integrators.size()) * (bound + 1), runs_done = 0;
  std::string label;  // what the progress line says is running
  const StabilityStepObserver on_step = [&](double h, std::int64_t done, std::int64_t steps, double time) {
    if (done == 0) {
      total_runs = std::max(total_runs, runs_done + 1);
      progress.phase(label + ", run " + std::to_string(runs_done + 1) + "/" + std::to_string(total_runs) +
                     ", h = " + measured(h) + " s");
      progress.start(steps);
    }
    progress.update(done, time);
  };
  StabilityResults r;
  for (std::size_t i = 0; i < integrators.size(); ++i) {
    const IntegratorKind k = integrators[i];
    label = std::string(to_string(k)) + " (" + std::to_string(i + 1) + "/" + std::to_string(integrators.size()) + ")";
    std::string tried = std::string(to_string(k)) + ":";
    if (!a.quiet && !progress.active()) std::cerr << tried;
    r.limits.push_back(find_stability_limit(
        p.scene, k, p.lo, p.hi, p.criterion, a.ratio, p.options,
        [&](const StabilityRun& run) {
          ++runs_done;
          const std::string one = " " + measured(run.h) + (run.stable ? "+" : "-");
          tried += one;
          if (!a.quiet && !progress.active()) std::cerr << one << std::flush;
        },
        on_step));
    total_runs -= bound - r.limits.back().runs;
    progress.clear();
    if (!a.quiet) std::cerr << (progress.active() ? tried : "") << "\n";
  }
  r.shared = shared_step(a, p, r.limits);
  for (IntegratorKind k : integrators) {
    label = "energy at the shared step: " + std::string(to_string(k));
    r.at_shared.push_back(run_for_stability(p.scene, k, r.shared, p.criterion, p.options, true, on_step));
    ++runs_done;
  }
  return r;
}

// energy.csv: each integrator's energy against time at the shared step.
std::string energy_csv(const StabilityPlan& p, const StabilityResults& r) {
  std::string csv = "integrator,dt,time,energy\n";
  for (std::size_t i = 0; i < p.integrators.size(); ++i) {
    const std::string name(to_string(p.integrators[i])), dt = measured(r.shared, 9);
    csv += name + "," + dt + ",0," + measured(r.at_shared[i].E0, 9) + "\n";
    for (const auto& [t, E] : r.at_shared[i].energy)
      csv += name + "," + dt + "," + measured(t, 9) + "," + measured(E, 9) + "\n";
  }
  return csv;
}

// stability.csv: a row per integrator, with the energies of its run at the
// largest stable step (none if there is none).
std::string limits_csv(const StabilityPlan& p, const StabilityResults& r) {
  std::string table = "integrator,bracket,stable_dt,unstable_dt,runs,E0,E_end,E_max,unstable_because\n";
  for (std::size_t i = 0; i < p.integrators.size(); ++i) {
    const StabilityLimit& L = r.limits[i];
    const StabilityRun& s = L.at_stable;
    const bool none = L.bracket == StabilityLimit::Bracket::unstable_at_bottom;
    table += std::string(to_string(p.integrators[i])) + "," + csv_quote(bracket_text(L)) + "," +
             (none ? "" : measured(L.stable_h)) + "," +
             (L.bracket == StabilityLimit::Bracket::stable_at_top ? "" : measured(L.unstable_h)) + "," +
             std::to_string(L.runs) + "," +
             (none ? std::string(",,") : measured(s.E0) + "," + measured(s.E_end) + "," + measured(s.E_max)) + "," +
             csv_quote(L.at_unstable.why) + "\n";
  }
  return table;
}

// The table printed on stdout.
std::string limits_text(const StabilityArgs& a, const StabilityPlan& p, const StabilityResults& r) {
  std::ostringstream text;
  char line[256];
  const std::string note = "(dt in s; runs of " + measured(a.duration) + " s)";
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
  text << "energy against time at the shared dt = " << measured(r.shared) << " s: " << (p.dir / "energy.csv").string()
       << "\n";
  return text.str();
}

// The study, the table on stdout, then its files.
int execute_stability(const StabilityArgs& a, const StabilityPlan& p) {
  Progress progress(a.quiet);
  progress.clear_on_signals();
  const StabilityResults r = run_stability(a, p, progress);
  progress.clear();
  // The results are printed whatever becomes of the files: a file that cannot be
  // written (disk full) is an output error (exit 1), said after them.
  std::cout << limits_text(a, p, r) << std::flush;
  try {
    std::filesystem::create_directories(p.dir);
    write_file_atomically(p.dir / "stability.csv", limits_csv(p, r));
    write_file_atomically(p.dir / "energy.csv", energy_csv(p, r));
  } catch (const std::exception& e) {
    std::cerr << "psys: error: an output could not be written: " << e.what() << "\n";
    return kOutputError;
  }
  return kOk;
}

}  // namespace

Command add_stability_command(CLI::App& app) {
  auto a = std::make_shared<StabilityArgs>();
  CLI::App* sub = app.add_subcommand(
      "stability", "Largest stable time step of each integrator on a scene (bisection), and their energy at one step");
  sub->add_option("SCENE", a->scene, "Preset name or scene file")->required();
  sub->add_option("--n", a->n, "Particle count of a sized preset (" + sized_preset_names() + ")");
  sub->add_option("--integrators", a->integrators, "Integrators, comma-separated")->capture_default_str();
  sub->add_option("--dt-range", a->dt_range,
                  "A:B, the steps [s] searched (log-scale bisection; B at most 10 s, as psys run)")
      ->capture_default_str();
  sub->add_option("--duration", a->duration, "Simulated time of every run [s]")->capture_default_str();
  sub->add_option("--max-growth", a->max_growth, "Stable: energy never above E0 + G |E0|")->capture_default_str();
  sub->add_option("--end-growth", a->end_growth, "Stable: energy at the end at most E0 + G |E0|")
      ->capture_default_str();
  sub->add_option("--ratio", a->ratio, "Bisect until first unstable / largest stable <= this, in (1 + 1e-9, 2]")
      ->capture_default_str();
  sub->add_option("--plot-dt", a->plot_dt,
                  "The shared step of energy.csv (default: the largest stable step of the explicit integrators)");
  sub->add_option("--set", a->sets, "KEY=VALUE: set a scene parameter (repeatable)")->allow_extra_args(false);
  sub->add_option("--threads", a->threads, "Worker threads (0: all cores)")->capture_default_str();
  sub->add_option("--out", a->out, "Output directory (default out/stability-SCENE)");
  sub->add_flag("-q,--quiet", a->quiet, "No progress on stderr (the steps tried, and on a terminal the progress line)");
  return planned_command<StabilityArgs>(a, plan_stability, execute_stability);
}

}  // namespace psys::cli
