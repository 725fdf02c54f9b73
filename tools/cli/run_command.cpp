// psys run SCENE [options]: runs a simulation and writes its outputs.
//
// Order of work, so that bad input never leaves anything behind: parse and check
// every option, load and validate the scene, and only then create the output
// directory and start stepping.
#include <csignal>

#include <atomic>
#include <chrono>
#include <cmath>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "cli/profile_report.hpp"
#include "cli/render.hpp"
#include "cli/scene_source.hpp"
#include "cli/vtk_output.hpp"
#include "psys/simulation.hpp"

namespace psys::cli {

namespace {

// SIGINT / SIGTERM during the step loop: the current step finishes, the loop
// stops, and every output is written as at a normal end. The handler is reset
// by the first signal, so a second one kills at once.
std::atomic<int> g_stop_signal{0};
extern "C" void on_stop_signal(int sig) { g_stop_signal.store(sig); }

class StopOnSignals {
 public:
  StopOnSignals() {
    g_stop_signal.store(0);
    struct sigaction sa {};
    sa.sa_handler = on_stop_signal;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESETHAND;
    sigaction(SIGINT, &sa, &old_int_);
    sigaction(SIGTERM, &sa, &old_term_);
  }
  ~StopOnSignals() {
    sigaction(SIGINT, &old_int_, nullptr);
    sigaction(SIGTERM, &old_term_, nullptr);
  }
  StopOnSignals(const StopOnSignals&) = delete;
  StopOnSignals& operator=(const StopOnSignals&) = delete;
  int signal() const { return g_stop_signal.load(); }

 private:
  struct sigaction old_int_ {
  }, old_term_{};
};

struct RunArgs {
  std::string scene;
  std::string integrator = "symplectic-euler";
  std::optional<double> dt;
  std::optional<std::int64_t> steps;
  std::optional<double> duration;
  std::string external, collisions, area, repulsion;  // empty: as the scene says
  std::vector<std::string> sets;
  int threads = 0;
  std::string out;
  std::int64_t every = 0;
  std::int64_t energy_every = 1;
  std::optional<Index> n;
  EngineArgs engine;
  bool quiet = false;
  bool help_parameters = false;
  bool profile = false;
  std::string trace;
  std::string vtk, render, video, render_size = "800x800";
  std::int64_t frame_every = 0;  // 0: steps per 1/30 s of simulated time
  int fps = 30;
  bool show_forces = false;
};

bool parse_on_off(const std::string& option, const std::string& value) {
  if (value == "on") return true;
  if (value == "off") return false;
  bad_option(option, "expected on or off, got \"" + value + "\"");
}

void print_parameters() {
  std::cout << "Scene parameters (scene files: \"parameters\"; command line: --set NAME=VALUE):\n";
  const Parameters defaults;
  for (const auto& p : parameter_table())
    std::cout << "  " << p.name << " [" << p.unit << "] default " << defaults.*(p.member) << ": " << p.meaning << "\n";
}

nlohmann::ordered_json energy_json(const EnergyBreakdown& e) {
  nlohmann::ordered_json j;
  j["kinetic"] = e.kinetic;
  j["potential"] = e.potential_total();
  j["total"] = e.total();
  nlohmann::ordered_json by_kind;
  for (ForceKind k : kAllForceKinds) by_kind[std::string(to_string(k))] = e.potential[int(k)];
  j["potential_by_force"] = by_kind;
  return j;
}

int run(const RunArgs& a) {
  if (a.help_parameters) {
    print_parameters();
    return kOk;
  }
  // Options first.
  const IntegratorKind kind = parse_integrator_option("--integrator", a.integrator);
  if (a.dt && !(std::isfinite(*a.dt) && *a.dt > 0)) bad_option("--dt", "must be a positive finite number");
  if (a.steps && *a.steps < 0) bad_option("--steps", "must be >= 0");
  if (a.duration && !(std::isfinite(*a.duration) && *a.duration >= 0))
    bad_option("--duration", "must be a non-negative finite number");
  if (a.threads < 0) bad_option("--threads", "must be >= 0 (0: all cores)");
  if (a.every < 0) bad_option("--every", "must be >= 0 (0: no trajectory)");
  if (a.energy_every < 0) bad_option("--energy-every", "must be >= 0 (0: first and last step only)");
  if (a.every > 0 && a.out.empty()) bad_option("--every", "needs --out DIR");
  if (a.frame_every < 0) bad_option("--frame-every", "must be >= 0 (0: every 1/30 s of simulated time)");
  if (a.fps < 1 || a.fps > 240) bad_option("--fps", "must be in [1, 240]");
  int render_w = 0, render_h = 0;
  {
    char x = 0;
    std::istringstream in(a.render_size);
    if (!(in >> render_w >> x >> render_h) || x != 'x' || !in.eof() || render_w < 16 || render_h < 16 ||
        render_w > 16384 || render_h > 16384)
      bad_option("--render-size", "expected WxH with 16 <= W, H <= 16384, got \"" + a.render_size + "\"");
  }
  if (!a.video.empty()) {
    const std::string ext = std::filesystem::path(a.video).extension().string();
    if (ext != ".mp4" && ext != ".gif") bad_option("--video", "must end in .mp4 or .gif, got \"" + a.video + "\"");
    if (a.render.empty()) bad_option("--video", "needs --render DIR (the frames it is made of)");
  }
  if (a.show_forces && a.render.empty()) bad_option("--show-forces", "needs --render DIR");
  for (const auto& [option, path] : {std::pair{"--vtk", a.vtk}, std::pair{"--render", a.render}})
    if (!path.empty() && std::filesystem::exists(path) && !std::filesystem::is_directory(path))
      bad_option(option, path + " exists and is not a directory");
  if (!a.trace.empty() && std::filesystem::is_directory(a.trace))
    bad_option("--trace", a.trace + " is a directory (give a file name)");
  SimulationOptions opts = engine_options(a.engine);
  ParameterOverrides overrides;
  for (const auto& s : a.sets) overrides.push_back(parse_override(s));
  if (a.dt) overrides.emplace_back("time_step", *a.dt);

  Scene scene = load_scene_argument(a.scene, overrides, PresetOptions{a.n});
  if (!a.external.empty())
    scene.toggles.external = parse_choice<ExternalForce>(
        "--external", a.external, std::array{ExternalForce::none, ExternalForce::center, ExternalForce::gravity});
  if (!a.collisions.empty())
    scene.toggles.collisions = parse_choice<CollisionMode>(
        "--collisions", a.collisions, std::array{CollisionMode::none, CollisionMode::force, CollisionMode::impulse});
  if (!a.area.empty()) scene.toggles.area = parse_on_off("--area", a.area);
  if (!a.repulsion.empty()) scene.toggles.repulsion = parse_on_off("--repulsion", a.repulsion);

  const double h = scene.params.time_step;
  const std::int64_t steps = a.steps ? *a.steps : a.duration ? std::llround(*a.duration / h) : 1000;
  if (a.duration && double(steps) > 1e12) bad_option("--duration", "needs more than 10^12 steps at this dt");

  opts.integrator = kind;
  opts.threads = a.threads;
  Simulation sim(std::move(scene), opts);
  const Scene& sc = sim.scene();
  EnergyBreakdown e0;
  try {
    e0 = sim.energy();  // also the first pair sweep: a scene packed too densely is refused here
  } catch (const TooManyPairs& e) {
    throw SceneError(a.scene, "", e.what());
  }

  // Everything is valid: outputs may be created from here on. The frame writers
  // first: their directories are the ones most likely to be refused.
  // Frames (ParaView files, rendered PNGs) at step 0, every frame_every steps and
  // at the last step.
  const std::int64_t frame_every =
      a.frame_every > 0 ? a.frame_every : std::max<std::int64_t>(1, std::llround(1.0 / (30.0 * h)));
  std::optional<VtkSeries> vtk;
  std::optional<FrameRenderer> renderer;
  try {
    if (!a.vtk.empty()) vtk.emplace(a.vtk);
    if (!a.render.empty()) {
      std::filesystem::create_directories(a.render);
      // Frames of an earlier run in the same directory would end up in --video.
      for (const auto& f : std::filesystem::directory_iterator(a.render))
        if (f.path().filename().string().rfind("frame_", 0) == 0 && f.path().extension() == ".png")
          std::filesystem::remove(f.path());
      RenderOptions ro;
      ro.width = render_w;
      ro.height = render_h;
      ro.show_forces = a.show_forces;
      renderer.emplace(ro);
    }
  } catch (const std::exception& e) {
    throw SceneError(vtk || a.vtk.empty() ? "--render" : "--vtk", "", e.what());
  }
  const std::filesystem::path dir = a.out;
  CsvFile energy_csv, trajectory_csv;
  if (!a.out.empty()) {
    std::filesystem::create_directories(dir);
    energy_csv = CsvFile(dir / "energy.csv", "step,time,kinetic,potential,total");
    if (a.every > 0) trajectory_csv = CsvFile(dir / "trajectory.csv", "step,time,id,x,y,vx,vy");
  }
  if (energy_csv.is_open()) write_energy_row(energy_csv, 0, 0.0, e0);
  if (trajectory_csv.is_open()) write_trajectory_rows(trajectory_csv, sc.particles, 0, 0.0);

  std::int64_t frames = 0, last_frame_step = -1;
  // A frame that cannot be written (disk full) stops the run; the other outputs
  // are still closed and summary.json says why.
  std::string output_error;
  std::optional<BlowUp> frame_failure;  // the frame's force evaluation met a too-dense state
  auto write_frame = [&](const EnergyBreakdown& e) {
    const std::int64_t k = sim.steps_taken();
    try {
      std::vector<Vec2> forces;
      if (vtk || a.show_forces) forces = sim.current_forces();
      if (vtk) vtk->write_frame(sc, forces, k, sim.time());
      if (renderer)
        renderer->render_png(sc, forces,
                             FrameInfo{sc.name, std::string(to_string(sim.integrator())), h, sim.time(), e.total(), k},
                             frame_path(a.render, frames));
    } catch (const TooManyPairs& ex) {
      frame_failure = BlowUp{k, sim.time(), -1, -1, ex.what()};
      return false;
    } catch (const std::exception& ex) {
      output_error = ex.what();
      return false;
    }
    ++frames;
    last_frame_step = k;
    return true;
  };
  if (vtk || renderer) write_frame(e0);

  // Profiling covers the step loop, with its energy rows and output writes.
  std::optional<Profiler> profiler;
  if (a.profile || !a.trace.empty()) profiler.emplace(!a.trace.empty());
  Profiler* const prof = profiler ? &*profiler : nullptr;
  sim.set_profiler(prof);

  const auto start = std::chrono::steady_clock::now();
  EnergyBreakdown e_last = e0;
  std::int64_t last_energy_step = 0, last_energy_row = 0;
  // An energy evaluation can meet a state packed too densely for the pair sweep
  // before the next step does: that stops the run as a blow-up would.
  std::optional<BlowUp> energy_failure;
  auto measure_energy = [&] {
    try {
      e_last = sim.energy();
      last_energy_step = sim.steps_taken();
      return true;
    } catch (const TooManyPairs& e) {
      energy_failure = BlowUp{sim.steps_taken(), sim.time(), -1, -1, e.what()};
      return false;
    }
  };
  const StopOnSignals signals;
  while (sim.steps_taken() < steps && signals.signal() == 0) {
    if (!sim.step()) break;
    const std::int64_t k = sim.steps_taken();
    if (energy_csv.is_open() && ((a.energy_every > 0 && k % a.energy_every == 0) || k == steps)) {
      if (!measure_energy()) break;
      const PhaseScope timed(prof, Phase::output);
      write_energy_row(energy_csv, k, sim.time(), e_last);
      last_energy_row = k;
    }
    if (trajectory_csv.is_open() && k % a.every == 0) {
      const PhaseScope timed(prof, Phase::output);
      write_trajectory_rows(trajectory_csv, sc.particles, k, sim.time());
    }
    if ((vtk || renderer) && (k % frame_every == 0 || k == steps)) {
      if (renderer && last_energy_step != k && !measure_energy()) break;
      const PhaseScope timed(prof, Phase::output);
      if (!write_frame(e_last)) break;
    }
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  sim.set_profiler(nullptr);
  const ProfiledRun profiled{wall, sim.steps_taken()};
  if (last_energy_row != sim.steps_taken() && !energy_failure && energy_csv.is_open() &&
      (last_energy_step == sim.steps_taken() || measure_energy()))
    write_energy_row(energy_csv, sim.steps_taken(), sim.time(), e_last);
  // A run that stopped early ends with a frame of its last good state.
  if ((vtk || renderer) && last_frame_step != sim.steps_taken() && !energy_failure && !frame_failure &&
      output_error.empty())
    write_frame(e_last);
  std::string video_problem;
  if (!a.video.empty() && output_error.empty() && !assemble_video(a.render, a.video, a.fps, video_problem))
    std::cerr << "psys: warning: --video " << a.video << " not made: " << video_problem << "\n";

  const std::optional<BlowUp> blow = sim.blow_up() ? sim.blow_up() : energy_failure ? energy_failure : frame_failure;
  if (!a.out.empty()) {
    energy_csv.close();
    trajectory_csv.close();
    write_final_csv(dir / "final.csv", sc.particles);
    nlohmann::ordered_json s;
    s["scene"] = sc.name;
    s["source"] = a.scene;
    s["integrator"] = to_string(sim.integrator());
    s["dt"] = h;
    s["steps_requested"] = steps;
    s["steps"] = sim.steps_taken();
    s["time"] = sim.time();
    s["particles"] = sc.particles.size();
    s["springs"] = sc.springs.size();
    s["triangles"] = sc.triangles.size();
    s["planes"] = sc.planes.size();
    s["drag_springs"] = sc.drags.size();
    s["toggles"] = {{"external", to_string(sc.toggles.external)},
                    {"collisions", to_string(sc.toggles.collisions)},
                    {"area", sc.toggles.area},
                    {"repulsion", sc.toggles.repulsion}};
    s["threads"] = sim.threads();
    s["reorders"] = sim.reorders();
    if (frames > 0)
      s["frames"] = {{"count", frames},
                     {"every_steps", frame_every},
                     {"vtk", a.vtk.empty() ? nlohmann::ordered_json() : nlohmann::ordered_json(a.vtk)},
                     {"render", a.render.empty() ? nlohmann::ordered_json() : nlohmann::ordered_json(a.render)},
                     {"video", a.video.empty() || !video_problem.empty() ? nlohmann::ordered_json()
                                                                         : nlohmann::ordered_json(a.video)}};
    s["wall_seconds"] = wall;
    s["seconds_per_step"] = sim.steps_taken() > 0 ? wall / double(sim.steps_taken()) : 0.0;
    if (a.profile) s["profile"] = profile_json(*profiler, profiled);
    s["initial_energy"] = energy_json(e0);
    s["final_energy"] = energy_json(e_last);
    if (sim.integrator() == IntegratorKind::implicit_euler) {
      const SolverSummary& ss = sim.solver_summary();
      s["solver"] = {{"preconditioner", to_string(opts.implicit.preconditioner)},
                     {"newton_iterations", opts.implicit.newton_iterations},
                     {"matrix_precision", a.engine.matrix_precision},
                     {"warm_start", to_string(opts.implicit.warm_start)},
                     {"cg_tolerance", sc.params.cg_tolerance},
                     {"cg_max_iterations", sc.params.cg_max_iterations},
                     {"cg_iterations_mean", ss.mean_cg_iterations()},
                     {"cg_iterations_max", ss.max_cg_iterations},
                     {"cg_iterations_total", ss.cg_iterations},
                     {"linear_solves", ss.newton_iterations},
                     {"unconverged_steps", ss.unconverged_steps},
                     {"worst_relative_residual", ss.worst_residual}};
    }
    if (!output_error.empty()) s["output_error"] = output_error;
    if (signals.signal() != 0) s["interrupted_by"] = signals.signal() == SIGINT ? "SIGINT" : "SIGTERM";
    s["blew_up"] = blow.has_value();
    if (blow)
      s["blow_up"] = {{"step", blow->step},
                      {"time", blow->time},
                      {"particle", blow->particle_id},
                      {"reason", blow->reason},
                      {"last_good_step", sim.steps_taken()}};
    write_file_atomically(dir / "summary.json", s.dump(2) + "\n");
  }

  if (!a.trace.empty())
    write_chrome_trace(a.trace, *profiler,
                       {{"scene", sc.name},
                        {"integrator", std::string(to_string(sim.integrator()))},
                        {"particles", sc.particles.size()},
                        {"threads", sim.threads()},
                        {"dt", h},
                        {"steps", sim.steps_taken()}});
  if (profiler && profiler->trace_truncated())
    std::cerr << "psys: warning: the trace kept only the first " << profiler->trace().size()
              << " intervals (trace_truncated in its otherData)\n";
  if (a.profile) print_profile_table(std::cout, *profiler, profiled);

  if (!output_error.empty()) {
    std::cerr << "psys: error: a frame could not be written: " << output_error << "; stopped at step "
              << sim.steps_taken() << (a.out.empty() ? "" : ", the other outputs are complete up to it") << "\n";
    return kInternalError;
  }
  if (signals.signal() != 0 && !blow) {
    std::cerr << "psys: stopped by " << (signals.signal() == SIGINT ? "SIGINT" : "SIGTERM") << " after step "
              << sim.steps_taken() << " of " << steps << (a.out.empty() ? "" : "; the outputs are complete up to it")
              << "\n";
    return kSignalled + signals.signal();
  }
  if (blow) {
    std::cerr << "psys: blow-up at step " << blow->step << " (t = " << blow->time
              << "): " << (blow->particle_id >= 0 ? "particle " + std::to_string(blow->particle_id) + ": " : "")
              << blow->reason << "; stopped, outputs hold steps 0.." << sim.steps_taken() << "\n";
    return kBlowUp;
  }
  if (!a.quiet)
    std::cerr << sc.name << ": " << sim.steps_taken() << " steps of " << to_string(sim.integrator()) << " (h = " << h
              << ", " << sc.particles.size() << " particles, " << sim.threads() << " threads) in " << wall
              << " s; energy " << e0.total() << " -> " << e_last.total() << (a.out.empty() ? "" : "; wrote " + a.out)
              << "\n";
  return kOk;
}

}  // namespace

Command add_run_command(CLI::App& app) {
  auto a = std::make_shared<RunArgs>();
  CLI::App* sub = app.add_subcommand("run", "Run a simulation (SCENE: a preset name or a scene file)");
  sub->add_option("SCENE", a->scene, "Preset name (see `psys scene --list`) or scene file (.json)");
  sub->add_option("--n", a->n, "Particle count of a sized preset (jelly)");
  sub->add_option("--integrator", a->integrator, "euler|symplectic-euler|midpoint|verlet|implicit-euler")
      ->capture_default_str();
  sub->add_option("--dt", a->dt, "Time step h [s] (default: the scene's time_step)");
  auto* steps = sub->add_option("--steps", a->steps, "Number of steps (default 1000)");
  sub->add_option("--duration", a->duration, "Simulated time [s], rounded to whole steps")->excludes(steps);
  sub->add_option("--external", a->external, "External force: none|center|gravity (default: the scene's)");
  sub->add_option("--collisions", a->collisions, "Plane collisions: none|force|impulse (default: the scene's)");
  sub->add_option("--area", a->area, "Triangle area forces: on|off (default: the scene's)");
  sub->add_option("--repulsion", a->repulsion, "Radius-limited repulsion: on|off (default: the scene's)");
  sub->add_option("--set", a->sets, "KEY=VALUE: set a scene parameter (repeatable; see --help-parameters)")
      ->allow_extra_args(false);  // one KEY=VALUE per --set, so SCENE can follow
  sub->add_flag("--help-parameters", a->help_parameters, "List the scene parameters and exit");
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
  sub->add_flag("-q,--quiet", a->quiet, "No closing line on stderr");
  sub->callback([a] {
    if (a->scene.empty() && !a->help_parameters) throw CLI::RequiredError("SCENE");
  });
  return [a] { return run(*a); };
}

}  // namespace psys::cli
