// psys.Scene, psys.preset, psys.presets, psys.load_scene, psys.scene_from_json.
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include <cmath>

#include "bindings.hpp"
#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "cli/scene_source.hpp"
#include "psys/presets.hpp"
#include "psys/scene_fields.hpp"

namespace psys::python {

static_assert(sizeof(Vec2) == 2 * sizeof(double), "Vec2 must be two packed doubles for the (n, 2) views");

py::array vec2_view(std::vector<Vec2>& v, py::handle base, bool writeable) {
  return view(reinterpret_cast<double*>(v.data()), {py::ssize_t(v.size()), 2},
              {py::ssize_t(sizeof(Vec2)), py::ssize_t(sizeof(double))}, base, writeable);
}

void assign_vec2(std::vector<Vec2>& v, const py::array_t<double>& a, const std::string& name) {
  if (a.ndim() != 2 || a.shape(0) != py::ssize_t(v.size()) || a.shape(1) != 2)
    throw std::invalid_argument(name + ": expected an array of shape (" + std::to_string(v.size()) + ", 2)");
  // Through a copy: `a` may be a view of `v` itself (sim.x = sim.x[::-1]).
  auto r = a.unchecked<2>();
  std::vector<Vec2> values(v.size());
  for (py::ssize_t i = 0; i < r.shape(0); ++i) values[std::size_t(i)] = Vec2(r(i, 0), r(i, 1));
  std::copy(values.begin(), values.end(), v.begin());
}

namespace {

template <class T>
struct IndexTuple : std::false_type {};
template <std::size_t N>
struct IndexTuple<std::array<Index, N>> : std::true_type {};

// One field of an element array as a read-only view (a path: a list of copies).
template <class T>
py::object field_view(std::vector<T>& v, py::handle base) {
  const auto m = py::ssize_t(v.size());
  constexpr auto stride = py::ssize_t(sizeof(T));
  if constexpr (std::is_same_v<T, double> || std::is_same_v<T, Index>) {
    return view(v.data(), {m}, {stride}, base, false);
  } else if constexpr (std::is_same_v<T, std::uint8_t>) {  // a flag
    static_assert(sizeof(bool) == sizeof(std::uint8_t));
    return view(reinterpret_cast<bool*>(v.data()), {m}, {1}, base, false);
  } else if constexpr (std::is_same_v<T, Vec2>) {
    return view(reinterpret_cast<double*>(v.data()), {m, 2}, {stride, py::ssize_t(sizeof(double))}, base, false);
  } else if constexpr (IndexTuple<T>::value) {
    return view(reinterpret_cast<Index*>(v.data()), {m, py::ssize_t(std::tuple_size_v<T>)},
                {stride, py::ssize_t(sizeof(Index))}, base, false);
  } else if constexpr (std::is_same_v<T, std::array<double, 3>>) {
    return view(reinterpret_cast<double*>(v.data()), {m, 3}, {stride, py::ssize_t(sizeof(double))}, base, false);
  } else {
    static_assert(std::is_same_v<T, std::vector<Keyframe>>, "a field type the Python views do not know");
    py::list paths;
    for (const std::vector<Keyframe>& path : v) {
      py::array_t<double> a({py::ssize_t(path.size()), py::ssize_t(3)});
      auto w = a.mutable_unchecked<2>();
      for (std::size_t k = 0; k < path.size(); ++k) {
        w(py::ssize_t(k), 0) = path[k].t;
        w(py::ssize_t(k), 1) = path[k].y.x();
        w(py::ssize_t(k), 2) = path[k].y.y();
      }
      paths.append(a);
    }
    return paths;
  }
}

constexpr std::string_view kIdsAttribute = "ids";

// fn(attribute name, array declaration, field declaration) for each attribute of
// element_attributes().
template <class F>
void for_each_element_attribute(F&& fn) {
  fields::for_each_array([&](const auto& array) {
    fields::for_each_field(array, [&](const auto& field) {
      using A = typename std::decay_t<decltype(array)>::array_type;
      if constexpr (std::is_same_v<A, Particles>) {
        if (field.name == "x" || field.name == "v") return;
        fn(field.name == "id" ? kIdsAttribute : field.name, array, field);
      } else if (field.kind == fields::Kind::particles) {
        fn(array.name, array, field);
      }
    });
  });
}

}  // namespace

py::dict element_arrays(Scene& s, py::handle base) {
  py::dict out;
  fields::for_each_array([&](const auto& array) {
    py::dict fields_of;
    fields::for_each_field(array, [&](const auto& field) {
      fields_of[py::str(std::string(field.name))] = field_view((s.*array.member).*field.member, base);
    });
    out[py::str(std::string(array.name))] = fields_of;
  });
  return out;
}

std::vector<std::string> element_attributes() {
  std::vector<std::string> names;
  for_each_element_attribute([&](std::string_view name, const auto&, const auto&) { names.emplace_back(name); });
  return names;
}

py::object element_attribute(Scene& s, const std::string& attribute, py::handle base) {
  py::object out;
  for_each_element_attribute([&](std::string_view name, const auto& array, const auto& field) {
    if (name == attribute) out = field_view((s.*array.member).*field.member, base);
  });
  if (!out) throw std::logic_error("no element attribute " + attribute);
  return out;
}

OverrideArgs override_args(const py::object& set) {
  OverrideArgs a;
  if (set.is_none()) return a;
  if (py::isinstance<py::dict>(set)) {
    for (const auto& [k, v] : set.cast<py::dict>()) {
      if (!py::isinstance<py::str>(k))
        throw py::type_error("set: the parameter names are strings, found " + std::string(py::repr(k)));
      const std::string key = py::str(k);
      const auto not_a_number = [&] {
        return py::type_error("set: " + key + "=" + std::string(py::repr(v)) + " is not a number");
      };
      if (py::isinstance<py::bool_>(v) || py::isinstance<py::str>(v) || !py::hasattr(v, "__float__"))
        throw not_a_number();
      double value = 0.0;
      try {
        value = py::float_(py::reinterpret_borrow<py::object>(v));
      } catch (const py::error_already_set&) {
        throw not_a_number();
      }
      a.overrides.emplace_back(key, value);
    }
    return a;
  }
  if (py::isinstance<py::str>(set)) {
    a.sets.push_back(set.cast<std::string>());
    return a;
  }
  const auto wrong = [&set](const py::handle& item) {
    return py::type_error("set=" + std::string(py::repr(set)) + ": expected {name: number} or [\"name=value\", ...], " +
                          "found " + std::string(py::repr(item)) + " (" +
                          std::string(py::str(item.get_type().attr("__name__"))) + ")");
  };
  if (!py::isinstance<py::iterable>(set)) throw wrong(set);
  for (const auto& item : set) {
    if (!py::isinstance<py::str>(item)) throw wrong(item);
    a.sets.push_back(item.cast<std::string>());
  }
  return a;
}

ParameterOverrides parse_overrides(const py::object& set) {
  const OverrideArgs a = override_args(set);
  return cli::parse_overrides(a.overrides, a.sets);
}

py::object get_toggle(const Toggles& t, const ToggleInfo& toggle) {
  const int v = toggle.get(t);
  if (toggle.on_off()) return py::bool_(v != 0);
  return py::str(std::string(toggle.choice(v)));
}

namespace {
// True/False, or the command line's "on"/"off".
bool on_off(const std::string& option, const py::object& v) {
  if (py::isinstance<py::bool_>(v)) return v.cast<bool>();
  return cli::parse_on_off(option, py::str(v));
}
}  // namespace

void set_toggle(Toggles& t, const ToggleInfo& toggle, const py::object& value) {
  const std::string option = "--" + std::string(toggle.name);
  toggle.set(t, toggle.on_off() ? int(on_off(option, value)) : cli::parse_toggle(option, toggle, py::str(value)));
}

namespace {

std::string preset_names() {
  std::string names;
  for (const auto& p : presets()) names += (names.empty() ? "" : ", ") + std::string(p.name);
  return names;
}

Scene preset_scene(const std::string& name, std::optional<Index> n, const py::object& set) {
  const ParameterOverrides overrides = parse_overrides(set);
  const std::optional<Scene> s = cli::build_preset(name, PresetOptions{n});  // as psys run builds one
  if (!s) throw SceneError(name, "", "no such preset (presets: " + preset_names() + ")");
  if (overrides.empty()) return *s;
  return scene_from_json(scene_to_json(*s), "preset " + name, overrides);
}

py::dict parameters_dict(const Parameters& p) {
  py::dict d;
  for (const auto& info : parameter_table()) d[py::str(std::string(info.name))] = p.*(info.member);
  return d;
}

constexpr const char* kSceneDoc =
    R"(A scene: particles, springs, triangles, planes, drag springs, parameters and toggles.

Made by psys.preset(name, n=None, set=None), psys.load_scene(path, set=None) or
psys.scene_from_json(text). Parameters are read as attributes (scene.time_step,
scene.spring_stiffness, ...; scene.parameters is all of them as a dict); change
them with scene.with_parameters(name=value, ...), which returns a new scene with
the per-element values left at the defaults re-resolved, as `psys run --set` does.
Toggles (external, collisions, area, repulsion) are read-write attributes.
x, v are (n, 2) float64 views of the scene's arrays (writeable); ids, mass, radius,
locked, springs (m, 2), triangles (m, 3) are read-only views.
Scenes pickle (as their scene-file JSON), so they can be sent to Dask workers.)";

}  // namespace

void bind_scene(py::module_& m) {
  py::class_<Scene> scene(m, "Scene", kSceneDoc);
  scene.attr("__module__") = "psys";  // as users name it (and pickle finds it)
  scene
      .def_property(
          "name", [](const Scene& s) { return s.name; },
          [](Scene& s, const py::str& name) {
            s.name = std::string(name);  // a str is UTF-8 (a lone surrogate raises UnicodeEncodeError)
          },
          "The scene's name (a str).")
      .def_property_readonly("num_particles", [](const Scene& s) { return s.particles.size(); })
      .def_property_readonly("num_springs", [](const Scene& s) { return s.springs.size(); })
      .def_property_readonly("num_triangles", [](const Scene& s) { return s.triangles.size(); })
      .def_property_readonly("num_planes", [](const Scene& s) { return s.planes.size(); })
      .def_property_readonly("num_drag_springs", [](const Scene& s) { return s.drags.size(); })
      .def("__len__", [](const Scene& s) { return s.particles.size(); })
      .def_property_readonly(
          "parameters", [](const Scene& s) { return parameters_dict(s.params); },
          "Every scene parameter by name (a copy).")
      .def(
          "with_parameters",
          [](const Scene& s, py::kwargs kw) { return scene_from_json(scene_to_json(s), s.name, parse_overrides(kw)); },
          "A copy with the given parameters changed before the elements are resolved (as `psys run --set`).")
      .def_property_readonly(
          "recommended_integrator",
          [](const Scene& s) -> py::object {
            if (!s.recommended_integrator) return py::none();
            return py::str(std::string(to_string(*s.recommended_integrator)));
          },
          "The integrator the scene is meant to run with (None: the engine's default).")
      .def_property_readonly(
          "toggles",
          [](const Scene& s) {
            py::dict d;
            for (const ToggleInfo& t : toggle_table()) d[py::str(std::string(t.name))] = get_toggle(s.toggles, t);
            return d;
          },
          "The toggles as a dict (a copy).")
      .def("to_json", &scene_to_json, "The scene file's text (format version 1).")
      .def(
          "save",
          [](const Scene& s, const std::filesystem::path& path) {
            cli::check_output_file("save", path, true);  // ValueError for a path that cannot take the file
            // What load_scene would refuse (a NaN written into x, a velocity on a
            // locked particle) is refused here, before the file is touched.
            validate_scene(s, "save " + path.string());
            save_scene_file(s, path);
          },
          py::arg("path"), "Writes the scene file (atomically).")
      .def("copy", [](const Scene& s) { return s; })
      .def("__copy__", [](const Scene& s) { return s; })
      .def("__deepcopy__", [](const Scene& s, py::dict) { return s; })
      .def("__repr__",
           [](const Scene& s) {
             return "<psys.Scene '" + s.name + "': " + std::to_string(s.particles.size()) + " particles, " +
                    std::to_string(s.springs.size()) + " springs, " + std::to_string(s.triangles.size()) +
                    " triangles>";
           })
      .def(py::pickle(
          [](const Scene& s) {
            validate_scene(s, "pickle " + s.name);  // what unpickling would refuse or change
            return py::make_tuple(s.name, scene_to_json(s));
          },
          [](const py::tuple& t) {
            Scene s = scene_from_json(t[1].cast<std::string>(), t[0].cast<std::string>());
            s.name = t[0].cast<std::string>();
            return s;
          }))
      .def_property(
          "x", [](py::object self) { return vec2_view(self.cast<Scene&>().particles.x, self, true); },
          [](Scene& s, const py::array_t<double>& a) { assign_vec2(s.particles.x, a, "x"); },
          "Positions [m], an (n, 2) float64 view (assigning an array copies into it).")
      .def_property(
          "v", [](py::object self) { return vec2_view(self.cast<Scene&>().particles.v, self, true); },
          [](Scene& s, const py::array_t<double>& a) { assign_vec2(s.particles.v, a, "v"); },
          "Velocities [m/s], an (n, 2) float64 view.");
  for (const std::string& name : element_attributes())
    scene.def_property_readonly(name.c_str(),
                                [name](py::object self) { return element_attribute(self.cast<Scene&>(), name, self); });
  scene.def(
      "arrays", [](py::object self) { return element_arrays(self.cast<Scene&>(), self); },
      "Every element array's fields as read-only views: {array: {field: array}} (particles, springs, triangles, "
      "bends, planes, drag_springs; a drag spring's path is a list of (k, 3) [t, x, y] arrays, copies).");
  for (const ToggleInfo& t : toggle_table())
    scene.def_property(
        std::string(t.name).c_str(), [&t](const Scene& s) { return get_toggle(s.toggles, t); },
        [&t](Scene& s, const py::object& v) { set_toggle(s.toggles, t, v); });
  for (const auto& info : parameter_table())
    scene.def_property_readonly(
        std::string(info.name).c_str(), [member = info.member](const Scene& s) { return s.params.*member; },
        (std::string(info.meaning) + " [" + std::string(info.unit) + "]").c_str());

  m.def(
      "presets",
      [] {
        py::list l;
        for (const auto& p : presets())
          l.append(py::dict(py::arg("name") = std::string(p.name), py::arg("description") = std::string(p.description),
                            py::arg("sized") = p.sized));
        return l;
      },
      "The built-in scenes: [{'name', 'description', 'sized'}, ...].");
  m.def("preset", &preset_scene, py::arg("name"), py::arg("n") = py::none(), py::arg("set") = py::none(),
        "The built-in scene `name`; `n` sizes a sized preset (jelly, gas, bodies); `set` ({name: value} or "
        "['name=value']) changes parameters before the elements are resolved. ValueError for an unknown name or size.");
  m.def(
      "load_scene",
      [](const std::filesystem::path& file, const py::object& set, double max_memory) {
        const std::string path = file.string();
        cli::check_max_memory_option("max_memory", max_memory);
        const ParameterOverrides o = parse_overrides(set);
        // As psys run reads a SCENE that names a file (its limits, its messages).
        if (!cli::names_a_file(path)) throw SceneError(path, "", "no such file");
        return cli::load_scene_argument(path, o, {}, max_memory);
      },
      py::arg("path"), py::arg("set") = py::none(), py::arg("max_memory") = 0.0,
      "Reads a scene file (JSON); ValueError naming the file, the element and the field for anything invalid.");
  m.def(
      "scene_from_json",
      [](const std::string& text, const std::string& source, const py::object& set) {
        return scene_from_json(text, source, parse_overrides(set));
      },
      py::arg("text"), py::arg("source") = "<string>", py::arg("set") = py::none(), "A scene from scene-file text.");
  m.def(
      "parameters",
      [] {
        py::list l;
        const Parameters d;
        for (const auto& p : parameter_table())
          l.append(py::dict(py::arg("name") = std::string(p.name), py::arg("unit") = std::string(p.unit),
                            py::arg("default") = d.*(p.member), py::arg("meaning") = std::string(p.meaning)));
        return l;
      },
      "The scene parameters (psys run --help-parameters): [{'name', 'unit', 'default', 'meaning'}, ...].");
  m.def(
      "integrators",
      [] {
        py::list l;
        for (const IntegratorInfo& i : psys::integrators()) l.append(std::string(i.name));
        return l;
      },
      "The integrators' names (psys run --help-integrators), in the integrators table's order.");
}

}  // namespace psys::python
