// The pieces of the Python module psys._psys (python/CMakeLists.txt), one file
// each: scenes, simulations, and the command-like runs (psys.run, psys.scale,
// psys.stability, psys.accuracy).
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <chrono>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "psys/accuracy.hpp"
#include "psys/scene_io.hpp"
#include "psys/simulation.hpp"
#include "psys/toggles.hpp"

namespace psys::python {

namespace py = pybind11;

// A blow-up of Simulation.step, raised in Python as psys.BlowUp (module.cpp)
// with the engine's BlowUp as its attributes.
class BlowUpError : public std::runtime_error {
 public:
  explicit BlowUpError(BlowUp b) : std::runtime_error(describe(b)), blow_up(std::move(b)) {}
  BlowUp blow_up;
};

// A JSON value as the Python object json.loads would make of it (dict, list,
// float, int, str, bool, None); doubles keep every bit.
py::object to_python(const nlohmann::ordered_json& j);

// A CSV cell (accuracy.csv's, stability.csv's) as a Python value: an int, a
// float or a str; an empty cell is NaN, as a CSV reader takes it.
py::object cell_object(const AccuracyCell& c);

// A NumPy array over `data` (not a copy) that keeps `base` (the Python object
// owning the storage) alive; read-only unless `writeable`.
template <class T>
py::array view(T* data, std::vector<py::ssize_t> shape, std::vector<py::ssize_t> strides, py::handle base,
               bool writeable) {
  static T empty{};
  py::array a(py::dtype::of<T>(), std::move(shape), std::move(strides), data ? data : &empty, base);
  if (!writeable) py::detail::array_proxy(a.ptr())->flags &= ~py::detail::npy_api::NPY_ARRAY_WRITEABLE_;
  return a;
}
// Particles::x or ::v (Vec2 = two contiguous doubles) as an (n, 2) float64 view.
py::array vec2_view(std::vector<Vec2>& v, py::handle base, bool writeable);
// `sim.x = a`: copies an (n, 2) array into the engine's array (its buffer stays);
// ValueError naming `name` for another shape.
void assign_vec2(std::vector<Vec2>& v, const py::array_t<double>& a, const std::string& name);
// The scene's element arrays, from their declarations (psys/scene_fields.hpp):
// {array: {field: read-only NumPy view}} for every array and field, a drag
// spring's path as a list of (k, 3) [t, x, y] arrays (copies).
py::dict element_arrays(Scene& s, py::handle base);
// The read-only attributes of Scene and Simulation that view one field: each
// particle field but x and v (writeable attributes of their own), "ids" (the
// particles' "id"), and each element array's particle indices under the array's
// name (springs (m, 2), triangles (m, 3), bends (m, 3), drag_springs (m,)).
std::vector<std::string> element_attributes();
py::object element_attribute(Scene& s, const std::string& attribute, py::handle base);

// set={name: value} or ["name=value", ...] as a request takes it (ScaleRequest,
// StabilityRequest): a dict's entries, whose values its plan checks, or the
// command line's --set words, which its plan parses. Only TypeErrors here, so
// that a bad value is reported where the command line's plan reports it.
struct OverrideArgs {
  ParameterOverrides overrides;
  std::vector<std::string> sets;
};
OverrideArgs override_args(const py::object& set);
// set= parsed and checked: the scene parameters to change before the elements
// are resolved (the command line's --set).
ParameterOverrides parse_overrides(const py::object& set);

// A run's scene as psys.run takes it (`function`, for the messages): a preset
// name, a scene file's path (str or os.PathLike) or a psys.Scene, with `n`,
// set={...}, `dt` (the time_step) and the toggles (by toggle_table() row; None:
// as the scene says) applied. `source` is what the scene is called in messages.
Scene load_run_scene(const py::object& scene_arg, std::optional<Index> n, const py::object& set,
                     std::optional<double> dt, const std::vector<py::object>& toggles, double max_memory_gib,
                     const std::string& function, std::string& source);

// newton="auto" or a whole number, as --newton's text; TypeError for anything else.
std::string newton_arg(const py::object& newton, const std::string& function);

// A toggle (toggle_table()) as a Python value: its choice's name (str), or a bool
// for an on/off toggle.
py::object get_toggle(const Toggles& t, const ToggleInfo& toggle);
// Checked as the command line checks --NAME; an on/off toggle also takes a bool.
void set_toggle(Toggles& t, const ToggleInfo& toggle, const py::object& value);

// An object of a bound class made by T.__new__(T) without __init__ holds no T:
// pybind11 would hand its methods uninitialised memory. Every argument of type T
// (self included) goes through this check first: TypeError naming the class.
template <class T>
void require_constructed(py::handle src) {
  const py::detail::type_info* info = py::detail::get_type_info(typeid(T));
  if (info == nullptr || !PyObject_TypeCheck(src.ptr(), info->type)) return;  // not a T: the caster refuses it
  auto* inst = reinterpret_cast<py::detail::instance*>(src.ptr());
  const py::detail::value_and_holder vh = inst->get_value_and_holder(info, false);
  if (!vh || !vh.holder_constructed())
    throw py::type_error(std::string(info->type->tp_name) +
                         " object was never initialised (made by __new__ without __init__); make one with its "
                         "constructor or factory functions");
}
template <class T>
class ConstructedCaster : public py::detail::type_caster_base<T> {
 public:
  bool load(py::handle src, bool convert) {
    require_constructed<T>(src);
    return py::detail::type_caster_base<T>::load(src, convert);
  }
};

// Ctrl-C and psys.interrupt() for loops that run without the GIL: `due()` is
// cheap enough to call every step; at most every kInterruptLatency seconds it
// takes the GIL and checks for signals (the main thread's Ctrl-C) and for
// interrupt_all(); `raise_if_interrupted()` then throws KeyboardInterrupt (or
// the signal handler's exception).
inline constexpr double kInterruptLatency = 0.05;  // seconds
class InterruptCheck {
 public:
  InterruptCheck();
  // Call without the GIL. True if the loop must stop (an exception is pending: throw
  // py::error_already_set once the GIL is back).
  bool interrupted();

 private:
  std::chrono::steady_clock::time_point next_;
  std::uint64_t generation_;
};
// Makes every InterruptCheck of the process stop its loop (psys.sweep calls it on
// KeyboardInterrupt, so worker threads, which never see signals, stop too).
void interrupt_all();

void bind_scene(py::module_& m);
void bind_simulation(py::module_& m);
void bind_run(py::module_& m);
void bind_accuracy(py::module_& m);

}  // namespace psys::python

namespace pybind11::detail {
template <>
class type_caster<psys::Scene> : public psys::python::ConstructedCaster<psys::Scene> {};
}  // namespace pybind11::detail
