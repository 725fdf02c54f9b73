// summary.json and psys run's closing line (run_summary.hpp).
#include "cli/run_summary.hpp"
#include "psys/scene_io.hpp"

#include <cstdio>
#include <iostream>

#include "cli/exit_codes.hpp"
#include "cli/outputs.hpp"
#include "cli/profile_report.hpp"

namespace psys::cli {

nlohmann::ordered_json neighbour_lists_json(const NeighbourListSummary& l) {
  return {
      {"builds", l.builds},
      {"steps_per_list", {{"mean", l.mean_steps()}, {"min", l.min_steps}, {"max", l.max_steps}, {"lists", l.lists}}}};
}

std::string describe(const NeighbourListSummary& l) {
  char line[200];
  std::snprintf(line, sizeof line,
                "neighbour lists: %lld built; a list lasted %.1f steps (min %lld, max %lld) of %lld replaced",
                static_cast<long long>(l.builds), l.mean_steps(), static_cast<long long>(l.min_steps),
                static_cast<long long>(l.max_steps), static_cast<long long>(l.lists));
  return line;
}

nlohmann::ordered_json summary_json(const Simulation& sim, const RunSummary& r) {
  const Scene& sc = sim.scene();
  nlohmann::ordered_json s;
  s["scene"] = sc.name;
  s["source"] = r.source;
  if (!r.resumed_from.is_null()) s["resumed_from"] = r.resumed_from;
  s["integrator"] = to_string(sim.integrator());
  s["integrator_source"] = to_string(r.integrator_source);
  s["dt"] = r.dt;
  s["steps_requested"] = r.steps_requested;
  s["steps"] = sim.steps_taken();
  s["time"] = sim.time();
  s["particles"] = sc.particles.size();
  s["springs"] = sc.springs.size();
  s["triangles"] = sc.triangles.size();
  s["planes"] = sc.planes.size();
  s["drag_springs"] = sc.drags.size();
  s["toggles"] = toggles_json(sc.toggles);
  s["threads"] = sim.threads();
  s["reorders"] = sim.reorders();
  s["neighbour_lists"] = neighbour_lists_json(sim.neighbour_lists());
  s["evaluations"] = {{"forces", sim.force_evaluations()}, {"jacobians", sim.jacobian_evaluations()}};
  if (!r.frames.is_null()) s["frames"] = r.frames;
  if (!r.checkpoint.empty()) s["checkpoint"] = r.checkpoint;
  s["wall_seconds"] = r.wall_seconds;
  const std::int64_t timed = steps_timed(sim, r);
  s["seconds_per_step"] = timed > 0 ? r.wall_seconds / double(timed) : 0.0;
  if (r.profile) s["profile"] = profile_json(*r.profile, ProfiledRun{r.wall_seconds, timed});
  s["initial_energy"] = energy_json(r.initial_energy);
  s["final_energy"] = energy_json(r.final_energy);
  if (integrator_info(sim.integrator()).implicit) {
    s["solver"] = solver_json(sim);
  }
  if (!r.output_error.empty()) s["output_error"] = r.output_error;
  if (r.signal != 0) s["interrupted_by"] = signal_name(r.signal);
  s["blew_up"] = r.blow_up.has_value();
  if (r.blow_up)
    s["blow_up"] = {{"step", r.blow_up->step},
                    {"time", r.blow_up->time},
                    {"particle", r.blow_up->particle_id},
                    {"reason", r.blow_up->reason},
                    {"last_good_step", sim.steps_taken()}};
  return s;
}

void write_trace(const Simulation& sim, const RunSummary& r, const Profiler& profiler, const std::string& trace,
                 bool memory_bound) {
  const Scene& sc = sim.scene();
  write_chrome_trace(trace, profiler,
                     {{"scene", sc.name},
                      {"integrator", std::string(to_string(sim.integrator()))},
                      {"integrator_source", std::string(to_string(r.integrator_source))},
                      {"particles", sc.particles.size()},
                      {"threads", sim.threads()},
                      {"dt", r.dt},
                      {"steps", sim.steps_taken()}});
  if (profiler.trace_truncated())
    std::cerr << "psys: warning: the trace kept only the first " << profiler.trace().size()
              << " intervals (trace_truncated in its otherData)"
              << (memory_bound ? ": the memory limit (--max-memory, or the memory available) holds no more" : "")
              << "\n";
}

void print_profile_report(const Simulation& sim, const RunSummary& r, const Profiler* profiler) {
  if (!profiler) return;
  print_profile_table(std::cout, *profiler, ProfiledRun{r.wall_seconds, steps_timed(sim, r)});
  if (const SolverSummary& ss = sim.solver_summary(); ss.steps > 0)
    std::cout << "implicit steps: " << ss.mean_linear_solves() << " linear solves (Newton iterations), "
              << ss.mean_line_search_evaluations() << " line-search evaluations and " << ss.mean_cg_iterations()
              << " CG iterations a step (at most " << ss.max_linear_solves << " solves and " << ss.max_cg_iterations
              << " CG iterations in one)\n";
  if (sim.neighbour_lists().builds > 0) std::cout << describe(sim.neighbour_lists()) << "\n";
}

const char* signal_name(int signal) { return signal == SIGINT ? "SIGINT" : "SIGTERM"; }

int close_run(const Simulation& sim, const RunSummary& r, const RunEnd& end) {
  const Scene& sc = sim.scene();
  // Solves that missed their tolerance are counted, not fatal (--require-convergence
  // makes them so), but their steps are approximate: say so, whatever else ends the run.
  if (const SolverSummary& ss = sim.solver_summary(); ss.unconverged_steps > 0)
    std::cerr << "psys: warning: " << ss.unconverged_steps << " of " << ss.steps
              << " implicit steps did not reach cg_tolerance " << sc.params.cg_tolerance << " (worst relative residual "
              << ss.worst_residual << ", at most " << ss.max_cg_iterations
              << " CG iterations a step, cg_max_iterations " << sc.params.cg_max_iterations
              << "); those steps are approximate: raise cg_max_iterations, try --preconditioner amg, or stop at the "
                 "first with --require-convergence\n";
  if (const SolverSummary& ss = sim.solver_summary(); ss.newton_unconverged_steps > 0)
    std::cerr << "psys: warning: " << ss.newton_unconverged_steps << " of " << ss.steps
              << " implicit steps did not converge to newton_tolerance " << sim.options().implicit.newton_tolerance
              << " (at most " << ss.max_linear_solves
              << " linear solves a step); those steps are approximate: raise --newton, or stop at the first with "
                 "--require-convergence\n";
  const std::string outputs_note = end.out_dir.empty() ? "" : ", the outputs are complete up to it";
  if (!r.output_error.empty()) {
    const bool early = sim.steps_taken() < end.steps;
    std::cerr << "psys: error: an output could not be written: " << r.output_error << "; "
              << (early ? "stopped at step " + std::to_string(sim.steps_taken()) + " of " + std::to_string(end.steps)
                        : "the run took its " + std::to_string(end.steps) + " steps")
              << (end.out_dir.empty() ? "" : ", the other outputs are complete up to it")
              << (end.resume_checkpoint.empty() ? ""
                                                : "; continue from step " + std::to_string(end.resume_step) +
                                                      " with psys run --resume " + end.resume_checkpoint)
              << "\n";
    return kOutputError;
  }
  if (r.signal != 0 && !r.blow_up) {
    std::cerr << "psys: stopped by " << signal_name(r.signal) << " after step " << sim.steps_taken() << " of "
              << end.steps << outputs_note
              << (end.stop_checkpoint.empty() ? "" : "; continue with psys run --resume " + end.stop_checkpoint)
              << "\n";
    return kSignalled + r.signal;
  }
  if (r.blow_up) {
    std::cerr << "psys: " << describe(*r.blow_up) << "; stopped, outputs hold steps 0.." << sim.steps_taken()
              << (end.stop_checkpoint.empty() ? "" : "; the last good state is in " + end.stop_checkpoint) << "\n";
    return kBlowUp;
  }
  if (!end.quiet)
    std::cerr << printable_text(sc.name) << ": " << sim.steps_taken() << " steps of " << to_string(sim.integrator())
              << (r.integrator_source == IntegratorSource::scene ? " (the scene's integrator)" : "") << " (h = " << r.dt
              << ", " << sc.particles.size() << " particles, " << sim.threads() << " threads) in " << r.wall_seconds
              << " s; energy " << r.initial_energy.total() << " -> " << r.final_energy.total()
              << (end.out_dir.empty() ? "" : "; wrote " + end.out_dir.string()) << "\n";
  return kOk;
}

}  // namespace psys::cli
