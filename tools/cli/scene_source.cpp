#include "cli/scene_source.hpp"

#include "cli/options.hpp"
#include "cli/outputs.hpp"

#include <charconv>
#include <cmath>
#include <filesystem>
#include <new>

namespace psys::cli {

Scene load_scene_argument(const std::string& arg, const ParameterOverrides& overrides, const PresetOptions& options,
                          double max_memory_gib) {
  if (names_a_file(arg)) {
    if (options.n) throw SceneError("--n", "", "sizes a preset, not a scene file (" + arg + ")");
    // read_input_file refuses a file whose text alone would not fit, and reads a
    // pipe or a device only that far; check_scene_parse_size what its parse
    // would need (the text, its JSON tree, the scene).
    const std::string text = read_input_file(arg, "scene file", max_memory_gib, kSceneReadFactor);
    check_scene_parse_size(text, arg, max_memory_gib);
    return scene_from_json(text, arg, overrides);
  }
  if (options.n) check_preset_size(arg, *options.n, !overrides.empty(), max_memory_gib);
  const std::optional<Scene> preset = build_preset(arg, options);
  if (preset) {
    if (overrides.empty()) return *preset;
    const std::string text = scene_to_json(*preset);
    check_scene_parse_size(text, "preset " + arg, max_memory_gib);
    return scene_from_json(text, "preset " + arg, overrides);
  }
  std::string names;
  for (const auto& p : presets()) names += (names.empty() ? "" : ", ") + std::string(p.name);
  const bool looks_like_file = arg.find('/') != std::string::npos || arg.find('.') != std::string::npos;
  throw SceneError(arg, "", looks_like_file ? "no such file" : "no such file or preset (presets: " + names + ")");
}

std::optional<Scene> build_preset(const std::string& name, const PresetOptions& options) {
  try {
    return make_preset(name, options);
  } catch (const std::invalid_argument& e) {
    throw SceneError("--n", "", e.what());
  } catch (const std::bad_alloc&) {
    throw SceneError("preset " + name, "",
                     "cannot allocate its elements" + (options.n ? " at --n " + std::to_string(*options.n) : "") +
                         " (not enough memory for this process): ask for fewer");
  }
}

std::pair<std::string, double> parse_override(const std::string& text) {
  const auto eq = text.find('=');
  if (eq == std::string::npos || eq == 0) throw SceneError("--set", text, "expected KEY=VALUE");
  const std::string key = text.substr(0, eq), value = text.substr(eq + 1);
  double v = 0.0;
  const auto [end, ec] = std::from_chars(value.data(), value.data() + value.size(), v);
  if (ec != std::errc() || end != value.data() + value.size() || !std::isfinite(v))
    throw SceneError("--set", key, "expected a finite number, got \"" + value + "\"");
  return {key, v};
}

ParameterOverrides parse_overrides(const ParameterOverrides& given, const std::vector<std::string>& sets) {
  ParameterOverrides o = given;
  for (const auto& [key, v] : given)
    if (!std::isfinite(v))
      throw SceneError("--set", key,
                       std::string("expected a finite number, got \"") +
                           (std::isnan(v) ? "nan"
                            : v > 0       ? "inf"
                                          : "-inf") +
                           "\"");
  for (const std::string& s : sets) o.push_back(parse_override(s));
  return o;
}

}  // namespace psys::cli
