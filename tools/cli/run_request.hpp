// A run as both front-ends ask for it: `psys run`'s options (run_plan.hpp adds
// its files, frames and --resume) and psys.run's keyword arguments
// (python/src/run.cpp) fill the same RunRequest, which one function checks and
// one makes into what is simulated, so that both refuse the same values with the
// same messages, in the same order, and run the same steps.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "cli/options.hpp"
#include "psys/simulation.hpp"

namespace psys::cli {

struct RunRequest {
  SceneArgs s;                            // SCENE, --n, --dt, --set and the toggles
  std::optional<std::string> integrator;  // none: the scene's, else the default (resolve_integrator)
  std::optional<std::int64_t> steps;      // --steps and --duration count from step 0
  std::optional<double> duration;
  int threads = 0;
  std::int64_t energy_every = 1;  // energy rows every K steps (0: first and last step only)
  EngineArgs engine;
};

// The request's own values, checked before anything is loaded: --steps and
// --duration (one of them), --dt, --threads, --energy-every, the engine's options
// and the integrator's name, in that order. SceneError naming the option.
void check_run_request(const RunRequest& r);

// The steps the request asks for at step size h: --steps, or --duration rounded
// to whole steps of h; `otherwise` if it gives neither.
std::int64_t requested_steps(const RunRequest& r, double h, std::int64_t otherwise);

// The steps of a run that gives neither --steps nor --duration.
inline constexpr std::int64_t kDefaultRunSteps = 1000;

// A run from step 0, checked whole: the scene, the engine's options (the
// integrator and the thread count included) and the run's length.
struct RunCore {
  Scene scene;
  SimulationOptions options;
  IntegratorSource integrator_source = IntegratorSource::default_integrator;
  std::int64_t steps = 0;  // the run's end, counted from step 0
  double h = 0.0;          // the scene's time step
  std::string source;      // where the scene came from: SCENE, a preset's name, a file
};

// A checked request (check_run_request) and the scene it names, loaded by the
// front-end, made into a run: the integrator resolved (the request's, the
// scene's, the default), the steps counted, the run's size checked against the
// memory limit (check_run_size, naming `source`).
RunCore plan_run_core(const RunRequest& r, Scene scene, std::string source);

// The energy at the start of a run from step 0, measured: also the first pair
// sweep, where a scene packed too densely is refused (SceneError naming `source`).
EnergyBreakdown measure_initial_energy(Simulation& sim, const std::string& source);

}  // namespace psys::cli
