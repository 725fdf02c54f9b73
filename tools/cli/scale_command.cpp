// psys scale PRESET --n 1000,10000,... [--integrator a,b] [--threads 1,2] --steps K:
// the same sized preset at each size, integrator and thread count; a CSV row per
// run with the time per step, the throughput and the share of every phase.
//
// Every option is checked before anything runs. The CSV is rewritten atomically
// after each run, so a scaling run stopped at any point leaves the rows it
// finished.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <sstream>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "cli/profile_report.hpp"
#include "cli/progress.hpp"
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
  std::string h =
      "scene,integrator,n,particles,threads,steps,seconds_per_step,particle_steps_per_second,"
      "seconds_per_particle_step,cg_iterations_per_step,status";
  for (int k = 0; k < kPhaseCount; ++k) h += ",share_" + std::string(to_string(Phase(k)));
  return h + ",share_unattributed";
}

// A run that blew up keeps its counts and status but no timings: they would time
// a broken simulation.
std::string csv_row(const std::string& scene, IntegratorKind integrator, std::int64_t n, const TimedRun& r) {
  if (r.status != "ok") {
    std::string row = csv_quote(scene) + "," + std::string(to_string(integrator)) + "," + std::to_string(n) + "," +
                      std::to_string(r.particles) + "," + std::to_string(r.threads) + "," + std::to_string(r.steps) +
                      ",,,,," + csv_quote(r.status);
    for (int k = 0; k <= kPhaseCount; ++k) row += ",";
    return row;
  }
  const double per_step = r.steps > 0 ? r.wall / double(r.steps) : 0.0;
  const double particle_steps = double(r.particles) * double(r.steps);
  std::string row = csv_quote(scene) + "," + std::string(to_string(integrator)) + "," + std::to_string(n) + "," +
                    std::to_string(r.particles) + "," + std::to_string(r.threads) + "," + std::to_string(r.steps) +
                    "," + measured(per_step) + "," + measured(r.wall > 0 ? particle_steps / r.wall : 0.0) + "," +
                    measured(particle_steps > 0 ? r.wall / particle_steps : 0.0) + "," + measured(r.cg_per_step) + "," +
                    csv_quote(r.status);
  double attributed = 0.0;
  for (int k = 0; k < kPhaseCount; ++k) {
    const double share = r.wall > 0 ? r.seconds[k] / r.wall : 0.0;
    attributed += share;
    row += "," + measured(share);
  }
  return row + "," + measured(r.wall > 0 ? 1.0 - attributed : 0.0);
}

int scale(const ScaleArgs& a) {
  // Options first: nothing runs or is written until all of them are valid.
  // Each integrator asked for; none asked for: one run per size and thread count
  // with the preset's own (resolve_integrator).
  std::vector<std::optional<IntegratorKind>> integrators;
  if (a.integrators)
    for (const std::string& name : split_list("--integrator", *a.integrators))
      integrators.push_back(parse_integrator_option("--integrator", name));
  else
    integrators.push_back(std::nullopt);
  const std::vector<std::int64_t> sizes = parse_int_list("--n", a.sizes, kPresetSizeRange);
  std::vector<int> threads;
  for (std::int64_t t : parse_int_list("--threads", a.threads, kThreadsRange)) threads.push_back(int(t));
  check_int_option("--steps", a.steps, kScaleStepsRange.min, kScaleStepsRange.max);
  check_int_option("--warmup", a.warmup, kWarmupRange.min, kWarmupRange.max);
  const SimulationOptions engine = engine_options(a.engine);
  if (a.dt && !(std::isfinite(*a.dt) && *a.dt > 0)) bad_option("--dt", "must be a positive finite number");
  const auto preset =
      std::find_if(presets().begin(), presets().end(), [&](const PresetInfo& p) { return p.name == a.scene; });
  if (preset == presets().end() || !preset->sized)
    bad_option(a.scene, "psys scale runs a sized preset (" + sized_preset_names("|") + ") at each --n");
  if (sizes.empty()) bad_option("--n", "give at least one size");
  ParameterOverrides overrides;
  for (const auto& s : a.sets) overrides.push_back(parse_override(s));
  if (a.dt) overrides.emplace_back("time_step", *a.dt);
  // Every size is built once before the first run: the --set values are checked,
  // and a size packed too densely for the pair sweep is refused (as psys run does)
  // instead of being recorded as a blow-up.
  for (std::int64_t n : sizes) {
    const Scene scene = load_scene_argument(a.scene, overrides, PresetOptions{Index(n)}, a.engine.max_memory_gib);
    for (const std::optional<IntegratorKind>& k : integrators)
      check_run_size(scene, resolve_integrator(k, scene).kind, a.steps + a.warmup, a.engine.max_memory_gib,
                     a.scene + " --n " + std::to_string(n));
    refuse_too_dense(scene, a.scene + " --n " + std::to_string(n));
  }
  const std::filesystem::path out =
      a.out.empty() ? std::filesystem::path("out") / ("scale-" + a.scene + ".csv") : std::filesystem::path(a.out);
  check_output_file("--out", out);
  std::error_code made;
  if (out.has_parent_path()) std::filesystem::create_directories(out.parent_path(), made);
  if (made) bad_option("--out", "cannot create the directory of " + out.string() + ": " + made.message());
  if (dry_run()) return kOk;  // the fuzzer's seam (commands.hpp)

  const std::size_t total = integrators.size() * sizes.size() * threads.size();
  std::size_t done = 0;
  bool any_blew_up = false;
  // On a terminal the run's line is the progress line's phase, and is printed
  // whole when the run is done; elsewhere its start is printed before it runs.
  Progress progress(a.quiet);
  progress.clear_on_signals();
  std::string csv = csv_header() + "\n";
  for (const std::optional<IntegratorKind>& requested : integrators)
    for (std::int64_t n : sizes)
      for (int t : threads) {
        ++done;
        Scene scene = load_scene_argument(a.scene, overrides, PresetOptions{Index(n)});
        const IntegratorKind integrator = resolve_integrator(requested, scene).kind;
        char what[256];
        std::snprintf(what, sizeof what, "[%zu/%zu] %s n=%lld threads=%d %s", done, total, a.scene.c_str(),
                      static_cast<long long>(n), t, std::string(to_string(integrator)).c_str());
        progress.phase(what);
        if (!a.quiet && !progress.active()) {
          std::fprintf(stderr, "%s ... ", what);
          std::fflush(stderr);
        }
        SimulationOptions opts = engine;
        opts.integrator = integrator;
        opts.threads = t;
        opts.keep_last_good = false;  // the state after a blow-up is not used
        progress.start(a.warmup + a.steps);
        // A mid-run TooManyPairs is a blow-up.
        const TimedRun r = time_steps(std::move(scene), opts, a.warmup, a.steps,
                                      [&](const Simulation& sim) { progress.update(sim.steps_taken(), sim.time()); });
        progress.clear();
        any_blew_up = any_blew_up || r.status != "ok";
        csv += csv_row(a.scene, integrator, n, r) + "\n";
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
                       static_cast<long long>(r.steps), r.status == "ok" ? "" : ": ",
                       r.status == "ok" ? "" : r.status.c_str());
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
  return [a] { return scale(*a); };
}

}  // namespace psys::cli
