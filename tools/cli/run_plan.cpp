// psys run's options made into a plan (run_plan.hpp).
#include "cli/run_plan.hpp"

#include <cmath>
#include <iostream>
#include <stdexcept>

#include "cli/render.hpp"
#include "cli/scene_source.hpp"
#include "cli/vtk_output.hpp"

namespace psys::cli {

const std::vector<std::string_view> kRunFiles = {"summary.json", "energy.csv",     "trajectory.csv",
                                                 "final.csv",    "checkpoint.bin", "last_good.bin"};

namespace {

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

EnergyBreakdown energy_from_json(const nlohmann::json& j) {
  EnergyBreakdown e;
  e.kinetic = j.at("kinetic").get<double>();
  e.potential = j.at("potential").get<decltype(e.potential)>();
  return e;
}

std::optional<std::pair<std::uint64_t, std::uint32_t>> stream_from_json(const nlohmann::json& j) {
  if (j.is_null()) return std::nullopt;
  return std::pair{j.at("bytes").get<std::uint64_t>(), j.at("crc32").get<std::uint32_t>()};
}

// A --resume run: the options that would change what is simulated or written
// come from the checkpoint. --dt and --integrator may be given on purpose (to
// get past a blow-up); the run is then no longer a continuation.
void refuse_with_resume(const RunArgs& a) {
  std::vector<std::string> options = {"SCENE", "--n", "--set"};
  for (const ToggleInfo& t : toggle_table()) options.push_back("--" + std::string(t.name));
  for (const char* o : {"--every", "--energy-every", "--vtk", "--render", "--render-size", "--show-forces",
                        "--frame-every", "--video", "--fps", "--reorder-every", "--preconditioner", "--newton",
                        "--matrix-precision", "--warm-start", "--require-convergence"})
    options.emplace_back(o);
  for (const std::string& o : options)
    if (a.was_given(o))
      bad_option(o, std::string("cannot be changed when resuming: the checkpoint ") + a.resume +
                        " holds the scene, its settings and what the run writes");
}

}  // namespace

nlohmann::ordered_json energy_state_json(const EnergyBreakdown& e) {
  return {{"kinetic", e.kinetic}, {"potential", e.potential}};
}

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
    if (!plan.vtk.empty() &&
        !std::filesystem::is_regular_file(plan.vtk / std::filesystem::path(VtkSeries::frame_file(std::size_t(k))), ec))
      throw std::runtime_error(plan.vtk + ": ParaView frame " + std::to_string(k) + " of the checkpoint is missing");
    if (!plan.render.empty() && !std::filesystem::is_regular_file(frame_path(plan.render, k), ec))
      throw std::runtime_error(frame_path(plan.render, k).string() + ": rendered frame " + std::to_string(k) +
                               " of the checkpoint is missing");
  }
}

namespace {

// The options' own checks, in the order the command line makes them (the first
// problem is the one reported): the run's (check_run_request), then its files'.
// Sets the frame size.
void check_options(const RunArgs& a, OutputPlan& plan) {
  const bool resuming = !a.resume.empty();
  if (resuming) refuse_with_resume(a);
  check_run_request(a);
  check_int_option("--every", a.every, kEveryRange);
  check_int_option("--checkpoint-every", a.checkpoint_every, kCheckpointEveryRange);
  if (a.every > 0 && a.out.empty()) bad_option("--every", "needs --out DIR");
  if (a.checkpoint_every > 0 && a.out.empty() && !resuming) bad_option("--checkpoint-every", "needs --out DIR");
  check_int_option("--frame-every", a.frame_every, kFrameEveryRange);
  check_int_option("--fps", a.fps, kFpsRange);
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
}

// A --resume run: the scene, its settings, its end and its outputs from the
// checkpoint; the end and the threads the command line's, if it gives them.
void plan_from_checkpoint(const RunArgs& a, RunPlan& p) {
  OutputPlan& plan = p.outputs;
  SimulationOptions& opts = p.options;
  opts = engine_options(a.engine);
  const std::optional<IntegratorKind> requested = requested_integrator("--integrator", a.integrator);
  Checkpoint c = read_checkpoint_file(a.resume, a.engine.max_memory_gib);
  ResumePoint r;
  r.checkpoint = a.resume;
  r.step = c.state.steps;
  try {
    const auto app = nlohmann::json::parse(c.application);
    if (app.at("format").get<std::string>() != "psys run") throw std::invalid_argument("not written by psys run");
    p.source = app.at("source").get<std::string>();
    p.steps = app.at("steps").get<std::int64_t>();
    p.integrator_source = parse_integrator_source(app.at("integrator_source").get<std::string>());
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
    check_resume_point(r, plan, p.steps);
  } catch (const std::exception& e) {
    throw SceneError(a.resume, "application", std::string("not a psys run checkpoint: ") + e.what());
  }
  // Runtime settings are this run's own; what changes results is the checkpoint's.
  const SimulationOptions runtime = opts;
  opts = c.options;
  opts.pin_threads = runtime.pin_threads;
  opts.execution = runtime.execution;
  p.scene = std::move(c.scene);
  p.state = std::move(c.state);
  if (requested) {
    opts.integrator = *requested;
    p.integrator_source = IntegratorSource::option;
    if (opts.integrator != c.options.integrator) p.state->integrator = IntegratorState{};  // starts cold
  }
  if (a.s.dt) p.scene.params.time_step = *a.s.dt;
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
  p.resume = std::move(r);
}

// The checks of a resume that need its end: the steps (--steps or --duration
// count from step 0, also when resuming), where it writes and what it continues,
// all before it changes anything.
void check_resume(const RunArgs& a, RunPlan& p) {
  const ResumePoint& resume = *p.resume;
  OutputPlan& plan = p.outputs;
  p.h = p.scene.params.time_step;
  p.steps = requested_steps(a, p.h, p.steps);
  if (p.steps < resume.step)
    bad_option(a.steps ? "--steps" : "--duration",
               std::to_string(p.steps) + " steps end before the checkpoint's step " + std::to_string(resume.step) +
                   " (they count from step 0, not from the checkpoint)");
  check_output_dir(a.out.empty() ? "--resume" : "--out", plan.dir, kRunFiles);
  // The frame outputs it continues, the checkpoint's own (none with another --out).
  if (!plan.vtk.empty()) check_output_dir("--resume", plan.vtk, {"series.pvd"});
  if (!plan.render.empty()) check_output_dir("--resume", plan.render);
  if (!plan.video.empty()) check_output_file("--resume", plan.video);
  try {
    verify_resume_outputs(plan, resume);
  } catch (const std::runtime_error& e) {
    throw SceneError(a.resume, "", std::string("cannot continue its outputs: ") + e.what());
  }
  check_run_size(p.scene, p.options.integrator, p.steps, a.engine.max_memory_gib, a.resume);
  p.options.threads = a.threads;
}

// A run from a scene at step 0: the run (run_request.hpp) and the command line's outputs.
void plan_from_scene(const RunArgs& a, RunPlan& p) {
  static_cast<RunCore&>(p) = plan_run_core(a, load_scene_args(a.s, a.engine.max_memory_gib), a.s.scene);
  OutputPlan& plan = p.outputs;
  plan.dir = a.out;
  plan.every = a.every;
  plan.energy_every = a.energy_every;
  plan.checkpoint_every = a.checkpoint_every;
  plan.frame_every = a.frame_every > 0 ? a.frame_every : std::max<std::int64_t>(1, std::llround(1.0 / (30.0 * p.h)));
  plan.vtk = a.vtk.empty() ? "" : std::filesystem::absolute(a.vtk).string();
  plan.render = a.render.empty() ? "" : std::filesystem::absolute(a.render).string();
  plan.video = a.video.empty() ? "" : std::filesystem::absolute(a.video).string();
  plan.fps = a.fps;
  plan.show_forces = a.show_forces;
}

}  // namespace

RunPlan make_run_plan(const RunArgs& a) {
  const bool resuming = !a.resume.empty();
  RunPlan p;
  p.scene_arg = a.s.scene;
  p.checkpoint_file = a.resume;
  check_options(a, p.outputs);
  // The scene and where the run starts: a scene argument at step 0, or a checkpoint.
  if (resuming) {
    plan_from_checkpoint(a, p);
    check_resume(a, p);
  } else {
    plan_from_scene(a, p);
  }
  // No output may replace an input or another output (the --trace that would
  // become summary.json, the scene file or the checkpoint).
  const OutputPlan& plan = p.outputs;
  OutputPaths paths;
  if (resuming)
    paths.inputs.push_back({"--resume", a.resume});
  else if (names_a_file(a.s.scene))
    paths.scene_inputs.push_back({"SCENE", a.s.scene});
  if (!a.trace.empty()) paths.files.push_back({"--trace", a.trace});
  if (!plan.video.empty()) paths.files.push_back({"--video", plan.video});
  if (!plan.dir.empty()) paths.dirs.push_back({a.out.empty() ? "--resume" : "--out", plan.dir, kRunFiles});
  if (!plan.vtk.empty()) paths.dirs.push_back({"--vtk", plan.vtk, {"series.pvd"}});
  if (!plan.render.empty()) paths.dirs.push_back({"--render", plan.render, {}});
  check_output_conflicts(paths);
  return p;
}

void restore_state(Simulation& sim, const RunPlan& plan) {
  if (!plan.state) return;
  try {
    sim.restore(*plan.state);
  } catch (const std::invalid_argument& e) {
    throw SceneError(plan.checkpoint_file, "state", e.what());
  }
}

EnergyBreakdown initial_energy(Simulation& sim, const RunPlan& plan) {
  if (plan.resume) {
    // Before any output opens.
    refuse_too_dense_resumed(sim.scene(), plan.state ? plan.state->neighbour_list_x : std::vector<Vec2>{},
                             plan.checkpoint_file);
    return plan.resume->e0;
  }
  return measure_initial_energy(sim, plan.scene_arg);
}

}  // namespace psys::cli
