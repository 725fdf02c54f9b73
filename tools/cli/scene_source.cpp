#include "cli/scene_source.hpp"

#include "cli/options.hpp"
#include "cli/outputs.hpp"

#include <charconv>
#include <cmath>
#include <filesystem>

namespace psys::cli {

Scene load_scene_argument(const std::string& arg, const ParameterOverrides& overrides, const PresetOptions& options) {
  if (std::filesystem::exists(arg)) {
    if (options.n) throw SceneError("--n", "", "sizes a preset, not a scene file (" + arg + ")");
    // Parsing holds the text and its JSON tree: about 8 times the file at its
    // peak (a 110 MB jelly of 200k particles peaks at 865 MB).
    std::error_code ec;
    const std::uintmax_t bytes = std::filesystem::file_size(arg, ec);
    const std::uint64_t have = available_memory_bytes();
    if (!ec && double(bytes) * 8.0 > double(have))
      throw SceneError(arg, "",
                       "a " + measured(double(bytes) / double(1 << 30), 4) +
                           " GiB scene file needs about 8 times that to read, more than the " +
                           measured(double(have) / double(1 << 30), 3) + " GiB available");
    return load_scene_file(arg, overrides);
  }
  std::optional<Scene> preset;
  try {
    preset = make_preset(arg, options);
  } catch (const std::invalid_argument& e) {
    throw SceneError("--n", "", e.what());
  }
  if (preset) {
    if (overrides.empty()) return *preset;
    return scene_from_json(scene_to_json(*preset), "preset " + arg, overrides);
  }
  std::string names;
  for (const auto& p : presets()) names += (names.empty() ? "" : ", ") + std::string(p.name);
  const bool looks_like_file = arg.find('/') != std::string::npos || arg.find('.') != std::string::npos;
  throw SceneError(arg, "", looks_like_file ? "no such file" : "no such file or preset (presets: " + names + ")");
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

}  // namespace psys::cli
