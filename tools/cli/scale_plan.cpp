#include "cli/scale_plan.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "psys/presets.hpp"

namespace psys::cli {

ScalePlan plan_scale(const ScaleRequest& r) {
  ScalePlan p;
  p.scene = r.scene;
  // Each integrator asked for; none asked for: one run per size and thread count
  // with the preset's own (resolve_integrator).
  if (r.integrators)
    for (const std::string& name : split_list("--integrator", *r.integrators))
      p.integrators.push_back(parse_integrator_option("--integrator", name));
  else
    p.integrators.push_back(std::nullopt);
  p.sizes = parse_int_list("--n", r.sizes, kPresetSizeRange);
  for (std::int64_t t : parse_int_list("--threads", r.threads, kThreadsRange)) p.threads.push_back(int(t));
  check_int_option("--steps", r.steps, kScaleStepsRange);
  check_int_option("--warmup", r.warmup, kWarmupRange);
  p.steps = r.steps;
  p.warmup = r.warmup;
  p.engine = engine_options(r.engine);
  p.engine.keep_last_good = false;  // the state after a blow-up is not used
  p.max_memory_gib = r.engine.max_memory_gib;
  if (r.dt && !(std::isfinite(*r.dt) && *r.dt > 0)) bad_option("--dt", "must be a positive finite number");
  const auto preset =
      std::find_if(presets().begin(), presets().end(), [&](const PresetInfo& i) { return i.name == r.scene; });
  if (preset == presets().end() || !preset->sized)
    bad_option(r.scene, "psys scale runs a sized preset (" + sized_preset_names("|") + ") at each --n");
  if (p.sizes.empty()) bad_option("--n", "give at least one size");
  p.overrides = parse_overrides(r.overrides, r.sets);
  if (r.dt) p.overrides.emplace_back("time_step", *r.dt);
  // Every size is built once before the first run: the --set values are checked,
  // and a size packed too densely for the pair sweep is refused (as psys run does)
  // instead of being recorded as a blow-up.
  p.resolved.assign(p.integrators.size(), std::vector<IntegratorKind>(p.sizes.size()));
  for (std::size_t j = 0; j < p.sizes.size(); ++j) {
    const std::int64_t n = p.sizes[j];
    const Scene scene = load_scene_argument(r.scene, p.overrides, PresetOptions{Index(n)}, p.max_memory_gib);
    for (std::size_t i = 0; i < p.integrators.size(); ++i) {
      p.resolved[i][j] = resolve_integrator(p.integrators[i], scene).kind;
      check_run_size(scene, p.resolved[i][j], p.steps + p.warmup, p.max_memory_gib,
                     r.scene + " --n " + std::to_string(n));
    }
    refuse_too_dense(scene, r.scene + " --n " + std::to_string(n));
  }
  return p;
}

const std::vector<std::string>& scale_timing_names() {
  static const std::vector<std::string> names = {"seconds_per_step", "particle_steps_per_second",
                                                 "seconds_per_particle_step", "cg_iterations_per_step"};
  return names;
}

const std::vector<std::string>& scale_share_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> v;
    for (int k = 0; k < kPhaseCount; ++k) v.push_back("share_" + std::string(to_string(Phase(k))));
    v.push_back("share_unattributed");
    return v;
  }();
  return names;
}

ScaleRow run_scale(const ScalePlan& p, std::size_t i, std::size_t j, int threads,
                   const std::function<void(const Simulation&)>& after_step) {
  const std::int64_t n = p.sizes[j];
  Scene scene = load_scene_argument(p.scene, p.overrides, PresetOptions{Index(n)});
  SimulationOptions opts = p.engine;
  opts.integrator = p.resolved[i][j];
  opts.threads = threads;
  // A mid-run TooManyPairs is a blow-up.
  const TimedRun r = time_steps(std::move(scene), opts, p.warmup, p.steps, after_step);
  ScaleRow row;
  row.scene = p.scene;
  row.integrator = opts.integrator;
  row.n = n;
  row.particles = r.particles;
  row.threads = r.threads;
  row.steps = r.steps;
  row.wall = r.wall;
  row.status = r.status;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  if (!row.ok()) {
    row.timing.assign(scale_timing_names().size(), nan);
    row.shares.assign(scale_share_names().size(), nan);
    return row;
  }
  const double particle_steps = double(r.particles) * double(r.steps);
  row.timing = {r.steps > 0 ? r.wall / double(r.steps) : 0.0, r.wall > 0 ? particle_steps / r.wall : 0.0,
                particle_steps > 0 ? r.wall / particle_steps : 0.0, r.cg_per_step};
  double attributed = 0.0;
  for (int k = 0; k < kPhaseCount; ++k) {
    const double share = r.wall > 0 ? r.seconds[std::size_t(k)] / r.wall : 0.0;
    attributed += share;
    row.shares.push_back(share);
  }
  row.shares.push_back(r.wall > 0 ? 1.0 - attributed : 0.0);
  return row;
}

}  // namespace psys::cli
