// psys stability SCENE [--integrators a,b,...] [--dt-range A:B]: the report's
// stability study. For each integrator, the largest step at which a fixed-length
// run stays stable (psys/stability.hpp), by bisection on a log scale; then every
// integrator once more at one shared step with its energy recorded, for a plot
// (tools/plot_stability.py).
//
// Outputs (DIR, default out/stability-SCENE): stability.csv (one row per
// integrator), energy.csv (time series at the shared step). The table goes to
// stdout. Every option and the output directory are checked before anything runs
// or is written. The study (its checks, runs, rows and table) is
// stability_plan.hpp's, which psys.stability shares; here are the options, the
// progress on stderr and the files.
#include <iostream>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "cli/progress.hpp"
#include "cli/stability_plan.hpp"

namespace psys::cli {

namespace {

struct StabilityArgs {
  StabilityRequest request;
  std::string out;
  bool quiet = false;
};

// The study and the directory its files go to, checked whole: nothing runs or
// is written until every option is valid.
struct StabilityCommandPlan {
  StabilityPlan plan;
  std::filesystem::path dir;
};

StabilityCommandPlan plan_stability_command(const StabilityArgs& a) {
  StabilityCommandPlan p;
  p.plan = plan_stability(a.request);
  p.dir = a.out.empty() ? default_output_dir("stability", p.plan.scene.name) : std::filesystem::path(a.out);
  const std::vector<std::string_view> files = {"stability.csv", "energy.csv"};
  check_output_dir("--out", p.dir, files);
  OutputPaths paths;
  if (names_a_file(a.request.scene)) paths.scene_inputs.push_back({"SCENE", a.request.scene});
  paths.dirs.push_back({"--out", p.dir, files});
  check_output_conflicts(paths);
  return p;
}

// On a terminal, a line with the integrator, the run (of at most how many) and
// its steps; each integrator's line of steps tried is printed whole when it is
// done. Elsewhere that line is printed as the runs end.
class StabilityProgressLine final : public StabilityHooks {
 public:
  StabilityProgressLine(const StabilityPlan& plan, bool quiet) : plan_(plan), quiet_(quiet), progress_(quiet) {
    progress_.clear_on_signals();
  }
  void bisection_started(std::size_t i) override {
    tried_ = name(i) + ":";
    if (!quiet_ && !progress_.active()) std::cerr << tried_;
  }
  void run_started(const StabilityProgress& at) override {
    const std::string label = at.shared ? "energy at the shared step: " + name(at.integrator)
                                        : name(at.integrator) + " (" + std::to_string(at.integrator + 1) + "/" +
                                              std::to_string(plan_.integrators.size()) + ")";
    progress_.phase(label + ", run " + std::to_string(at.run) + "/" + std::to_string(at.total_runs) +
                    ", h = " + measured(at.h) + " s");
    progress_.start(at.steps);
  }
  void stepped(std::int64_t done, double time) override { progress_.update(done, time); }
  void bisection_run(std::size_t, const StabilityRun& run) override {
    const std::string one = " " + measured(run.h) + (run.stable ? "+" : "-");
    tried_ += one;
    if (!quiet_ && !progress_.active()) std::cerr << one << std::flush;
  }
  void bisection_done(std::size_t, const StabilityLimit&) override {
    progress_.clear();
    if (!quiet_) std::cerr << (progress_.active() ? tried_ : "") << "\n";
  }
  void clear() { progress_.clear(); }

 private:
  std::string name(std::size_t i) const { return std::string(to_string(plan_.integrators[i])); }
  const StabilityPlan& plan_;
  bool quiet_;
  Progress progress_;
  std::string tried_;  // the steps tried of the integrator being studied
};

// The study, the table on stdout, then its files.
int execute_stability(const StabilityArgs& a, const StabilityCommandPlan& p) {
  StabilityProgressLine progress(p.plan, a.quiet);
  const StabilityResults r = run_stability(p.plan, progress);
  progress.clear();
  // The results are printed whatever becomes of the files: a file that cannot be
  // written (disk full) is an output error (exit 1), said after them.
  std::cout << limits_text(p.plan, r, (p.dir / "energy.csv").string()) << std::flush;
  try {
    std::filesystem::create_directories(p.dir);
    write_file_atomically(p.dir / "stability.csv", limits_csv(p.plan, r));
    write_file_atomically(p.dir / "energy.csv", energy_csv(p.plan, r));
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
  sub->add_option("SCENE", a->request.scene, "Preset name or scene file")->required();
  sub->add_option("--n", a->request.n, "Particle count of a sized preset (" + sized_preset_names() + ")");
  sub->add_option("--integrators", a->request.integrators, "Integrators, comma-separated")->capture_default_str();
  sub->add_option("--dt-range", a->request.dt_range,
                  "A:B, the steps [s] searched (log-scale bisection; B at most 10 s, as psys run)")
      ->capture_default_str();
  sub->add_option("--duration", a->request.duration, "Simulated time of every run [s]")->capture_default_str();
  sub->add_option("--max-growth", a->request.max_growth, "Stable: energy never above E0 + G |E0|")
      ->capture_default_str();
  sub->add_option("--end-growth", a->request.end_growth, "Stable: energy at the end at most E0 + G |E0|")
      ->capture_default_str();
  sub->add_option("--ratio", a->request.ratio, "Bisect until first unstable / largest stable <= this, in (1 + 1e-9, 2]")
      ->capture_default_str();
  sub->add_option("--plot-dt", a->request.plot_dt,
                  "The shared step of energy.csv (default: the largest stable step of the explicit integrators)");
  sub->add_option("--set", a->request.sets, "KEY=VALUE: set a scene parameter (repeatable)")->allow_extra_args(false);
  sub->add_option("--threads", a->request.threads, "Worker threads (0: all cores)")->capture_default_str();
  sub->add_option("--out", a->out, "Output directory (default out/stability-SCENE)");
  sub->add_flag("-q,--quiet", a->quiet, "No progress on stderr (the steps tried, and on a terminal the progress line)");
  return planned_command<StabilityArgs>(a, plan_stability_command, execute_stability);
}

}  // namespace psys::cli
