// psys._psys: the C++ half of the Python package psys (python/psys/__init__.py
// is the other). Errors cross into Python as:
//   psys::SceneError, std::invalid_argument -> ValueError (the message the CLI prints after "psys: error: ")
//   BlowUpError                             -> psys.BlowUp (step, time, particle, particle_id, reason, force, ...)
//   psys::TooManyPairs, other std::exception -> RuntimeError; std::bad_alloc -> MemoryError
// Every message is printable text (no control characters, valid UTF-8): SceneError's
// by its constructor, the others through printable_text here.
#include <pybind11/pybind11.h>

#include <atomic>
#include <cmath>
#include <variant>

#include "bindings.hpp"
#include "psys/forces.hpp"
#include "psys/scene_io.hpp"

namespace psys::python {

py::object to_python(const nlohmann::ordered_json& j) {
  switch (j.type()) {
    case nlohmann::json::value_t::null: return py::none();
    case nlohmann::json::value_t::boolean: return py::bool_(j.get<bool>());
    case nlohmann::json::value_t::number_integer: return py::int_(j.get<std::int64_t>());
    case nlohmann::json::value_t::number_unsigned: return py::int_(j.get<std::uint64_t>());
    case nlohmann::json::value_t::number_float: return py::float_(j.get<double>());
    case nlohmann::json::value_t::string: return py::str(j.get_ref<const std::string&>());
    case nlohmann::json::value_t::array: {
      py::list l;
      for (const auto& e : j) l.append(to_python(e));
      return l;
    }
    case nlohmann::json::value_t::object: {
      py::dict d;
      for (const auto& [k, v] : j.items()) d[py::str(k)] = to_python(v);
      return d;
    }
    default: return py::none();
  }
}

py::object cell_object(const AccuracyCell& c) {
  if (const auto* v = std::get_if<std::int64_t>(&c)) return py::int_(*v);
  if (const auto* v = std::get_if<double>(&c)) return py::float_(*v);
  if (const auto* v = std::get_if<std::string>(&c)) return py::str(*v);
  return py::float_(std::nan(""));  // an empty cell: NaN, as a CSV reader takes it
}

namespace {
std::atomic<std::uint64_t> interrupt_generation{0};
const auto interrupt_latency =
    std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(kInterruptLatency));
}  // namespace

void interrupt_all() { interrupt_generation.fetch_add(1); }

InterruptCheck::InterruptCheck()
    : next_(std::chrono::steady_clock::now() + interrupt_latency), generation_(interrupt_generation.load()) {}

bool InterruptCheck::interrupted() {
  if (interrupt_generation.load(std::memory_order_relaxed) != generation_) {
    py::gil_scoped_acquire acquire;
    PyErr_SetString(PyExc_KeyboardInterrupt, "interrupted (psys.sweep was interrupted)");
    return true;
  }
  const auto now = std::chrono::steady_clock::now();
  if (now < next_) return false;
  next_ = now + interrupt_latency;
  py::gil_scoped_acquire acquire;
  return PyErr_CheckSignals() != 0;
}

}  // namespace psys::python

PYBIND11_MODULE(_psys, m) {
  using namespace psys::python;
  m.doc() = "psys: a data-oriented 2D particle and mass-spring simulator (the C++ engine). Use the package psys.";
  m.attr("__version__") = PSYS_VERSION;

  // psys.BlowUp(RuntimeError): the exception object is built here so that its
  // attributes are there whoever catches it.
  static py::handle blow_up_type =
      PyErr_NewExceptionWithDoc("psys.BlowUp",
                                "A simulation step blew up (a non-finite or escaped particle, a diverged solve).\n\n"
                                "Attributes: step (the step whose result was invalid, 1-based), time, particle (its "
                                "index, -1: none), particle_id (its id), reason, force (the largest force kind on "
                                "it at the last good state, or None), force_magnitude [N], last_good_step. The "
                                "simulation is rolled back to the last good state and refuses further steps.",
                                PyExc_RuntimeError, nullptr);
  m.attr("BlowUp") = blow_up_type;

  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const BlowUpError& e) {
      const psys::BlowUp& b = e.blow_up;
      py::object ex = py::reinterpret_borrow<py::object>(blow_up_type)(e.what());
      ex.attr("step") = b.step;
      ex.attr("time") = b.time;
      ex.attr("particle") = b.particle;
      ex.attr("particle_id") = b.particle_id;
      ex.attr("reason") = b.reason;
      ex.attr("force") = b.force ? py::object(py::str(std::string(psys::to_string(*b.force)))) : py::none();
      ex.attr("force_magnitude") = b.force_magnitude;
      ex.attr("last_good_step") = b.step - 1;
      PyErr_SetObject(blow_up_type.ptr(), ex.ptr());
    } catch (const psys::SceneError& e) {
      PyErr_SetString(PyExc_ValueError, e.what());  // printable already (SceneError's constructor)
    } catch (const psys::TooManyPairs& e) {
      PyErr_SetString(PyExc_RuntimeError, psys::printable_text(e.what()).c_str());
    } catch (const py::builtin_exception&) {
      throw;  // pybind11's own (TypeError, ...): its translator sets them
    } catch (const std::invalid_argument& e) {
      PyErr_SetString(PyExc_ValueError, psys::printable_text(e.what()).c_str());
    } catch (const std::bad_alloc&) {
      PyErr_SetString(PyExc_MemoryError, "psys: not enough memory");
    } catch (const std::exception& e) {
      // Messages that carry a path or a name: never bytes Python cannot decode.
      PyErr_SetString(PyExc_RuntimeError, psys::printable_text(e.what()).c_str());
    }
  });

  m.def("_interrupt_all", &interrupt_all,
        "Stops every step loop of the process running without the GIL (they raise KeyboardInterrupt within "
        "about 0.05 s); psys.sweep calls it when it is interrupted.");

  bind_scene(m);
  bind_simulation(m);
  bind_run(m);
  bind_accuracy(m);
}
