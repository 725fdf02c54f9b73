// A run as both front-ends ask for it (run_request.hpp).
#include "cli/run_request.hpp"

#include <cmath>

namespace psys::cli {

void check_run_request(const RunRequest& r) {
  // The command line's parser refuses both itself (CLI11's excludes); Python's
  // keyword arguments are told here.
  if (r.steps && r.duration) bad_option("--duration", "excludes --steps");
  check_dt_option(r.s.dt);
  if (r.steps) check_int_option("--steps", *r.steps, kRunStepsRange);
  if (r.duration && !(std::isfinite(*r.duration) && *r.duration >= 0))
    bad_option("--duration", "must be a non-negative finite number");
  check_threads_option("--threads", r.threads);
  check_int_option("--energy-every", r.energy_every, kEnergyEveryRange);
  (void)engine_options(r.engine);
  (void)requested_integrator("--integrator", r.integrator);
}

std::int64_t requested_steps(const RunRequest& r, double h, std::int64_t otherwise) {
  if (r.steps) return *r.steps;
  if (r.duration) return duration_steps("--duration", *r.duration, h);
  return otherwise;
}

RunCore plan_run_core(const RunRequest& r, Scene scene, std::string source) {
  RunCore c;
  c.options = engine_options(r.engine);
  const IntegratorChoice choice = resolve_integrator(requested_integrator("--integrator", r.integrator), scene);
  c.options.integrator = choice.kind;
  c.integrator_source = choice.source;
  c.h = scene.params.time_step;
  c.steps = requested_steps(r, c.h, kDefaultRunSteps);
  check_run_size(scene, c.options.integrator, c.steps, r.engine.max_memory_gib, source);
  c.options.threads = r.threads;
  c.scene = std::move(scene);
  c.source = std::move(source);
  return c;
}

EnergyBreakdown measure_initial_energy(Simulation& sim, const std::string& source) {
  try {
    return sim.energy();
  } catch (const TooManyPairs& e) {
    throw SceneError(source, "", e.what());
  }
}

}  // namespace psys::cli
