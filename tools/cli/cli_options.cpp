#include "cli/cli_options.hpp"

namespace psys::cli {

void refuse_empty_values(const CLI::App& sub) {
  for (const CLI::Option* o : sub.get_options()) {
    if (o->get_expected_max() == 0) continue;  // a flag: takes no value
    for (const std::string& value : o->results())
      if (value.empty()) bad_option(o->get_name(), kEmptyValue);
  }
}

void add_integrator_option(CLI::App& sub, std::optional<std::string>& value) {
  sub.add_option("--integrator", value,
                 integrator_names("|") + " (default: the scene's \"integrator\", else " +
                     std::string(to_string(kDefaultIntegrator)) + ")");
}

void add_scene_options(CLI::App& sub, SceneArgs& a) {
  sub.add_option("--n", a.n, "Particle count of a sized preset (" + sized_preset_names() + ")");
  sub.add_option("--dt", a.dt, "Time step h [s] (default: the scene's time_step)");
  for (std::size_t k = 0; k < toggle_table().size(); ++k) {
    const ToggleInfo& t = toggle_table()[k];
    sub.add_option("--" + std::string(t.name), a.toggles[k],
                   std::string(t.help) + ": " + toggle_values_text(t) + " (default: the scene's)");
  }
  sub.add_option("--set", a.sets, "KEY=VALUE: set a scene parameter (repeatable; see psys run --help-parameters)")
      ->allow_extra_args(false);  // one KEY=VALUE per --set, so SCENE can follow
}

void add_engine_options(CLI::App& sub, EngineArgs& a) {
  sub.add_flag("--pin-threads", a.pin_threads, "Pin each worker thread to its own CPU");
  sub.add_option("--reorder-every", a.reorder_every,
                 "With the repulsion on, sort the particle arrays by grid cell every K steps (0: never); "
                 "outputs keep the ids")
      ->capture_default_str();
  sub.add_option("--preconditioner", a.preconditioner,
                 "Implicit step: none|jacobi|block-jacobi|amg|auto (auto: " + auto_preconditioner_rule() + ")")
      ->capture_default_str();
  sub.add_option("--newton", a.newton,
                 "Implicit step: auto (Newton iterations until converged), or K linear solves per step "
                 "(1: the linearised step; more: up to K - 1 Newton iterations)")
      ->capture_default_str();
  sub.add_option("--newton-tolerance", a.newton_tolerance,
                 "Implicit step: Newton converges at this acceleration residual, relative to the step's "
                 "RMS acceleration plus gravity")
      ->capture_default_str();
  sub.add_option("--matrix-precision", a.matrix_precision,
                 "Implicit step: system matrix values in double or float (vectors stay double)")
      ->capture_default_str();
  sub.add_option("--warm-start", a.warm_start,
                 "Implicit step: CG's first guess: none, previous (last dv) or extrapolated (2 dv[n-1] - dv[n-2])")
      ->capture_default_str();
  sub.add_flag("--require-convergence", a.require_convergence,
               "Implicit step: a CG solve that misses its tolerance stops the run (exit 3)");
  sub.add_option("--max-memory", a.max_memory_gib,
                 "Refuse a run estimated to need more than this many GiB (0: the memory available now)")
      ->capture_default_str();
  sub.add_option("--grain", a.grain, "Items per parallel task")->capture_default_str();
  sub.add_option("--serial-below", a.serial_below, "Stages with fewer items run serially")->capture_default_str();
}

}  // namespace psys::cli
