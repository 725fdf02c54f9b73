// psys run SCENE [options]: runs a simulation and writes its outputs.
//
// Order of work, so that bad input never leaves anything behind: parse and check
// every option, load and validate the scene, and only then create the output
// directory and start stepping.
#include <csignal>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <tuple>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "cli/profile_report.hpp"
#include "cli/progress.hpp"
#include "cli/render.hpp"
#include "cli/scene_source.hpp"
#include "cli/vtk_output.hpp"
#include "psys/checkpoint.hpp"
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

// The files psys run writes into --out.
const std::vector<std::string_view> kRunFiles = {
    "summary.json", "energy.csv", "trajectory.csv", "final.csv", "checkpoint.bin", "last_good.bin"};

struct RunArgs {
  SceneArgs s;
  std::optional<std::string> integrator;  // none: the scene's, else the default (resolve_integrator)
  std::optional<std::int64_t> steps;
  std::optional<double> duration;
  int threads = 0;
  std::string out;
  std::int64_t every = 0;
  std::int64_t energy_every = 1;
  EngineArgs engine;
  bool quiet = false;
  bool help_parameters = false;
  bool profile = false;
  std::string trace;
  std::string vtk, render, video, render_size = "800x800";
  std::int64_t frame_every = 0;  // 0: steps per 1/30 s of simulated time
  int fps = 30;
  bool show_forces = false;
  std::int64_t checkpoint_every = 0;  // 0: only at a signal or a blow-up
  std::string resume;                 // a checkpoint to continue from
  std::vector<std::string> given;     // the options given on the command line
  bool was_given(const std::string& name) const { return std::find(given.begin(), given.end(), name) != given.end(); }
};

void print_parameters() {
  std::cout << "Scene parameters (scene files: \"parameters\"; command line: --set NAME=VALUE):\n";
  const Parameters defaults;
  for (const auto& p : parameter_table())
    std::cout << "  " << p.name << " [" << p.unit << "] default " << defaults.*(p.member) << ": " << p.meaning << "\n";
}

// "option", "scene" or "default" (a checkpoint's application data).
IntegratorSource parse_integrator_source(const std::string& name) {
  for (IntegratorSource s : {IntegratorSource::option, IntegratorSource::scene, IntegratorSource::default_integrator})
    if (to_string(s) == name) return s;
  throw std::invalid_argument("unknown integrator_source \"" + name + "\"");
}

// Reads and checks a checkpoint file whole (SceneError naming it otherwise),
// limited as a scene file is (read_input_file).
Checkpoint read_checkpoint_file(const std::string& path, double max_memory_gib) {
  return decode_checkpoint(read_input_file(path, "checkpoint", max_memory_gib, kCheckpointReadFactor), path);
}

nlohmann::ordered_json energy_state_json(const EnergyBreakdown& e) {
  return {{"kinetic", e.kinetic}, {"potential", e.potential}};
}

EnergyBreakdown energy_from_json(const nlohmann::json& j) {
  EnergyBreakdown e;
  e.kinetic = j.at("kinetic").get<double>();
  e.potential = j.at("potential").get<decltype(e.potential)>();
  return e;
}

// What a run writes and how often: from the command line, or from the checkpoint
// of the run being resumed.
struct OutputPlan {
  std::filesystem::path dir;  // empty: no --out
  std::int64_t every = 0, energy_every = 1, checkpoint_every = 0;
  std::int64_t frame_every = 0;  // resolved: steps between frames
  std::string vtk, render, video;
  int render_w = 0, render_h = 0, fps = 30;
  bool show_forces = false;
  std::optional<std::array<double, 4>> view;  // the rendered frames' view box, once chosen
};

nlohmann::ordered_json plan_json(const OutputPlan& o) {
  nlohmann::ordered_json j;
  j["every"] = o.every;
  j["energy_every"] = o.energy_every;
  j["checkpoint_every"] = o.checkpoint_every;
  j["frame_every"] = o.frame_every;
  j["vtk"] = o.vtk;
  j["render"] = o.render;
  j["video"] = o.video;
  j["render_size"] = {o.render_w, o.render_h};
  j["fps"] = o.fps;
  j["show_forces"] = o.show_forces;
  j["view"] = o.view ? nlohmann::ordered_json(*o.view) : nlohmann::ordered_json();
  return j;
}

OutputPlan plan_from_json(const nlohmann::json& j) {
  OutputPlan o;
  o.every = j.at("every").get<std::int64_t>();
  o.energy_every = j.at("energy_every").get<std::int64_t>();
  o.checkpoint_every = j.at("checkpoint_every").get<std::int64_t>();
  o.frame_every = j.at("frame_every").get<std::int64_t>();
  o.vtk = j.at("vtk").get<std::string>();
  o.render = j.at("render").get<std::string>();
  o.video = j.at("video").get<std::string>();
  o.render_w = j.at("render_size").at(0).get<int>();
  o.render_h = j.at("render_size").at(1).get<int>();
  o.fps = j.at("fps").get<int>();
  o.show_forces = j.at("show_forces").get<bool>();
  if (!j.at("view").is_null()) o.view = j.at("view").get<std::array<double, 4>>();
  // As strictly as the command line that wrote them (a forged plan would divide by
  // zero or run without end).
  auto in_range = [](const char* field, std::int64_t v, std::int64_t lo, std::int64_t hi) {
    if (v < lo || v > hi)
      throw std::invalid_argument(std::string("outputs.") + field + " = " + std::to_string(v) + " is outside [" +
                                  std::to_string(lo) + ", " + std::to_string(hi) + "]");
  };
  in_range("every", o.every, 0, kMaxSteps);
  in_range("energy_every", o.energy_every, 0, kMaxSteps);
  in_range("checkpoint_every", o.checkpoint_every, 0, kMaxSteps);
  in_range("frame_every", o.frame_every, 1, kMaxSteps);
  in_range("fps", o.fps, 1, 240);
  in_range("render_size[0]", o.render_w, 16, 16384);
  in_range("render_size[1]", o.render_h, 16, 16384);
  if (o.view && !(std::isfinite((*o.view)[0]) && std::isfinite((*o.view)[1]) && std::isfinite((*o.view)[2]) &&
                  std::isfinite((*o.view)[3]) && (*o.view)[2] > (*o.view)[0] && (*o.view)[3] > (*o.view)[1]))
    throw std::invalid_argument("outputs.view is not a finite box [x0, y0, x1, y1] with x1 > x0 and y1 > y0");
  for (const std::string* path : {&o.vtk, &o.render, &o.video})
    if (!path->empty() && !std::filesystem::path(*path).is_absolute())
      throw std::invalid_argument("outputs: frame paths are absolute, got \"" + *path + "\"");
  if (!o.video.empty() && o.render.empty()) throw std::invalid_argument("outputs.video without outputs.render");
  return o;
}

// Where the outputs of the run being resumed stood at its checkpoint.
struct ResumePoint {
  std::string checkpoint;  // the file
  std::int64_t step = 0;
  std::optional<std::pair<std::uint64_t, std::uint32_t>> energy_csv, trajectory_csv;  // bytes, CRC-32
  EnergyBreakdown e0, e_last;
  std::int64_t last_energy_step = 0, last_energy_row = 0;
  std::int64_t frames = 0, last_frame_step = -1;
  std::vector<double> vtk_times;
  bool fresh_streams = false;  // resumed into another directory: new energy.csv, trajectory.csv
};

std::optional<std::pair<std::uint64_t, std::uint32_t>> stream_from_json(const nlohmann::json& j) {
  if (j.is_null()) return std::nullopt;
  return std::pair{j.at("bytes").get<std::uint64_t>(), j.at("crc32").get<std::uint32_t>()};
}

nlohmann::ordered_json stream_json(const CsvFile& f) {
  if (!f.is_open()) return nullptr;
  return {{"bytes", f.bytes()}, {"crc32", f.crc()}};
}

// The application data of a checkpoint checked against its own state (`step`,
// the checkpoint's step): what a run at that step can have written.
void check_resume_point(const ResumePoint& r, const OutputPlan& plan, std::int64_t end) {
  auto fail = [](const std::string& what) { throw std::invalid_argument(what); };
  if (end < 0 || end > kMaxSteps) fail("steps = " + std::to_string(end) + " is outside [0, 10^12]");
  if (r.step > end)
    fail("its step " + std::to_string(r.step) + " is beyond the end of its run (" + std::to_string(end) + " steps)");
  if (r.trajectory_csv && plan.every < 1) fail("a trajectory stream with outputs.every = 0");
  if (r.last_energy_step < 0 || r.last_energy_step > r.step || r.last_energy_row < 0 || r.last_energy_row > r.step)
    fail("energy.last_step / last_row outside [0, " + std::to_string(r.step) + "]");
  for (const EnergyBreakdown* e : {&r.e0, &r.e_last}) {
    if (!std::isfinite(e->kinetic)) fail("an energy that is not finite");
    for (double p : e->potential)
      if (!std::isfinite(p)) fail("an energy that is not finite");
  }
  if (r.frames < 0 || r.frames > r.step + 1 || r.last_frame_step < -1 || r.last_frame_step > r.step ||
      (r.frames == 0) != (r.last_frame_step == -1))
    fail("frames.count / last_step do not fit its step " + std::to_string(r.step));
  if (plan.vtk.empty() ? !r.vtk_times.empty() : std::int64_t(r.vtk_times.size()) != r.frames)
    fail("frames.vtk_times does not list one time per ParaView frame");
  for (std::size_t k = 0; k < r.vtk_times.size(); ++k)
    if (!std::isfinite(r.vtk_times[k]) || (k > 0 && r.vtk_times[k] < r.vtk_times[k - 1]))
      fail("frames.vtk_times is not finite and non-decreasing");
  if (plan.vtk.empty() && plan.render.empty() && r.frames != 0) fail("frames counted without a frame output");
}

// Everything a resume into the checkpoint's own directory relies on, checked
// before any file is touched (a refused resume changes nothing): the streamed
// files still begin with what the checkpoint saw, and the frames it counted are
// there.
void verify_resume_outputs(const OutputPlan& plan, const ResumePoint& r) {
  if (r.fresh_streams) return;
  if (r.energy_csv) CsvFile::verify_prefix(plan.dir / "energy.csv", r.energy_csv->first, r.energy_csv->second);
  if (r.trajectory_csv)
    CsvFile::verify_prefix(plan.dir / "trajectory.csv", r.trajectory_csv->first, r.trajectory_csv->second);
  for (std::int64_t k = 0; k < r.frames; ++k) {
    std::error_code ec;
    if (!plan.vtk.empty() && !std::filesystem::is_regular_file(plan.vtk / std::filesystem::path(VtkSeries::frame_file(std::size_t(k))), ec))
      throw std::runtime_error(plan.vtk + ": ParaView frame " + std::to_string(k) + " of the checkpoint is missing");
    if (!plan.render.empty() && !std::filesystem::is_regular_file(frame_path(plan.render, k), ec))
      throw std::runtime_error(frame_path(plan.render, k).string() + ": rendered frame " + std::to_string(k) +
                               " of the checkpoint is missing");
  }
}

// A --resume run: the options that would change what is simulated or written
// come from the checkpoint. --dt and --integrator may be given on purpose (to
// get past a blow-up); the run is then no longer a continuation.
void refuse_with_resume(const RunArgs& a) {
  for (const char* o : {"SCENE",           "--n",
                        "--set",           "--external",
                        "--collisions",    "--area",
                        "--repulsion",     "--every",
                        "--energy-every",  "--vtk",
                        "--render",        "--render-size",
                        "--show-forces",   "--frame-every",
                        "--video",         "--fps",
                        "--reorder-every", "--preconditioner",
                        "--newton",        "--matrix-precision",
                        "--warm-start",    "--require-convergence"})
    if (a.was_given(o))
      bad_option(o, std::string("cannot be changed when resuming: the checkpoint ") + a.resume +
                        " holds the scene, its settings and what the run writes");
}

int run(const RunArgs& a) {
  if (a.help_parameters) {
    print_parameters();
    return kOk;
  }
  const bool resuming = !a.resume.empty();
  // Options first.
  if (resuming) refuse_with_resume(a);
  check_dt_option(a.s.dt);
  if (a.steps) check_int_option("--steps", *a.steps, 0, kMaxSteps);
  if (a.duration && !(std::isfinite(*a.duration) && *a.duration >= 0))
    bad_option("--duration", "must be a non-negative finite number");
  check_threads_option("--threads", a.threads);
  check_int_option("--every", a.every, 0, kMaxSteps, "0: no trajectory");
  check_int_option("--energy-every", a.energy_every, 0, kMaxSteps, "0: first and last step only");
  check_int_option("--checkpoint-every", a.checkpoint_every, 0, kMaxSteps, "0: only at a signal or a blow-up");
  if (a.every > 0 && a.out.empty()) bad_option("--every", "needs --out DIR");
  if (a.checkpoint_every > 0 && a.out.empty() && !resuming) bad_option("--checkpoint-every", "needs --out DIR");
  check_int_option("--frame-every", a.frame_every, 0, kMaxSteps, "0: every 1/30 s of simulated time");
  if (a.fps < 1 || a.fps > 240) bad_option("--fps", "must be in [1, 240]");
  OutputPlan plan;
  std::tie(plan.render_w, plan.render_h) = parse_size("--render-size", a.render_size, 16, 16);
  if (!a.video.empty()) {
    const std::string ext = std::filesystem::path(a.video).extension().string();
    if (ext != ".mp4" && ext != ".gif") bad_option("--video", "must end in .mp4 or .gif, got \"" + a.video + "\"");
    if (a.render.empty()) bad_option("--video", "needs --render DIR (the frames it is made of)");
  }
  if (a.show_forces && a.render.empty()) bad_option("--show-forces", "needs --render DIR");
  // Output paths that cannot work are refused now, not after the run.
  if (!a.vtk.empty()) check_output_dir("--vtk", a.vtk, {"series.pvd"});
  if (!a.render.empty()) check_output_dir("--render", a.render);
  if (!a.video.empty()) check_output_file("--video", a.video);
  if (!a.trace.empty()) check_output_file("--trace", a.trace);
  if (!a.out.empty()) check_output_dir("--out", a.out, kRunFiles);
  SimulationOptions opts = engine_options(a.engine);
  const std::optional<IntegratorKind> requested = requested_integrator("--integrator", a.integrator);

  // The scene and where the run starts: a scene argument at step 0, or a checkpoint.
  Scene scene;
  std::string source = a.s.scene;
  std::optional<SimulationState> state;
  std::optional<ResumePoint> resume;
  std::int64_t steps = 0;
  IntegratorSource integrator_source = IntegratorSource::default_integrator;
  if (resuming) {
    Checkpoint c = read_checkpoint_file(a.resume, a.engine.max_memory_gib);
    ResumePoint r;
    r.checkpoint = a.resume;
    r.step = c.state.steps;
    try {
      const auto app = nlohmann::json::parse(c.application);
      if (app.at("format").get<std::string>() != "psys run") throw std::invalid_argument("not written by psys run");
      source = app.at("source").get<std::string>();
      steps = app.at("steps").get<std::int64_t>();
      integrator_source = parse_integrator_source(app.at("integrator_source").get<std::string>());
      plan = plan_from_json(app.at("outputs"));
      r.energy_csv = stream_from_json(app.at("streams").at("energy_csv"));
      r.trajectory_csv = stream_from_json(app.at("streams").at("trajectory_csv"));
      const auto& en = app.at("energy");
      r.e0 = energy_from_json(en.at("initial"));
      r.e_last = energy_from_json(en.at("last"));
      r.last_energy_step = en.at("last_step").get<std::int64_t>();
      r.last_energy_row = en.at("last_row").get<std::int64_t>();
      const auto& fr = app.at("frames");
      r.frames = fr.at("count").get<std::int64_t>();
      r.last_frame_step = fr.at("last_step").get<std::int64_t>();
      r.vtk_times = fr.at("vtk_times").get<std::vector<double>>();
      check_resume_point(r, plan, steps);
    } catch (const std::exception& e) {
      throw SceneError(a.resume, "application", std::string("not a psys run checkpoint: ") + e.what());
    }
    // Runtime settings are this run's own; what changes results is the checkpoint's.
    const SimulationOptions runtime = opts;
    opts = c.options;
    opts.pin_threads = runtime.pin_threads;
    opts.execution = runtime.execution;
    scene = std::move(c.scene);
    state = std::move(c.state);
    if (requested) {
      opts.integrator = *requested;
      integrator_source = IntegratorSource::option;
      if (opts.integrator != c.options.integrator) state->integrator = IntegratorState{};  // starts cold
    }
    if (a.s.dt) scene.params.time_step = *a.s.dt;
    if (a.s.dt || a.was_given("--integrator"))
      std::cerr << "psys: note: resuming with " << (a.s.dt ? "--dt " : "")
                << (a.was_given("--integrator") ? "--integrator " : "")
                << "changed: the run goes on from the checkpoint's state but is no longer a continuation of it\n";
    if (a.was_given("--checkpoint-every")) plan.checkpoint_every = a.checkpoint_every;
    const std::filesystem::path home = std::filesystem::absolute(a.resume).parent_path();
    plan.dir = a.out.empty() ? home : std::filesystem::path(a.out);
    // Elsewhere than the checkpoint's directory, the streamed outputs start afresh
    // (rows after the checkpoint's step) and no frames are drawn (their
    // directories belong to the first run).
    std::error_code ec;
    if (!std::filesystem::equivalent(plan.dir, home, ec)) {
      r.energy_csv.reset();
      r.trajectory_csv.reset();
      r.fresh_streams = true;
      plan.vtk.clear(), plan.render.clear(), plan.video.clear();
    }
    resume = std::move(r);
  } else {
    scene = load_scene_args(a.s, a.engine.max_memory_gib);
    const IntegratorChoice choice = resolve_integrator(requested, scene);
    opts.integrator = choice.kind;
    integrator_source = choice.source;
    plan.dir = a.out;
    plan.every = a.every;
    plan.energy_every = a.energy_every;
    plan.checkpoint_every = a.checkpoint_every;
    plan.vtk = a.vtk.empty() ? "" : std::filesystem::absolute(a.vtk).string();
    plan.render = a.render.empty() ? "" : std::filesystem::absolute(a.render).string();
    plan.video = a.video.empty() ? "" : std::filesystem::absolute(a.video).string();
    plan.fps = a.fps;
    plan.show_forces = a.show_forces;
  }

  const double h = scene.params.time_step;
  // --steps and --duration count from step 0, also when resuming (the run's end).
  if (a.steps) steps = *a.steps;
  if (a.duration) steps = duration_steps("--duration", *a.duration, h);
  if (!resuming && !a.steps && !a.duration) steps = 1000;
  if (resume && steps < resume->step)
    bad_option(a.steps ? "--steps" : "--duration",
               std::to_string(steps) + " steps end before the checkpoint's step " + std::to_string(resume->step) +
                   " (they count from step 0, not from the checkpoint)");
  if (resume) {
    // A resume is refused before it changes anything: where it writes, and what it
    // continues, are checked first.
    check_output_dir(a.out.empty() ? "--resume" : "--out", plan.dir, kRunFiles);
    try {
      verify_resume_outputs(plan, *resume);
    } catch (const std::runtime_error& e) {
      throw SceneError(a.resume, "", std::string("cannot continue its outputs: ") + e.what());
    }
  }
  check_run_size(scene, opts.integrator, steps, a.engine.max_memory_gib, resuming ? a.resume : a.s.scene);
  if (!resuming)
    plan.frame_every = a.frame_every > 0 ? a.frame_every : std::max<std::int64_t>(1, std::llround(1.0 / (30.0 * h)));

  opts.threads = a.threads;
  Simulation sim(std::move(scene), opts);
  if (state) {
    try {
      sim.restore(*state);
    } catch (const std::invalid_argument& e) {
      throw SceneError(a.resume, "state", e.what());
    }
  }
  const Scene& sc = sim.scene();
  EnergyBreakdown e0;
  if (resume) {
    e0 = resume->e0;
  } else {
    try {
      e0 = sim.energy();  // also the first pair sweep: a scene packed too densely is refused here
    } catch (const TooManyPairs& e) {
      throw SceneError(a.s.scene, "", e.what());
    }
  }
  if (dry_run()) return kOk;  // the fuzzer's seam (commands.hpp)

  // Everything is valid: outputs may be created from here on. The frame writers
  // first: their directories are the ones most likely to be refused.
  // Frames (ParaView files, rendered PNGs) at step 0, every frame_every steps and
  // at the last step.
  std::optional<VtkSeries> vtk;
  std::optional<FrameRenderer> renderer;
  std::int64_t frames = resume ? resume->frames : 0, last_frame_step = resume ? resume->last_frame_step : -1;
  try {
    if (!plan.vtk.empty()) {
      vtk.emplace(plan.vtk);
      if (resume) vtk->continue_after(resume->vtk_times);
    }
    if (!plan.render.empty()) {
      std::filesystem::create_directories(plan.render);
      // Frames of an earlier run in the same directory would end up in --video
      // (when resuming: those past the checkpoint, which this run writes again).
      for (const auto& f : std::filesystem::directory_iterator(plan.render)) {
        const std::string name = f.path().filename().string();
        if (name.rfind("frame_", 0) == 0 && f.path().extension() == ".png" &&
            std::strtoll(name.c_str() + 6, nullptr, 10) >= frames)
          std::filesystem::remove(f.path());
      }
      RenderOptions ro;
      ro.width = plan.render_w;
      ro.height = plan.render_h;
      ro.show_forces = plan.show_forces;
      ro.view = plan.view;
      renderer.emplace(ro);
    }
  } catch (const std::exception& e) {
    throw SceneError(vtk || plan.vtk.empty() ? "--render" : "--vtk", "", e.what());
  }
  const std::filesystem::path& dir = plan.dir;
  CsvFile energy_csv, trajectory_csv;
  if (!dir.empty()) {
    try {
      std::filesystem::create_directories(dir);
      if (resume && !resume->fresh_streams) {
        if (resume->energy_csv)
          energy_csv = CsvFile::reopen_at(dir / "energy.csv", resume->energy_csv->first, resume->energy_csv->second);
        if (resume->trajectory_csv)
          trajectory_csv = CsvFile::reopen_at(dir / "trajectory.csv", resume->trajectory_csv->first,
                                              resume->trajectory_csv->second);
      } else {
        energy_csv = CsvFile(dir / "energy.csv", "step,time,kinetic,potential,total");
        if (plan.every > 0) trajectory_csv = CsvFile(dir / "trajectory.csv", "step,time,id,x,y,vx,vy");
      }
    } catch (const std::runtime_error& e) {
      throw SceneError(resume ? a.resume : "--out", "", e.what());
    }
  }
  if (!resume) {
    if (energy_csv.is_open()) write_energy_row(energy_csv, 0, 0.0, e0);
    if (trajectory_csv.is_open()) write_trajectory_rows(trajectory_csv, sc.particles, 0, 0.0);
  }

  // A frame that cannot be written (disk full) stops the run; the other outputs
  // are still closed and summary.json says why.
  std::string output_error;
  std::optional<BlowUp> frame_failure;  // the frame's force evaluation met a too-dense state
  std::vector<double> vtk_times = resume ? resume->vtk_times : std::vector<double>{};
  auto write_frame = [&](const EnergyBreakdown& e) {
    const std::int64_t k = sim.steps_taken();
    try {
      std::vector<Vec2> forces;
      if (vtk || plan.show_forces) forces = sim.current_forces();
      if (vtk) vtk->write_frame(sc, forces, k, sim.time());
      if (renderer)
        renderer->render_png(sc, forces,
                             FrameInfo{sc.name, std::string(to_string(sim.integrator())), h, sim.time(), e.total(), k},
                             frame_path(plan.render, frames));
    } catch (const TooManyPairs& ex) {
      frame_failure = BlowUp{k, sim.time(), -1, -1, ex.what(), std::nullopt, 0.0};
      return false;
    } catch (const std::exception& ex) {
      output_error = ex.what();
      return false;
    }
    if (vtk) vtk_times.push_back(sim.time());
    if (renderer) plan.view = renderer->view();
    ++frames;
    last_frame_step = k;
    return true;
  };
  if ((vtk || renderer) && !resume) write_frame(e0);

  // Profiling covers the step loop, with its energy rows and output writes.
  std::optional<Profiler> profiler;
  if (a.profile || !a.trace.empty()) profiler.emplace(!a.trace.empty());
  Profiler* const prof = profiler ? &*profiler : nullptr;
  sim.set_profiler(prof);

  const auto start = std::chrono::steady_clock::now();
  EnergyBreakdown e_last = resume ? resume->e_last : e0;
  std::int64_t last_energy_step = resume ? resume->last_energy_step : 0;
  std::int64_t last_energy_row = resume ? resume->last_energy_row : 0;
  // An energy evaluation can meet a state packed too densely for the pair sweep
  // before the next step does: that stops the run as a blow-up would.
  std::optional<BlowUp> energy_failure;
  auto measure_energy = [&] {
    try {
      e_last = sim.energy();
      last_energy_step = sim.steps_taken();
      return true;
    } catch (const TooManyPairs& e) {
      energy_failure = BlowUp{sim.steps_taken(), sim.time(), -1, -1, e.what(), std::nullopt, 0.0};
      return false;
    }
  };
  // The whole state and where every output stands, durably: the streamed files
  // are flushed and fsynced first, so that the lengths recorded are on disk.
  auto write_checkpoint = [&](const std::filesystem::path& path) {
    const PhaseScope timed(prof, Phase::output);
    try {
      energy_csv.flush(true);
      trajectory_csv.flush(true);
      nlohmann::ordered_json app;
      app["format"] = "psys run";
      app["source"] = source;
      app["steps"] = steps;
      app["integrator_source"] = to_string(integrator_source);
      app["outputs"] = plan_json(plan);
      app["streams"] = {{"energy_csv", stream_json(energy_csv)}, {"trajectory_csv", stream_json(trajectory_csv)}};
      app["energy"] = {{"initial", energy_state_json(e0)},
                       {"last", energy_state_json(e_last)},
                       {"last_step", last_energy_step},
                       {"last_row", last_energy_row}};
      app["frames"] = {{"count", frames}, {"last_step", last_frame_step}, {"vtk_times", vtk_times}};
      write_file_atomically(path, encode_checkpoint(sim, app.dump()), true);
      return true;
    } catch (const std::exception& ex) {
      output_error = ex.what();
      return false;
    }
  };
  const StopOnSignals signals;
  Progress progress(a.quiet);  // on a terminal: steps, time, rate and ETA, erased after the loop
  progress.start(steps, sim.steps_taken());
  while (sim.steps_taken() < steps && signals.signal() == 0) {
    if (!sim.step()) break;
    const std::int64_t k = sim.steps_taken();
    progress.update(k, sim.time());
    if (energy_csv.is_open() && ((plan.energy_every > 0 && k % plan.energy_every == 0) || k == steps)) {
      if (!measure_energy()) break;
      const PhaseScope timed(prof, Phase::output);
      write_energy_row(energy_csv, k, sim.time(), e_last);
      last_energy_row = k;
    }
    if (trajectory_csv.is_open() && k % plan.every == 0) {
      const PhaseScope timed(prof, Phase::output);
      write_trajectory_rows(trajectory_csv, sc.particles, k, sim.time());
    }
    if ((vtk || renderer) && (k % plan.frame_every == 0 || k == steps)) {
      if (renderer && last_energy_step != k && !measure_energy()) break;
      const PhaseScope timed(prof, Phase::output);
      if (!write_frame(e_last)) break;
    }
    if (plan.checkpoint_every > 0 && k % plan.checkpoint_every == 0 && k < steps &&
        !write_checkpoint(dir / "checkpoint.bin"))
      break;
  }
  progress.clear();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  sim.set_profiler(nullptr);
  const ProfiledRun profiled{wall, sim.steps_taken()};
  const std::optional<BlowUp> blow = sim.blow_up() ? sim.blow_up() : energy_failure ? energy_failure : frame_failure;
  // A run that stops early leaves a checkpoint to continue from (a signal) or to
  // look at (a blow-up: the last good state), taken before the closing rows below
  // so that a resumed run writes exactly the rows an uninterrupted one would.
  std::string stop_checkpoint;
  if (!dir.empty() && output_error.empty() && (blow || signals.signal() != 0)) {
    stop_checkpoint = (dir / (blow ? "last_good.bin" : "checkpoint.bin")).string();
    if (!write_checkpoint(stop_checkpoint)) stop_checkpoint.clear();
  }
  // The final energy (printed, summary.json, the closing row) is that of the
  // last state, with or without outputs: without energy.csv nothing measured it
  // during the loop.
  const bool final_energy = !energy_failure && (last_energy_step == sim.steps_taken() || measure_energy());
  if (last_energy_row != sim.steps_taken() && final_energy && energy_csv.is_open())
    write_energy_row(energy_csv, sim.steps_taken(), sim.time(), e_last);
  // A run that stopped early ends with a frame of its last good state.
  if ((vtk || renderer) && last_frame_step != sim.steps_taken() && !energy_failure && !frame_failure &&
      output_error.empty())
    write_frame(e_last);
  std::string video_problem;
  if (!plan.video.empty() && output_error.empty() && !assemble_video(plan.render, plan.video, plan.fps, video_problem))
    std::cerr << "psys: warning: --video " << plan.video << " not made: " << video_problem << "\n";

  if (!dir.empty()) {
    energy_csv.close();
    trajectory_csv.close();
    write_final_csv(dir / "final.csv", sc.particles);
    nlohmann::ordered_json s;
    s["scene"] = sc.name;
    s["source"] = source;
    if (resume) s["resumed_from"] = {{"checkpoint", resume->checkpoint}, {"step", resume->step}};
    s["integrator"] = to_string(sim.integrator());
    s["integrator_source"] = to_string(integrator_source);
    s["dt"] = h;
    s["steps_requested"] = steps;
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
    if (frames > 0)
      s["frames"] = {{"count", frames},
                     {"every_steps", plan.frame_every},
                     {"vtk", plan.vtk.empty() ? nlohmann::ordered_json() : nlohmann::ordered_json(plan.vtk)},
                     {"render", plan.render.empty() ? nlohmann::ordered_json() : nlohmann::ordered_json(plan.render)},
                     {"video", plan.video.empty() || !video_problem.empty() ? nlohmann::ordered_json()
                                                                            : nlohmann::ordered_json(plan.video)}};
    if (!stop_checkpoint.empty()) s["checkpoint"] = stop_checkpoint;
    s["wall_seconds"] = wall;
    s["seconds_per_step"] =
        sim.steps_taken() > 0 ? wall / double(sim.steps_taken() - (resume ? resume->step : 0)) : 0.0;
    if (a.profile) s["profile"] = profile_json(*profiler, profiled);
    s["initial_energy"] = energy_json(e0);
    s["final_energy"] = energy_json(e_last);
    if (sim.integrator() == IntegratorKind::implicit_euler) {
      s["solver"] = solver_json(sim);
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
                        {"integrator_source", std::string(to_string(integrator_source))},
                        {"particles", sc.particles.size()},
                        {"threads", sim.threads()},
                        {"dt", h},
                        {"steps", sim.steps_taken()}});
  if (profiler && profiler->trace_truncated())
    std::cerr << "psys: warning: the trace kept only the first " << profiler->trace().size()
              << " intervals (trace_truncated in its otherData)\n";
  if (a.profile) print_profile_table(std::cout, *profiler, profiled);

  const std::string outputs_note = dir.empty() ? "" : ", the outputs are complete up to it";
  if (!output_error.empty()) {
    std::cerr << "psys: error: an output could not be written: " << output_error << "; stopped at step "
              << sim.steps_taken() << outputs_note << "\n";
    return kInternalError;
  }
  if (signals.signal() != 0 && !blow) {
    std::cerr << "psys: stopped by " << (signals.signal() == SIGINT ? "SIGINT" : "SIGTERM") << " after step "
              << sim.steps_taken() << " of " << steps << outputs_note
              << (stop_checkpoint.empty() ? "" : "; continue with psys run --resume " + stop_checkpoint) << "\n";
    return kSignalled + signals.signal();
  }
  if (blow) {
    std::cerr << "psys: " << describe(*blow) << "; stopped, outputs hold steps 0.." << sim.steps_taken()
              << (stop_checkpoint.empty() ? "" : "; the last good state is in " + stop_checkpoint) << "\n";
    return kBlowUp;
  }
  if (!a.quiet)
    std::cerr << sc.name << ": " << sim.steps_taken() << " steps of " << to_string(sim.integrator())
              << (integrator_source == IntegratorSource::scene ? " (the scene's integrator)" : "") << " (h = " << h
              << ", " << sc.particles.size() << " particles, " << sim.threads() << " threads) in " << wall
              << " s; energy " << e0.total() << " -> " << e_last.total()
              << (dir.empty() ? "" : "; wrote " + dir.string()) << "\n";
  return kOk;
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
    if (a->s.scene.empty() && !a->help_parameters && a->resume.empty()) throw CLI::RequiredError("SCENE");
    for (const CLI::Option* o : sub->get_options())
      if (o->count() > 0) a->given.push_back(o->get_name());
  });
  return [a] { return run(*a); };
}

}  // namespace psys::cli
