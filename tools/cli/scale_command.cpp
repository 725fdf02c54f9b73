// psys scale PRESET --n 1000,10000,... [--integrator a,b] [--threads 1,2] --steps K:
// the same sized preset at each size, integrator and thread count; a CSV row per
// run with the time per step, the throughput and the share of every phase.
//
// Every option is checked before anything runs or is written (plan, then
// execute: the CSV's directory is made as the runs start). The CSV is rewritten
// atomically after each run, so a scaling run stopped at any point leaves the
// rows it finished.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <sstream>

#include "cli/cli_options.hpp"
#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "cli/profile_report.hpp"
#include "cli/progress.hpp"
#include "cli/scale_plan.hpp"
#include "cli/scene_source.hpp"
#include "psys/simulation.hpp"

namespace psys::cli {

namespace {

struct ScaleArgs {
  std::string scene;
  std::string sizes;
  std::optional<std::string> integrators;  // none: the preset's, else the default (resolve_integrator)
  std::string threads = "0";
  std::int64_t steps = 20;
  std::int64_t warmup = 2;
  std::optional<double> dt;
  std::vector<std::string> sets;
  std::string out;
  EngineArgs engine;
  bool quiet = false;
};

std::string csv_header() {
  std::string h = "scene,integrator,n,particles,threads,steps";
  for (const std::string& name : scale_timing_names()) h += "," + name;
  h += ",status";
  for (const std::string& name : scale_share_names()) h += "," + name;
  return h;
}

// A run that blew up keeps its counts and status, its figures empty.
std::string csv_row(const ScaleRow& r) {
  auto figure = [&](double v) { return r.ok() ? "," + measured(v) : std::string(","); };
  std::string row = csv_quote(r.scene) + "," + std::string(to_string(r.integrator)) + "," + std::to_string(r.n) + "," +
                    std::to_string(r.particles) + "," + std::to_string(r.threads) + "," + std::to_string(r.steps);
  for (double v : r.timing) row += figure(v);
  row += "," + csv_quote(r.status);
  for (double v : r.shares) row += figure(v);
  return row;
}

// The runs and the CSV they go to, checked whole: nothing runs or is written
// until every option is valid.
struct ScaleCommandPlan {
  ScalePlan plan;
  std::filesystem::path out;
};

ScaleCommandPlan plan_scale_command(const ScaleArgs& a) {
  ScaleRequest request;
  request.scene = a.scene;
  request.sizes = a.sizes;
  request.integrators = a.integrators;
  request.threads = a.threads;
  request.steps = a.steps;
  request.warmup = a.warmup;
  request.dt = a.dt;
  request.sets = a.sets;
  request.engine = a.engine;
  ScaleCommandPlan p;
  p.plan = plan_scale(request);
  p.out = a.out.empty() ? std::filesystem::path("out") / ("scale-" + a.scene + ".csv") : std::filesystem::path(a.out);
  check_output_file("--out", p.out);
  return p;
}

// The CSV's directory (bad input if it cannot be made, before anything runs),
// then every run, the CSV rewritten after each.
int execute_scale(const ScaleArgs& a, const ScaleCommandPlan& p) {
  const ScalePlan& plan = p.plan;
  const std::filesystem::path& out = p.out;
  std::error_code made;
  if (out.has_parent_path()) std::filesystem::create_directories(out.parent_path(), made);
  if (made) bad_option("--out", "cannot create the directory of " + out.string() + ": " + made.message());

  const std::size_t total = plan.runs();
  std::size_t done = 0;
  bool any_blew_up = false;
  // On a terminal the run's line is the progress line's phase, and is printed
  // whole when the run is done; elsewhere its start is printed before it runs.
  Progress progress(a.quiet);
  progress.clear_on_signals();
  std::string csv = csv_header() + "\n";
  for (std::size_t i = 0; i < plan.integrators.size(); ++i)
    for (std::size_t j = 0; j < plan.sizes.size(); ++j)
      for (int t : plan.threads) {
        ++done;
        const std::int64_t n = plan.sizes[j];
        const IntegratorKind integrator = plan.resolved[i][j];
        char what[256];
        std::snprintf(what, sizeof what, "[%zu/%zu] %s n=%lld threads=%d %s", done, total, a.scene.c_str(),
                      static_cast<long long>(n), t, std::string(to_string(integrator)).c_str());
        progress.phase(what);
        if (!a.quiet && !progress.active()) {
          std::fprintf(stderr, "%s ... ", what);
          std::fflush(stderr);
        }
        progress.start(plan.warmup + plan.steps);
        const ScaleRow r =
            run_scale(plan, i, j, t, [&](const Simulation& sim) { progress.update(sim.steps_taken(), sim.time()); });
        progress.clear();
        any_blew_up = any_blew_up || !r.ok();
        csv += csv_row(r) + "\n";
        try {
          write_file_atomically(out, csv);
        } catch (const std::exception& e) {  // disk full: the file keeps the rows before (written whole)
          // The run's line is open (" ... ") when it was printed before the run.
          std::cerr << (!a.quiet && !progress.active() ? "\n" : "")
                    << "psys: error: an output could not be written: " << e.what() << "; stopped after run " << done
                    << " of " << total << "\n";
          return kOutputError;
        }
        if (!a.quiet) {
          if (progress.active()) std::fprintf(stderr, "%s ... ", what);
          const double per_step = r.steps > 0 ? r.wall / double(r.steps) : 0.0;
          std::fprintf(stderr, "%.4g ms/step, %.3g particle-steps/s (%lld steps)%s%s\n", per_step * 1e3,
                       r.wall > 0 ? double(r.particles) * double(r.steps) / r.wall : 0.0,
                       static_cast<long long>(r.steps), r.ok() ? "" : ": ", r.ok() ? "" : r.status.c_str());
        }
      }
  if (!a.quiet) std::cerr << "wrote " << out.string() << " (" << total << " rows)\n";
  if (any_blew_up) {
    std::cerr << "psys: some runs blew up (see the status column of " << out.string() << ")\n";
    return kBlowUp;
  }
  return kOk;
}

}  // namespace

Command add_scale_command(CLI::App& app) {
  auto a = std::make_shared<ScaleArgs>();
  CLI::App* sub = app.add_subcommand("scale", "Time a sized preset at several sizes, integrators and thread counts");
  sub->add_option("SCENE", a->scene, "A sized preset: " + sized_preset_names())->required();
  sub->add_option("--n", a->sizes, "Particle counts, comma-separated (1000,10000,1e5)")->required();
  sub->add_option("--integrator", a->integrators,
                  "Integrators, comma-separated (default: the preset's \"integrator\", else " +
                      std::string(to_string(kDefaultIntegrator)) + ")");
  sub->add_option("--threads", a->threads, "Thread counts, comma-separated (0: all cores)")->capture_default_str();
  sub->add_option("--steps", a->steps, "Timed steps per run")->capture_default_str();
  sub->add_option("--warmup", a->warmup, "Untimed steps before them (first-touch allocations, caches)")
      ->capture_default_str();
  sub->add_option("--dt", a->dt, "Time step h [s] (default: the preset's)");
  sub->add_option("--set", a->sets, "KEY=VALUE: set a scene parameter (repeatable)")->allow_extra_args(false);
  add_engine_options(*sub, a->engine);
  sub->add_option("--out", a->out, "CSV file (default: out/scale-SCENE.csv)");
  sub->add_flag("-q,--quiet", a->quiet, "No progress on stderr (the runs' lines, and on a terminal the progress line)");
  return planned_command<ScaleArgs>(a, plan_scale_command, execute_scale);
}

}  // namespace psys::cli
