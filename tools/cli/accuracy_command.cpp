// psys accuracy SCENE [--integrators a,b,...] [--dt-range A:B] [--points K]: the
// work-precision study (psys/accuracy.hpp). For each integrator and each of K
// log-spaced steps, one run to --duration; its error at the end against a
// reference, its cost, and each integrator's observed order. The study says which
// runs it needs; this command runs them one after another with a progress line
// (cli/accuracy_runs.hpp, the step loop of psys run).
//
// Outputs (DIR, default out/accuracy-SCENE): accuracy.csv (a row per integrator
// and step; tools/plot_accuracy.py draws it). The table goes to stdout. Every
// option, the reference file and the output directory are checked before anything
// runs or is written.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <sstream>

#include "cli/accuracy_runs.hpp"
#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "cli/progress.hpp"
#include "cli/scene_source.hpp"
#include "psys/accuracy.hpp"

namespace psys::cli {

namespace {

struct AccuracyArgs {
  std::string scene;
  std::optional<Index> n;
  std::string integrators = integrator_names(",");  // every one, in the table's order
  std::string dt_range = "1e-4:0.01";
  int points = 6;
  double duration = 1.0;
  std::string reference;
  int repeats = 1;
  std::vector<std::string> sets;
  int threads = 1;
  std::string out;
  bool quiet = false;
};

// The error levels of the "cheapest" lines, as fractions of the scene's size.
constexpr double kLevels[] = {1e-2, 1e-4, 1e-6};

// Progress of one run: the progress line's steps.
class RunProgress final : public StepHooks {
 public:
  explicit RunProgress(Progress& p) : p_(p) {}
  void stepped(const Simulation& sim) override { p_.update(sim.steps_taken(), sim.time()); }
  void energy_row(std::int64_t, double, const EnergyBreakdown&) override {}

 private:
  Progress& p_;
};

std::string cell(double v) { return std::isnan(v) ? "-" : measured(v, 3); }

// The study, checked whole: its settings, the scene, the reference and the
// output directory.
struct AccuracyPlan {
  Scene scene;
  std::filesystem::path dir;
  AccuracyStudy study;
};

AccuracyPlan plan_accuracy(const AccuracyArgs& a) {
  const auto [lo, hi] = parse_dt_range("--dt-range", a.dt_range);
  const AccuracySettings settings = accuracy_settings(a.integrators, lo, hi, a.points, a.duration, a.repeats);
  check_threads_option("--threads", a.threads);
  ParameterOverrides overrides;
  for (const auto& s : a.sets) overrides.push_back(parse_override(s));
  Scene scene = load_scene_argument(a.scene, overrides, PresetOptions{a.n});
  refuse_too_dense(scene, a.scene);
  check_accuracy_size(scene, settings, a.scene);
  std::optional<AccuracyReference> reference;
  if (!a.reference.empty()) reference = read_accuracy_reference("--reference", a.reference, scene, a.duration);
  const std::filesystem::path dir =
      a.out.empty() ? default_output_dir("accuracy", scene.name) : std::filesystem::path(a.out);
  const std::vector<std::string_view> files = {"accuracy.csv"};
  check_output_dir("--out", dir, files);
  OutputPaths paths;
  if (names_a_file(a.scene)) paths.scene_inputs.push_back({"SCENE", a.scene});
  if (!a.reference.empty()) paths.scene_inputs.push_back({"--reference", a.reference});
  paths.dirs.push_back({"--out", dir, files});
  check_output_conflicts(paths);
  AccuracyStudy study(settings, positions_by_id(scene.particles), reference);
  return AccuracyPlan{std::move(scene), dir, std::move(study)};
}

// The study's runs, the table on stdout, then accuracy.csv.
int execute_accuracy(const AccuracyArgs& a, AccuracyPlan& plan) {
  const Scene& scene = plan.scene;
  const std::filesystem::path& dir = plan.dir;
  AccuracyStudy& study = plan.study;
  SimulationOptions opts = engine_options(EngineArgs{});
  opts.threads = a.threads;

  // Progress: on a terminal, a line with the run (of how many: the tested ones,
  // then the reference's refinement, counted as it goes), its integrator and step;
  // elsewhere a line per integrator as its runs end, and one per reference run.
  Progress progress(a.quiet);
  progress.clear_on_signals();
  RunProgress hooks(progress);
  std::int64_t runs_done = 0, tested_runs = 0;
  while (!study.done()) {
    const std::vector<AccuracyRun> runs = study.next_runs();
    std::vector<AccuracyResult> results;
    std::string line;
    for (std::size_t i = 0; i < runs.size(); ++i) {
      const AccuracyRun& r = runs[i];
      const std::string name(to_string(r.integrator));
      const std::string what = r.reference ? "reference " + name : name;
      progress.phase((r.reference ? "reference run " + std::to_string(runs_done + 1 - tested_runs) + " (" + name + ")"
                                  : "run " + std::to_string(i + 1) + "/" + std::to_string(runs.size()) + ", " + name) +
                     ", h = " + measured(r.h) + " s");
      progress.start(r.steps);
      results.push_back(run_for_accuracy(scene, opts, r, hooks));
      ++runs_done;
      if (a.quiet || progress.active()) continue;
      // Off a terminal: each integrator's steps on one line as they end (- a blow-up).
      const bool first = i == 0 || runs[i - 1].integrator != r.integrator || r.reference;
      if (first) std::cerr << what << ":";
      std::cerr << " " << measured(r.h) << (results.back().blew_up ? "-" : "") << std::flush;
      const bool last = i + 1 == runs.size() || runs[i + 1].integrator != r.integrator || r.reference;
      if (last) std::cerr << "\n";
    }
    progress.clear();
    if (!runs.front().reference) tested_runs = runs_done;
    try {
      study.add_results(std::move(results));
    } catch (const std::runtime_error& e) {  // every reference run blew up: nothing to measure against
      progress.clear();
      std::cerr << "psys: error: " << e.what() << "\n";
      return kBlowUp;
    }
  }

  // The table.
  const AccuracyReference& ref = study.reference();
  const double size = study.scene_size();
  std::ostringstream text;
  char line[512];
  std::snprintf(line, sizeof line, "%-17s %11s %9s %6s %11s %11s %14s %11s %11s %10s %9s\n", "integrator", "dt [s]",
                "steps", "stable", "max err [m]", "rms err [m]", "energy err [J]", "wall/sim s", "force evals",
                "jacobians", "CG its");
  text << line;
  for (const AccuracyRow& r : study.rows()) {
    std::snprintf(line, sizeof line, "%-17s %11s %9lld %6s %11s %11s %14s %11s %11lld %10lld %9lld\n",
                  std::string(to_string(r.integrator)).c_str(), measured(r.dt, 4).c_str(),
                  static_cast<long long>(r.steps), r.stable ? "yes" : "no", cell(r.max_error).c_str(),
                  cell(r.rms_error).c_str(), cell(r.energy_error).c_str(),
                  measured(r.wall_per_simulated_second, 3).c_str(), static_cast<long long>(r.force_evaluations),
                  static_cast<long long>(r.jacobian_evaluations), static_cast<long long>(r.cg_iterations));
    text << line;
  }
  text << "\nobserved order (slope of log max error against log dt, over the stable steps with an error above "
       << measured(study.round_off(), 3) << " m and below " << measured(0.1 * size, 3) << " m):\n";
  for (IntegratorKind k : study.settings().integrators) {
    int fitted = 0, of = 0;
    double order = std::nan("");
    for (const AccuracyRow& r : study.rows())
      if (r.integrator == k) {
        ++of;
        fitted += r.in_fit;
        order = r.observed_order;
      }
    std::snprintf(line, sizeof line, "  %-17s %6s   (table order %d; %d of %d steps fitted)\n",
                  std::string(to_string(k)).c_str(), std::isnan(order) ? "-" : measured(order, 3).c_str(),
                  order_of_accuracy(k), fitted, of);
    text << line;
  }
  text << "\ncheapest run reaching a max position error (least wall time per simulated second):\n";
  std::vector<double> levels;
  for (double f : kLevels) levels.push_back(f * size);
  const std::vector<AccuracyCheapest> cheapest = study.cheapest(levels);
  for (std::size_t i = 0; i < cheapest.size(); ++i) {
    text << "  " << measured(kLevels[i]) << " of the scene's size (" << measured(cheapest[i].level, 3) << " m): ";
    if (!cheapest[i].row) {
      text << "none of the runs\n";
      continue;
    }
    const AccuracyRow& r = study.rows()[*cheapest[i].row];
    text << to_string(r.integrator) << " at dt = " << measured(r.dt, 4) << " s, "
         << measured(r.wall_per_simulated_second, 3) << " s per simulated s, " << r.force_evaluations
         << " force evaluations";
    if (r.jacobian_evaluations)
      text << ", " << r.jacobian_evaluations << " Jacobians, " << r.cg_iterations << " CG iterations";
    text << "\n";
  }
  text << "\nscene size " << measured(size, 6) << " m (the larger side of the initial positions' bounding box); ";
  if (ref.from_file) {
    text << "reference: " << ref.source << "\n";
  } else {
    text << "reference: " << ref.source << " at dt = " << measured(ref.dt, 6) << " s (" << ref.steps
         << " steps), error estimate " << measured(ref.error_estimate, 3)
         << " m (against dt = " << measured(2 * ref.dt, 6) << " s; target "
         << (std::isnan(ref.target) ? std::string("none: no stable run had an error to compare with")
                                    : measured(ref.target, 3) + " m, 1% of the smallest error")
         << ")\n";
    if (ref.capped)
      text << "warning: the reference's refinement stopped at its bound (at most " << kAccuracyMaxHalvings
           << " halvings, at most " << kAccuracyMaxReferenceSteps
           << " steps a run) above its target: errors near the estimate are not resolved (reference_capped = 1)\n";
  }
  text << "rows: " << (dir / "accuracy.csv").string() << "\n";

  progress.clear();
  // The results are printed whatever becomes of the file: a file that cannot be
  // written (disk full) is an output error (exit 1), said after them.
  std::cout << text.str() << std::flush;
  try {
    std::filesystem::create_directories(dir);
    write_file_atomically(dir / "accuracy.csv", accuracy_csv(study));
  } catch (const std::exception& e) {
    std::cerr << "psys: error: an output could not be written: " << e.what() << "\n";
    return kOutputError;
  }
  return kOk;
}

}  // namespace

Command add_accuracy_command(CLI::App& app) {
  auto a = std::make_shared<AccuracyArgs>();
  CLI::App* sub = app.add_subcommand(
      "accuracy", "Error against cost of each integrator over a range of steps (work-precision), and their orders");
  sub->add_option("SCENE", a->scene, "Preset name or scene file")->required();
  sub->add_option("--n", a->n, "Particle count of a sized preset (" + sized_preset_names() + ")");
  sub->add_option("--integrators", a->integrators, "Integrators, comma-separated")->capture_default_str();
  sub->add_option("--dt-range", a->dt_range, "A:B, the steps [s] (log-spaced; B at most 10 s, as psys run)")
      ->capture_default_str();
  sub->add_option("--points", a->points, "Steps in the range, log-spaced, both ends included")->capture_default_str();
  sub->add_option("--duration", a->duration, "Simulated time of every run [s]; errors are measured at its end")
      ->capture_default_str();
  sub->add_option("--reference", a->reference,
                  "A final.csv of psys run at the end of --duration to measure errors against (default: the "
                  "highest-order integrator at a step refined until its error is 1% of the smallest measured)");
  sub->add_option("--repeats", a->repeats, "Timed runs of each integrator and step (the median wall time)")
      ->capture_default_str();
  sub->add_option("--set", a->sets, "KEY=VALUE: set a scene parameter (repeatable)")->allow_extra_args(false);
  sub->add_option("--threads", a->threads, "Worker threads (0: all cores)")->capture_default_str();
  sub->add_option("--out", a->out, "Output directory (default out/accuracy-SCENE)");
  sub->add_flag("-q,--quiet", a->quiet, "No progress on stderr (the steps run, and on a terminal the progress line)");
  return planned_command<AccuracyArgs>(a, plan_accuracy, execute_accuracy);
}

}  // namespace psys::cli
