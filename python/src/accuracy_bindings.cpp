// psys._AccuracyStudy: the work-precision study (psys/accuracy.hpp) for
// psys.accuracy, which runs what it asks for through psys.sweep and hands back
// the results; the settings checked, the reference read and the rows computed by
// the same code as psys accuracy's (tools/cli/accuracy_runs.hpp).
#include <pybind11/stl.h>

#include "bindings.hpp"
#include "cli/accuracy_runs.hpp"
#include "cli/options.hpp"
#include "psys/accuracy.hpp"

// _AccuracyStudy.__new__ without __init__ holds no study: refused (bindings.hpp).
namespace pybind11::detail {
template <>
class type_caster<psys::AccuracyStudy> : public psys::python::ConstructedCaster<psys::AccuracyStudy> {};
}  // namespace pybind11::detail

namespace psys::python {

namespace {

// An integrator's name, a list of names or "a,b": the comma-separated text (None: every one).
std::string integrators_text(const py::object& v) {
  if (v.is_none()) return cli::integrator_names(",");
  if (py::isinstance<py::str>(v)) return v.cast<std::string>();
  std::string text;
  for (const auto& e : v) text += (text.empty() ? "" : ",") + e.cast<std::string>();
  return text;
}

// The study of psys.accuracy(scene, ..., **options): `options` are the runs'
// psys.run options; the scene's (n, set, the toggles, max_memory) make the scene
// the study reads its particles (and a reference file's energy) from.
AccuracyStudy make_study(const py::object& scene_arg, const py::object& integrators, const py::object& dt_range,
                         std::int64_t points, double duration, const py::object& reference, std::int64_t repeats,
                         const py::dict& options) {
  const auto range = dt_range.cast<std::vector<double>>();
  if (range.size() != 2) cli::bad_option("--dt-range", "dt_range is (A, B), two numbers");
  const AccuracySettings settings =
      cli::accuracy_settings(integrators_text(integrators), range[0], range[1], points, duration, repeats);
  auto get = [&](const char* k) { return options.contains(k) ? py::object(options[k]) : py::object(py::none()); };
  std::optional<Index> n;
  if (!get("n").is_none()) n = get("n").cast<Index>();
  std::vector<py::object> toggles;
  for (const ToggleInfo& t : toggle_table()) toggles.push_back(get(std::string(t.name).c_str()));
  const double max_memory = get("max_memory").is_none() ? 0.0 : get("max_memory").cast<double>();
  std::string source;
  const Scene scene = load_run_scene(scene_arg, n, get("set"), std::nullopt, toggles, max_memory, "accuracy", source);
  cli::refuse_too_dense(scene, source);
  cli::check_accuracy_size(scene, settings, source);
  std::optional<AccuracyReference> ref;
  if (!reference.is_none()) {
    py::object path = reference;
    if (!py::isinstance<py::str>(path) && py::hasattr(path, "__fspath__")) path = path.attr("__fspath__")();
    ref = cli::read_accuracy_reference("--reference", path.cast<std::string>(), scene, duration);
  }
  return AccuracyStudy(settings, cli::positions_by_id(scene.particles), ref);
}

}  // namespace

void bind_accuracy(py::module_& m) {
  py::class_<AccuracyStudy>(m, "_AccuracyStudy",
                            "psys.accuracy's study: which runs it needs next, and the rows from their results.")
      .def(py::init(&make_study), py::arg("scene"), py::arg("integrators"), py::arg("dt_range"), py::arg("points"),
           py::arg("duration"), py::arg("reference"), py::arg("repeats"), py::arg("options"))
      .def("done", &AccuracyStudy::done)
      .def(
          "next_runs",
          [](const AccuracyStudy& s) {
            py::list out;
            for (const AccuracyRun& r : s.next_runs())
              out.append(py::dict(py::arg("integrator") = std::string(to_string(r.integrator)), py::arg("dt") = r.h,
                                  py::arg("steps") = r.steps, py::arg("reference") = r.reference));
            return out;
          },
          "The runs needed next: dicts of integrator, dt, steps, reference.")
      .def(
          "add_results",
          [](AccuracyStudy& s, const py::list& results) {
            // Each: (x by increasing id as an (n, 2) array, final total energy,
            // blew_up, wall_seconds, force evaluations, Jacobian evaluations, CG iterations).
            std::vector<AccuracyResult> rs;
            for (const py::handle h : results) {
              const auto t = h.cast<py::tuple>();
              AccuracyResult r;
              r.blew_up = t[2].cast<bool>();
              if (!r.blew_up) {
                const auto x = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(t[0]);
                if (!x || x.ndim() != 2 || x.shape(1) != 2) throw py::value_error("add_results: x is an (n, 2) array");
                r.x.resize(std::size_t(x.shape(0)));
                for (py::ssize_t i = 0; i < x.shape(0); ++i) r.x[std::size_t(i)] = Vec2(x.at(i, 0), x.at(i, 1));
                r.energy = t[1].cast<double>();
              }
              r.wall_seconds = t[3].cast<double>();
              r.force_evaluations = t[4].cast<std::int64_t>();
              r.jacobian_evaluations = t[5].cast<std::int64_t>();
              r.cg_iterations = t[6].cast<std::int64_t>();
              rs.push_back(std::move(r));
            }
            s.add_results(std::move(rs));
          },
          py::arg("results"))
      .def(
          "rows",
          [](const AccuracyStudy& s) {
            py::list out;
            const auto columns = accuracy_columns();
            for (const AccuracyRow& r : s.rows()) {
              const std::vector<AccuracyCell> cells = accuracy_cells(s, r);
              py::dict row;
              for (std::size_t i = 0; i < columns.size(); ++i)
                row[py::str(std::string(columns[i]))] = cell_object(cells[i]);
              out.append(row);
            }
            return out;
          },
          "accuracy.csv's rows as dicts (an empty cell is NaN).")
      .def(
          "csv", [](const AccuracyStudy& s) { return accuracy_csv(s); }, "accuracy.csv's text.")
      .def_static("timing_columns", [] {
        py::list out;
        for (std::string_view c : accuracy_columns())
          if (is_accuracy_timing_column(c)) out.append(std::string(c));
        return out;
      });
}

}  // namespace psys::python
