// psys._run, psys._scale and psys._stability: `psys run`, `psys scale` and
// `psys stability` without their files.
//
// They drive the engine exactly as tools/cli/run_command.cpp, scale_command.cpp
// and stability_command.cpp do: the same checks in the same order (psys.run,
// psys.scale and psys.stability build the same RunRequest, ScaleRequest and
// StabilityRequest as the commands, tools/cli/run_request.hpp, scale_plan.hpp
// and stability_plan.hpp), the same scene loading, the same step
// loop (tools/cli/run_loop.hpp: the energy measured at the same steps as
// energy.csv) and the same summary fields (tools/cli/run_summary.hpp's
// summary_json; tests/python/test_run.py compares the two, field names and
// values, bit for bit). What only concerns files (--out, --every, --vtk, --render,
// --checkpoint-every, --resume, --trace) is not here: psys.Simulation has
// checkpoint() and psys.resume().
#include <pybind11/stl.h>

#include <chrono>
#include <cmath>
#include <cstring>

#include "bindings.hpp"
#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "cli/profile_report.hpp"
#include "cli/run_loop.hpp"
#include "cli/run_request.hpp"
#include "cli/run_summary.hpp"
#include "cli/scale_plan.hpp"
#include "cli/scene_source.hpp"
#include "cli/stability_plan.hpp"
#include "psys/presets.hpp"

namespace psys::python {

namespace {

// The keyword options of one call, taken out one by one; what is left is a TypeError.
class Options {
 public:
  Options(py::dict d, std::string function) : d_(std::move(d)), function_(std::move(function)) {}
  bool has(const char* k) const { return d_.contains(k) && !d_[k].is_none(); }
  template <class T>
  std::optional<T> take(const char* k) {
    if (!d_.contains(k)) return std::nullopt;
    py::object v = d_[k];
    PyDict_DelItemString(d_.ptr(), k);
    if (v.is_none()) return std::nullopt;
    try {
      return v.cast<T>();
    } catch (const py::cast_error&) {
      throw py::type_error(function_ + "(): " + k + "=" + std::string(py::repr(v)) + " has the wrong type");
    }
  }
  py::object take_object(const char* k) {
    if (!d_.contains(k)) return py::none();
    py::object v = d_[k];
    PyDict_DelItemString(d_.ptr(), k);
    return v;
  }
  void finish() const {
    for (const auto& [k, v] : d_)
      throw py::type_error(function_ + "() got an unexpected keyword argument '" + std::string(py::str(k)) + "'");
  }

 private:
  py::dict d_;
  std::string function_;
};

// An int, a list of them or the command line's "a,b,c": the comma-separated text.
std::string list_text(const py::object& v) {
  if (py::isinstance<py::str>(v)) return v.cast<std::string>();
  if (py::isinstance<py::int_>(v) || py::isinstance<py::float_>(v)) return py::str(v);
  std::string text;
  for (const auto& e : v) text += (text.empty() ? "" : ",") + std::string(py::str(e));
  return text;
}

// A preset name, or a scene file's path as str or os.PathLike (pathlib.Path):
// the text SCENE would be (SceneError for an empty one, as SCENE's). TypeError
// for anything else, saying that the scene must be `expected`.
std::string scene_text(const py::object& scene_arg, const std::string& function, const std::string& expected) {
  py::object text = scene_arg;
  if (!py::isinstance<py::str>(text) && py::hasattr(text, "__fspath__")) text = text.attr("__fspath__")();
  if (!py::isinstance<py::str>(text))
    throw py::type_error(function + "(): scene=" + std::string(py::repr(scene_arg)) + " must be " + expected);
  std::string source = text.cast<std::string>();
  if (source.empty()) cli::bad_option("SCENE", cli::kEmptyValue);
  return source;
}

// (A, B) or the command line's "A:B": --dt-range's text, an int as str writes
// it and any other number as repr writes the float it is (which reads back as
// that double).
std::string dt_range_text(const py::object& v, const std::string& function) {
  if (py::isinstance<py::str>(v)) return v.cast<std::string>();
  const auto wrong = [&] {
    return py::type_error(function + "(): dt_range=" + std::string(py::repr(v)) + " must be (A, B) or \"A:B\"");
  };
  if (!py::isinstance<py::sequence>(v)) throw wrong();
  const auto items = v.cast<py::sequence>();
  if (items.size() != 2) cli::bad_option("--dt-range", "dt_range is (A, B), two numbers");
  std::string text;
  for (const py::handle e : items) {
    if (py::isinstance<py::bool_>(e) || py::isinstance<py::str>(e) || !py::hasattr(e, "__float__")) throw wrong();
    if (!text.empty()) text += ':';
    if (py::isinstance<py::int_>(e))
      text += py::str(e).cast<std::string>();
    else
      text += py::repr(py::float_(py::reinterpret_borrow<py::object>(e))).cast<std::string>();
  }
  return text;
}

cli::EngineArgs engine_args(Options& o) {
  cli::EngineArgs a;
  if (auto v = o.take<bool>("pin_threads")) a.pin_threads = *v;
  if (auto v = o.take<int>("reorder_every")) a.reorder_every = *v;
  if (auto v = o.take<std::size_t>("grain")) a.grain = *v;
  if (auto v = o.take<std::size_t>("serial_below")) a.serial_below = *v;
  if (auto v = o.take<std::string>("preconditioner")) a.preconditioner = *v;
  if (py::object v = o.take_object("newton"); !v.is_none()) a.newton = newton_arg(v, "run");
  if (auto v = o.take<double>("newton_tolerance")) a.newton_tolerance = *v;
  if (auto v = o.take<std::string>("matrix_precision")) a.matrix_precision = *v;
  if (auto v = o.take<std::string>("warm_start")) a.warm_start = *v;
  if (auto v = o.take<bool>("require_convergence")) a.require_convergence = *v;
  if (auto v = o.take<double>("max_memory")) a.max_memory_gib = *v;
  return a;
}

// Steps of a loop without the GIL, checked for Ctrl-C (KeyboardInterrupt, no result).
void stop_if_interrupted(InterruptCheck& check) {
  if (!check.interrupted()) return;
  py::gil_scoped_acquire acquire;
  throw py::error_already_set();
}

// psys.run's StepHooks: energy.csv's rows kept in memory, Ctrl-C checked.
class EnergyRows final : public cli::StepHooks {
 public:
  explicit EnergyRows(std::int64_t expected) { rows_.reserve(std::size_t(expected) * 5); }
  void add(std::int64_t k, double t, const EnergyBreakdown& e) {
    rows_.insert(rows_.end(), {double(k), t, e.kinetic, e.potential_total(), e.total()});
  }
  void energy_row(std::int64_t k, double t, const EnergyBreakdown& e) override { add(k, t, e); }
  bool after_step(Simulation&, cli::EnergyTrack&) override {
    stop_if_interrupted(check_);
    return true;
  }
  const std::vector<double>& rows() const { return rows_; }  // step, time, kinetic, potential, total

 private:
  std::vector<double> rows_;
  InterruptCheck check_;
};

// psys.stability's hooks: Ctrl-C checked at every step.
class InterruptStudy final : public cli::StabilityHooks {
 public:
  void stepped(std::int64_t, double) override { stop_if_interrupted(check_); }

 private:
  InterruptCheck check_;
};

}  // namespace

Scene load_run_scene(const py::object& scene_arg, std::optional<Index> n, const py::object& set,
                     std::optional<double> dt, const std::vector<py::object>& toggles, double max_memory_gib,
                     const std::string& function, std::string& source) {
  // A preset name or a path (as load_scene_args loads SCENE), or a Scene, with
  // --set and --dt applied before the elements are resolved, then the toggles.
  ParameterOverrides overrides = parse_overrides(set);
  if (dt) overrides.emplace_back("time_step", *dt);
  Scene scene;
  if (py::isinstance<Scene>(scene_arg)) {
    scene = scene_arg.cast<Scene>();
    source = scene.name;
    validate_scene(scene, source);  // what was written into its views since it was made
    if (n) throw SceneError("--n", "", "sizes a preset, not a Scene (" + scene.name + ")");
    if (!overrides.empty()) {
      const std::string name = scene.name;
      scene = scene_from_json(scene_to_json(scene), source, overrides);
      scene.name = name;
    }
  } else {
    source = scene_text(scene_arg, function, "a preset name, a scene file's path or a psys.Scene");
    scene = cli::load_scene_argument(source, overrides, PresetOptions{n}, max_memory_gib);
  }
  for (std::size_t k = 0; k < toggles.size(); ++k)
    if (!toggles[k].is_none()) set_toggle(scene.toggles, toggle_table()[k], toggles[k]);
  return scene;
}

namespace {

py::tuple run(const py::object& scene_arg, py::kwargs kw) {
  Options o(py::dict(kw), "run");
  cli::RunRequest request;
  request.integrator = o.take<std::string>("integrator");
  request.s.dt = o.take<double>("dt");
  request.steps = o.take<std::int64_t>("steps");
  request.duration = o.take<double>("duration");
  const std::optional<Index> n = o.take<Index>("n");
  request.threads = o.take<int>("threads").value_or(request.threads);
  const py::object set = o.take_object("set");
  std::vector<py::object> toggles;  // by toggle_table() row; None: as the scene says
  for (const ToggleInfo& t : toggle_table()) toggles.push_back(o.take_object(std::string(t.name).c_str()));
  request.energy_every = o.take<std::int64_t>("energy_every").value_or(request.energy_every);
  const bool profile = o.take<bool>("profile").value_or(false);
  request.engine = engine_args(o);
  o.finish();

  // The request checked, the scene loaded and the run planned as psys run does.
  cli::check_run_request(request);
  std::string source;
  Scene loaded = load_run_scene(scene_arg, n, set, request.s.dt, toggles, request.engine.max_memory_gib, "run", source);
  cli::RunCore run = cli::plan_run_core(request, std::move(loaded), source);
  const std::int64_t steps = run.steps, energy_every = request.energy_every;
  // The energy rows stay in memory (energy.csv's would be on disk): three copies of
  // 5 doubles a row (the rows, the array, the structured array psys.run returns).
  const std::int64_t energy_rows = (energy_every > 0 ? steps / energy_every : 0) + 2;
  const double rows_bytes = double(energy_rows) * 3.0 * 5.0 * sizeof(double);
  const double max_memory_gib = request.engine.max_memory_gib;
  const double have = double(cli::memory_limit_bytes(max_memory_gib));
  if (double(cli::estimated_run_bytes(run.scene, run.options.integrator)) + rows_bytes > have)
    cli::bad_option(
        "energy_every",
        std::to_string(energy_rows) + " energy rows (steps " + std::to_string(steps) + ", energy_every " +
            std::to_string(energy_every) + ") need about " + cli::measured(rows_bytes / double(1 << 30), 3) +
            " GiB beside the simulation, more than the " + cli::measured(have / double(1 << 30), 3) +
            (max_memory_gib > 0 ? " GiB of max_memory" : " GiB available") + ": write fewer (a larger energy_every)");

  Simulation sim(std::move(run.scene), run.options);
  const Scene& sc = sim.scene();
  cli::EnergyTrack energy;
  energy.e0 = cli::measure_initial_energy(sim, source);
  energy.last = energy.e0;

  // energy.csv's rows (step 0, every energy_every steps, the last step), from psys
  // run's step loop.
  EnergyRows rows(energy_rows);
  rows.add(0, 0.0, energy.e0);
  std::optional<Profiler> profiler;
  if (profile) profiler.emplace(false);
  const cli::LoopSettings loop{steps, energy_every, true, profiler ? &*profiler : nullptr};
  double wall = 0.0;
  {
    py::gil_scoped_release release;
    wall = cli::run_steps(sim, loop, energy, rows);
  }
  const std::optional<BlowUp> blow = cli::run_blow_up(sim, energy);
  cli::close_energy(sim, loop, energy, rows);

  // summary.json's fields, less those of outputs this run has not.
  cli::RunSummary r;
  r.source = source;
  r.integrator_source = run.integrator_source;
  r.dt = run.h;
  r.steps_requested = steps;
  r.wall_seconds = wall;
  r.profile = profiler ? &*profiler : nullptr;
  r.initial_energy = energy.e0;
  r.final_energy = energy.last;
  r.blow_up = blow;
  const nlohmann::ordered_json s = cli::summary_json(sim, r);

  // final.csv's columns: id, x, y, vx, vy.
  const auto np = py::ssize_t(sc.particles.size());
  py::array_t<Index> ids(np);
  py::array_t<double> x({np, py::ssize_t(2)}), v({np, py::ssize_t(2)});
  std::memcpy(ids.mutable_data(), sc.particles.id.data(), std::size_t(np) * sizeof(Index));
  std::memcpy(x.mutable_data(), sc.particles.x.data(), std::size_t(np) * sizeof(Vec2));
  std::memcpy(v.mutable_data(), sc.particles.v.data(), std::size_t(np) * sizeof(Vec2));
  const std::vector<double>& e = rows.rows();
  py::array_t<double> energies({py::ssize_t(e.size() / 5), py::ssize_t(5)});
  if (!e.empty()) std::memcpy(energies.mutable_data(), e.data(), e.size() * sizeof(double));
  return py::make_tuple(to_python(s), energies, ids, x, v);
}

py::list scale(const std::string& scene_name, py::kwargs kw) {
  Options o(py::dict(kw), "scale");
  const py::object n_arg = o.take_object("n");
  const py::object integrator_arg = o.take_object("integrator");
  const py::object threads_arg = o.take_object("threads");
  cli::ScaleRequest request;
  request.scene = scene_name;
  request.steps = o.take<std::int64_t>("steps").value_or(request.steps);
  request.warmup = o.take<std::int64_t>("warmup").value_or(request.warmup);
  request.dt = o.take<double>("dt");
  const py::object set = o.take_object("set");
  request.engine = engine_args(o);
  o.finish();
  if (n_arg.is_none()) cli::bad_option("--n", "give at least one size");
  request.sizes = list_text(n_arg);
  if (!integrator_arg.is_none()) request.integrators = list_text(integrator_arg);
  if (!threads_arg.is_none()) request.threads = list_text(threads_arg);
  OverrideArgs given = override_args(set);  // checked by the plan, as --set is
  request.overrides = std::move(given.overrides);
  request.sets = std::move(given.sets);
  const cli::ScalePlan plan = cli::plan_scale(request);

  // The rows as scale_command.cpp's CSV has them; a run that blew up has NaN figures.
  py::list out;
  for (std::size_t i = 0; i < plan.integrators.size(); ++i)
    for (std::size_t j = 0; j < plan.sizes.size(); ++j)
      for (int t : plan.threads) {
        cli::ScaleRow r;
        {
          py::gil_scoped_release release;
          InterruptCheck check;
          r = cli::run_scale(plan, i, j, t, [&check](const Simulation&) { stop_if_interrupted(check); });
        }
        py::dict row;
        row["scene"] = r.scene;
        row["integrator"] = std::string(to_string(r.integrator));
        row["n"] = r.n;
        row["particles"] = r.particles;
        row["threads"] = r.threads;
        row["steps"] = r.steps;
        for (std::size_t k = 0; k < r.timing.size(); ++k) row[py::str(cli::scale_timing_names()[k])] = r.timing[k];
        row["status"] = r.status;
        for (std::size_t k = 0; k < r.shares.size(); ++k) row[py::str(cli::scale_share_names()[k])] = r.shares[k];
        out.append(row);
      }
  return out;
}

// (stability.csv's rows as dicts, the shared step, the integrators' names, the
// number of energy.csv's points of each, and those points as a (k, 2) array of
// time and total energy).
py::tuple stability(const py::object& scene_arg, py::kwargs kw) {
  Options o(py::dict(kw), "stability");
  cli::StabilityRequest request;
  request.scene = scene_text(scene_arg, "stability", "a preset name or a scene file's path");
  request.n = o.take<Index>("n");
  if (py::object v = o.take_object("integrators"); !v.is_none()) request.integrators = list_text(v);
  if (py::object v = o.take_object("dt_range"); !v.is_none()) request.dt_range = dt_range_text(v, "stability");
  request.duration = o.take<double>("duration").value_or(request.duration);
  request.max_growth = o.take<double>("max_growth").value_or(request.max_growth);
  request.end_growth = o.take<double>("end_growth").value_or(request.end_growth);
  request.ratio = o.take<double>("ratio").value_or(request.ratio);
  request.plot_dt = o.take<double>("plot_dt");
  const py::object set = o.take_object("set");
  request.threads = o.take<int>("threads").value_or(request.threads);
  o.finish();
  OverrideArgs given = override_args(set);  // checked by the plan, as --set is
  request.overrides = std::move(given.overrides);
  request.sets = std::move(given.sets);
  const cli::StabilityPlan plan = cli::plan_stability(request);

  cli::StabilityResults r;
  {
    py::gil_scoped_release release;
    InterruptStudy hooks;
    r = cli::run_stability(plan, hooks);
  }
  py::list limits, names, counts;
  const std::vector<std::string>& columns = cli::stability_columns();
  std::vector<std::vector<std::pair<double, double>>> series;
  py::ssize_t points = 0;
  for (std::size_t i = 0; i < plan.integrators.size(); ++i) {
    const std::vector<cli::StabilityCell> cells = cli::stability_row(plan, r, i);
    py::dict row;
    for (std::size_t k = 0; k < columns.size(); ++k) row[py::str(columns[k])] = cell_object(cells[k]);
    limits.append(row);
    series.push_back(cli::shared_energy(r, i));
    names.append(std::string(to_string(plan.integrators[i])));
    counts.append(series.back().size());
    points += py::ssize_t(series.back().size());
  }
  py::array_t<double> energy({points, py::ssize_t(2)});
  auto e = energy.mutable_unchecked<2>();
  py::ssize_t k = 0;
  for (const auto& one : series)
    for (const auto& [t, E] : one) {
      e(k, 0) = t;
      e(k, 1) = E;
      ++k;
    }
  return py::make_tuple(limits, r.shared, names, counts, energy);
}

}  // namespace

void bind_run(py::module_& m) {
  m.def("_run", &run, py::arg("scene"), "psys.run's engine part: (summary, energies, ids, x, v).");
  m.def("_scale", &scale, py::arg("scene"), "psys.scale's engine part: a list of row dicts.");
  m.def("_stability", &stability, py::arg("scene"),
        "psys.stability's engine part: (limits, shared dt, integrators, points per integrator, points).");
}

}  // namespace psys::python
