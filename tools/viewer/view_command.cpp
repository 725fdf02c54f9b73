// psys view SCENE [run options]: the simulation live in a window.
//
// Takes psys run's scene and engine options (the same parsing: scene_source.hpp,
// options.hpp, cli_options.hpp); instead of a step count it runs until the
// window closes. With --out DIR it writes final.csv (as psys run) and view.json
// (what was viewed and how fast) at exit; --screenshot FILE writes the last
// frame as a PNG. Every option and the scene are checked (plan_view) before the
// window opens or anything is written.
#include <cmath>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "cli/cli_options.hpp"
#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "cli/scene_source.hpp"
#include "viewer/sim_worker.hpp"
#include "viewer/viewer_app.hpp"

namespace psys::cli {

namespace {

struct ViewArgs {
  SceneArgs s;
  std::optional<std::string> integrator;  // none: the scene's, else the default (resolve_integrator)
  int threads = 0;
  EngineArgs engine;
  std::string out, screenshot;
  std::string size = "1280x800";
  double exit_after = 0;
  double speed = 1.0;
  double fps = 60;
  bool paused = false;
  bool show_forces = false;
};

// A session, checked whole: the simulation's options, the scene and the window's size.
struct ViewPlan {
  std::optional<IntegratorKind> requested;
  SimulationOptions opts;
  Scene scene;
  int width = 0, height = 0;
};

ViewPlan plan_view(const ViewArgs& a) {
  const std::optional<IntegratorKind> requested = requested_integrator("--integrator", a.integrator);
  check_threads_option("--threads", a.threads);
  if (!(a.exit_after >= 0) || !std::isfinite(a.exit_after)) bad_option("--exit-after-seconds", "must be >= 0");
  if (!(a.speed == 0 || (a.speed >= 1e-3 && a.speed <= 1e3)))
    bad_option("--speed", "must be 0 (as fast as possible) or in [0.001, 1000] simulated seconds per second");
  if (!(a.fps >= 1 && a.fps <= 1000)) bad_option("--max-fps", "must be in [1, 1000]");
  const auto [width, height] = parse_size("--size", a.size, 480, 320);
  const std::vector<std::string_view> out_files = {"final.csv", "view.json"};
  if (!a.out.empty()) check_output_dir("--out", a.out, out_files);
  if (!a.screenshot.empty()) {
    const std::filesystem::path shot = a.screenshot;
    check_output_file("--screenshot", shot, true);
  }
  SimulationOptions opts = engine_options(a.engine);
  opts.threads = a.threads;
  OutputPaths paths;
  if (names_a_file(a.s.scene)) paths.scene_inputs.push_back({"SCENE", a.s.scene});
  if (!a.screenshot.empty()) paths.files.push_back({"--screenshot", a.screenshot});
  if (!a.out.empty()) paths.dirs.push_back({"--out", a.out, out_files});
  check_output_conflicts(paths);
  Scene scene = load_scene_args(a.s, a.engine.max_memory_gib);
  opts.integrator = resolve_integrator(requested, scene).kind;  // the worker keeps following this rule
  // h in range, memory (--max-memory) for the running simulation and the copy kept to reset to.
  check_run_size(scene, opts.integrator, 0, a.engine.max_memory_gib, a.s.scene, 2);
  refuse_too_dense(scene, a.s.scene);
  return ViewPlan{requested, opts, std::move(scene), width, height};
}

// The window, then --out's files.
int execute_view(const ViewArgs& a, ViewPlan& plan) {
  const std::optional<IntegratorKind>& requested = plan.requested;
  const SimulationOptions& opts = plan.opts;
  Scene& scene = plan.scene;
  const int width = plan.width, height = plan.height;
  if (!a.out.empty()) {  // created first, so that a directory that cannot be is refused before the session
    std::error_code made;
    std::filesystem::create_directories(a.out, made);
    if (made) bad_option("--out", "cannot create " + a.out + ": " + made.message());
  }

  viewer::WorkerOptions wo;
  wo.simulation = opts;
  wo.requested_integrator = requested;
  wo.paused = a.paused;
  wo.show_forces = a.show_forces;
  wo.speed = a.speed;
  wo.frames_per_second = a.fps;
  wo.max_memory_gib = a.engine.max_memory_gib;
  viewer::ViewerOptions vo;
  vo.width = width;
  vo.height = height;
  vo.exit_after_seconds = a.exit_after;
  vo.screenshot = a.screenshot;
  vo.max_fps = a.fps;
  vo.title = "psys view: " + scene.name;

  viewer::SimWorker worker(std::move(scene), wo);
  viewer::ViewerReport report;
  const bool opened = viewer::run_viewer(worker, vo, report);
  worker.stop();
  if (!opened) {
    std::cerr << "psys: error: " << report.error << "\n";
    return kInternalError;
  }
  const viewer::Stats& s = worker.final_stats();
  const Scene& sc = worker.scene();
  if (!a.out.empty()) {
    const std::filesystem::path dir = a.out;
    std::filesystem::create_directories(dir);
    write_final_csv(dir / "final.csv", sc.particles);
    nlohmann::ordered_json j;
    j["scene"] = sc.name;
    j["source"] = a.s.scene;
    j["integrator"] = to_string(s.integrator);
    j["integrator_source"] = to_string(s.integrator_source);
    j["dt"] = sc.params.time_step;
    j["steps"] = s.steps;
    j["time"] = s.time;
    j["particles"] = sc.particles.size();
    j["springs"] = sc.springs.size();
    j["triangles"] = sc.triangles.size();
    j["toggles"] = toggles_json(sc.toggles);
    j["show_forces"] = s.show_forces;
    j["paused"] = s.paused;
    j["speed"] = s.speed;
    j["drags"] = s.drag_count;
    if (s.drag_count > 0)
      j["last_drag"] = {{"particle", s.drag_particle_id}, {"target", {s.drag_target.x(), s.drag_target.y()}}};
    j["stopped"] = s.stopped.empty() ? nlohmann::ordered_json() : nlohmann::ordered_json(s.stopped);
    j["wall_seconds"] = report.wall_seconds;
    j["frames"] = report.frames;
    j["frame_seconds_mean"] = report.frame_seconds_mean;
    j["frame_seconds_max"] = report.frame_seconds_max;
    j["steps_per_second"] = report.wall_seconds > 0 ? double(s.steps) / report.wall_seconds : 0.0;
    write_file_atomically(dir / "view.json", j.dump(2) + "\n");
  }
  if (!report.error.empty()) {
    std::cerr << "psys: error: " << report.error << "\n";
    return kInternalError;
  }
  std::cerr << printable_text(sc.name) << ": viewed " << report.wall_seconds << " s, " << report.frames << " frames ("
            << report.frame_seconds_mean * 1e3 << " ms of work each), " << s.steps << " steps"
            << (a.out.empty() ? "" : "; wrote " + a.out) << "\n";
  return kOk;
}

}  // namespace

Command add_view_command(CLI::App& app) {
  auto a = std::make_shared<ViewArgs>();
  CLI::App* sub =
      app.add_subcommand("view", "Run a simulation live in a window (SCENE: a preset name or a scene file)");
  sub->add_option("SCENE", a->s.scene, "Preset name (see `psys scene --list`) or scene file (.json)")->required();
  add_integrator_option(*sub, a->integrator);
  add_scene_options(*sub, a->s);
  sub->add_option("--threads", a->threads, "Worker threads of the simulation (0: all cores)")->capture_default_str();
  add_engine_options(*sub, a->engine);
  sub->add_flag("--show-forces", a->show_forces, "Start with force arrows on");
  sub->add_flag("--paused", a->paused, "Start paused (space runs)");
  sub->add_option("--speed", a->speed, "Simulated seconds per wall-clock second (0: as fast as possible)")
      ->capture_default_str();
  sub->add_option("--size", a->size, "Window size WxH (the panel takes 380 px on the right)")->capture_default_str();
  sub->add_option("--max-fps", a->fps, "Frames drawn (and built by the simulation thread) per second at most")
      ->capture_default_str();
  sub->add_option("--exit-after-seconds", a->exit_after, "Close by itself after this much wall time (0: never)");
  sub->add_option("--screenshot", a->screenshot, "Write the last frame to FILE (PNG) at exit; the p key writes it too");
  sub->add_option("--out", a->out, "Output directory: final.csv and view.json, written at exit");
  return planned_command<ViewArgs>(a, plan_view, execute_view);
}

}  // namespace psys::cli
