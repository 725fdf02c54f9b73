// psys run SCENE [options]: runs a simulation and writes its outputs.
//
// Order of work, so that bad input never leaves anything behind: parse and check
// every option, load and validate the scene (run_plan.cpp) and make the
// Simulation (prepare_run, all that a check of the command line runs), and only
// then create the outputs (run_outputs.cpp) and start stepping (run_loop.cpp);
// summary.json and the closing line (run_summary.cpp) at the end.
#include <algorithm>
#include <iostream>
#include <memory>
#include <optional>

#include "cli/cli_options.hpp"
#include "cli/commands.hpp"
#include "cli/progress.hpp"
#include "cli/run_loop.hpp"
#include "cli/run_outputs.hpp"
#include "cli/run_plan.hpp"
#include "cli/run_summary.hpp"
#include "psys/atomic_file.hpp"
#include "psys/simulation.hpp"

namespace psys::cli {

namespace {

void print_parameters() {
  std::cout << "Scene parameters (scene files: \"parameters\"; command line: --set NAME=VALUE):\n";
  const Parameters defaults;
  for (const auto& p : parameter_table())
    std::cout << "  " << p.name << " [" << p.unit << "] default " << defaults.*(p.member) << ": " << p.meaning << "\n";
}

// One line per row of the integrators table, docs/cli.md's table of integrators.
void print_integrators() {
  std::cout << "Integrators (command line: --integrator NAME; scene files: \"integrator\"):\n";
  for (const IntegratorInfo& i : integrators())
    std::cout << "  " << i.name << ": " << i.title << ", order " << i.order << ", "
              << (i.implicit ? "implicit" : "explicit") << (i.symplectic ? ", symplectic" : "") << ", "
              << i.force_evaluations << " force evaluation" << (i.force_evaluations == 1 ? "" : "s")
              << " a step: " << i.help << "\n";
}

// The events a --trace may hold: what the memory limit (--max-memory, else the
// memory available) leaves beside the run's estimate and the trace file's write
// buffer, at most kDefaultTraceEvents. The file is written as it is formatted,
// never held whole, so that the events are what the trace holds in memory.
std::size_t trace_event_limit(const Simulation& sim, double max_memory_gib) {
  // An event in the profiler's deque: the event and its share of the deque's map.
  constexpr std::uint64_t kEventBytes = sizeof(TraceEvent) + 8;
  const std::uint64_t have = memory_limit_bytes(max_memory_gib);
  const std::uint64_t other = estimated_run_bytes(sim.scene(), sim.integrator()) + kAtomicFileBufferBytes;
  const std::uint64_t events = have > other ? (have - other) / kEventBytes : 0;
  return std::size_t(std::min<std::uint64_t>(events, kDefaultTraceEvents));
}

// psys run's hooks into the step loop: its outputs, the progress line and the signals.
class RunHooks final : public StepHooks {
 public:
  RunHooks(RunOutputs& outputs, const StopOnSignals& signals, Progress& progress)
      : outputs_(outputs), signals_(signals), progress_(progress) {}
  // A signal, or an output that could not be written before the first step.
  bool stop_requested() override { return signals_.signal() != 0 || outputs_.failed(); }
  void stepped(const Simulation& sim) override { progress_.update(sim.steps_taken(), sim.time()); }
  void energy_row(std::int64_t step, double time, const EnergyBreakdown& e) override {
    outputs_.energy_row(step, time, e);
  }
  bool after_step(Simulation& sim, EnergyTrack& energy) override { return outputs_.after_step(sim, energy); }

 private:
  RunOutputs& outputs_;
  const StopOnSignals& signals_;
  Progress& progress_;
};

// --help-parameters and --help-integrators list and exit: there is no run to plan.
bool lists_only(const RunArgs& a) { return a.help_parameters || a.help_integrators; }

// A run ready to step: its plan, the Simulation made from it (with a resumed
// run's state) and the energy at its start. Making one checks everything and
// writes nothing.
struct ReadyRun {
  RunPlan plan;
  std::unique_ptr<Simulation> sim;
  EnergyTrack energy;
};

ReadyRun prepare_run(const RunArgs& a) {
  ReadyRun r;
  r.plan = make_run_plan(a);
  r.sim = std::make_unique<Simulation>(std::move(r.plan.scene), r.plan.options);
  restore_state(*r.sim, r.plan);
  r.energy.e0 = initial_energy(*r.sim, r.plan);
  return r;
}

// The run of a ready one: its outputs, the steps, summary.json and the closing line.
int execute_run(const RunArgs& a, ReadyRun& ready) {
  RunPlan& plan = ready.plan;
  Simulation& sim = *ready.sim;
  EnergyTrack& energy = ready.energy;
  // Everything is valid: outputs may be created from here on.
  std::optional<Profiler> profiler;
  const std::size_t trace_events = trace_event_limit(sim, a.engine.max_memory_gib);
  if (a.profile || !a.trace.empty()) profiler.emplace(!a.trace.empty(), trace_events);
  Profiler* const prof = profiler ? &*profiler : nullptr;
  RunOutputs outputs(plan, sim, energy.e0, prof);
  const std::optional<ResumePoint>& resume = plan.resume;
  energy.last = resume ? resume->e_last : energy.e0;
  energy.last_step = resume ? resume->last_energy_step : 0;
  energy.last_row = resume ? resume->last_energy_row : 0;

  const LoopSettings loop{plan.steps, plan.outputs.energy_every, outputs.energy_rows(), prof};
  const StopOnSignals signals;
  Progress progress(a.quiet);  // on a terminal: steps, time, rate and ETA, erased after the loop
  progress.start(plan.steps, sim.steps_taken());
  RunHooks hooks(outputs, signals, progress);
  const double wall = run_steps(sim, loop, energy, hooks);
  progress.clear();
  std::optional<BlowUp> blow = run_blow_up(sim, energy);
  if (!blow) blow = outputs.frame_failure();
  const std::string stop_checkpoint = outputs.stop_checkpoint(sim, energy, blow.has_value(), signals.signal() != 0);
  close_energy(sim, loop, energy, hooks);
  outputs.finish(sim, energy);

  RunSummary r;
  r.source = plan.source;
  r.integrator_source = plan.integrator_source;
  r.dt = plan.h;
  r.steps_requested = plan.steps;
  r.first_step = resume ? resume->step : 0;
  r.wall_seconds = wall;
  r.profile = a.profile ? prof : nullptr;
  r.initial_energy = energy.e0;
  r.final_energy = energy.last;
  r.blow_up = blow;
  if (resume) r.resumed_from = {{"checkpoint", resume->checkpoint}, {"step", resume->step}};
  r.frames = outputs.frames_json();
  r.output_error = outputs.output_error();
  const std::string resume_from = outputs.resume_checkpoint(sim);
  r.checkpoint = stop_checkpoint.empty() ? resume_from : stop_checkpoint;
  r.signal = signals.signal();
  // Output errors are reported by close_run (exit 1), a later one after an
  // earlier rather than instead of it; the trace goes first, so that
  // summary.json says if it failed.
  if (!a.trace.empty()) {
    try {
      write_trace(sim, r, *prof, a.trace, trace_events < kDefaultTraceEvents);
    } catch (const std::exception& e) {
      if (r.output_error.empty()) r.output_error = e.what();
    }
  }
  if (!plan.outputs.dir.empty()) {
    try {
      write_file_atomically(plan.outputs.dir / "summary.json", summary_json(sim, r).dump(2) + "\n");
    } catch (const std::exception& e) {
      if (r.output_error.empty()) r.output_error = e.what();
    }
  }
  if (a.profile) print_profile_report(sim, r, prof);
  r.signal = signals.signal();
  return close_run(sim, r,
                   RunEnd{plan.steps, plan.outputs.dir, stop_checkpoint, a.quiet, resume_from,
                          resume_from.empty() ? 0 : outputs.resume_checkpoint_step()});
}

int run(const RunArgs& a) {
  if (a.help_parameters) {
    print_parameters();
    return kOk;
  }
  if (a.help_integrators) {
    print_integrators();
    return kOk;
  }
  ReadyRun ready = prepare_run(a);
  return execute_run(a, ready);
}

}  // namespace

Command add_run_command(CLI::App& app) {
  auto a = std::make_shared<RunArgs>();
  CLI::App* sub = app.add_subcommand("run", "Run a simulation (SCENE: a preset name or a scene file)");
  sub->add_option("SCENE", a->s.scene, "Preset name (see `psys scene --list`) or scene file (.json)");
  add_integrator_option(*sub, a->integrator);
  add_scene_options(*sub, a->s);
  auto* steps = sub->add_option("--steps", a->steps, "Number of steps (default 1000)");
  sub->add_option("--duration", a->duration, "Simulated time [s], rounded to whole steps")->excludes(steps);
  sub->add_flag("--help-parameters", a->help_parameters, "List the scene parameters and exit");
  sub->add_flag("--help-integrators", a->help_integrators, "List the integrators and exit");
  sub->add_option("--threads", a->threads, "Worker threads (0: all cores)")->capture_default_str();
  add_engine_options(*sub, a->engine);
  sub->add_option("--out", a->out, "Output directory: summary.json, energy.csv, final.csv[, trajectory.csv]");
  sub->add_option("--every", a->every, "Write trajectory.csv every K steps (0: none)")->capture_default_str();
  sub->add_option("--energy-every", a->energy_every, "Write energy.csv every K steps (0: first and last only)")
      ->capture_default_str();
  sub->add_flag("--profile", a->profile,
                "Time every phase of the steps; print a table at the end and add it to summary.json");
  sub->add_option("--trace", a->trace,
                  "Write the phases of every step as a Chrome / Perfetto trace (trace-event JSON) to FILE");
  sub->add_option("--vtk", a->vtk,
                  "Write ParaView files into DIR: one .vtp per frame (binary) and series.pvd with their times");
  sub->add_option("--render", a->render, "Draw frames into DIR as PNG (frame_000000.png, ...)");
  sub->add_option("--render-size", a->render_size, "Frame size WxH in pixels")->capture_default_str();
  sub->add_flag("--show-forces", a->show_forces, "Draw force arrows on the rendered frames");
  sub->add_option("--frame-every", a->frame_every,
                  "Steps between frames (default: 1/30 s of simulated time; the last step always has one)");
  sub->add_option("--video", a->video, "Assemble the rendered frames into FILE (.mp4 or .gif) with ffmpeg");
  sub->add_option("--fps", a->fps, "Frames per second of --video")->capture_default_str();
  sub->add_option("--checkpoint-every", a->checkpoint_every,
                  "Write the whole state to DIR/checkpoint.bin every K steps (atomically; 0: only when stopped by a "
                  "signal)")
      ->capture_default_str();
  sub->add_option("--resume", a->resume,
                  "Continue the run that wrote checkpoint FILE to its end (or to --steps / --duration, counted from "
                  "step 0), appending to its outputs in the checkpoint's directory; with another --out, new outputs "
                  "from the checkpoint's step on, without frames");
  sub->add_flag("-q,--quiet", a->quiet, "No progress line (on a terminal) and no closing line on stderr");
  sub->callback([a, sub] {
    refuse_empty_values(*sub);  // before SCENE is missed: --resume '' names --resume
    if (a->s.scene.empty() && !a->help_parameters && !a->help_integrators && a->resume.empty())
      throw CLI::RequiredError("SCENE");
    for (const CLI::Option* o : sub->get_options())
      if (o->count() > 0) a->given.push_back(o->get_name());
  });
  const auto check = [a] {
    if (!lists_only(*a)) (void)prepare_run(*a);
    return int(kOk);
  };
  return {[a] { return run(*a); }, check};
}

}  // namespace psys::cli
