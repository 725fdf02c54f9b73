// The runs of the work-precision study (psys/accuracy.hpp) as psys accuracy makes
// them, and a reference read from a final.csv: shared by psys accuracy and
// psys.accuracy, whose runs go through psys.run (the same step loop, run_loop.hpp,
// so the same states).
#pragma once

#include <string>

#include "cli/run_loop.hpp"
#include "psys/accuracy.hpp"
#include "psys/scene.hpp"
#include "psys/simulation.hpp"

namespace psys::cli {

// psys accuracy's options (psys.accuracy's arguments) as the study's settings:
// `integrators` comma-separated (each once), the range [dt_min, dt_max] of
// --dt-range (0 < A < B, B at most kMaxTimeStep, the reference's A / 8 at least
// kMinTimeStep), --points, --duration (> 0, at most 10^8 steps of A) and
// --repeats in their ranges. SceneError naming the option otherwise.
AccuracySettings accuracy_settings(const std::string& integrators, double dt_min, double dt_max, std::int64_t points,
                                   double duration, std::int64_t repeats);

// The study of `scene` with these settings fits the machine: each run passes
// check_run_size (the tested ones at their most steps, the reference at its
// bound), and the positions the study holds until its end (every tested run's
// and the reference's last two) fit the memory limit. SceneError naming
// `source` or --points otherwise.
void check_accuracy_size(const Scene& scene, const AccuracySettings& settings, const std::string& source);

// One run of `scene` as psys run --integrator I --dt H --steps N makes it (the
// energy measured at the first and last step only): its positions at the end by
// increasing id, total energy, blow-up, wall time of the step loop and
// evaluations. `hooks` sees every step (progress); `options` gives everything
// but the integrator and the step.
AccuracyResult run_for_accuracy(const Scene& scene, SimulationOptions options, const AccuracyRun& run,
                                StepHooks& hooks);

// A reference from a final.csv that psys run wrote (`id,x,y,vx,vy`, a row per
// particle) for the particles of `scene`: its positions by increasing id and the
// total energy of that state (positions and velocities) at time `time`.
// SceneError naming `option` and the file for a file that cannot be read, is not
// such a CSV, or holds other particles (another count, or ids the scene has not).
AccuracyReference read_accuracy_reference(const std::string& option, const std::string& path, const Scene& scene,
                                          double time);

// The particles' positions by increasing id.
std::vector<Vec2> positions_by_id(const Particles& p);

}  // namespace psys::cli
