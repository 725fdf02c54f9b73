// Turns a SCENE argument (a preset name or a scene file) into a Scene.
#pragma once

#include <optional>
#include <string>

#include "psys/presets.hpp"
#include "psys/scene.hpp"
#include "psys/scene_io.hpp"

namespace psys::cli {

// A path that exists is read as a scene file; otherwise a preset name. `overrides`
// (from --set) apply before the elements are resolved, for presets too. Throws
// SceneError naming the argument when it is neither.
// `preset` sizes a sized preset (--n); it is an error for a file. A file is read
// by read_input_file, limited by `max_memory_gib` (--max-memory; 0: available).
Scene load_scene_argument(const std::string& arg, const ParameterOverrides& overrides, const PresetOptions& preset = {},
                          double max_memory_gib = 0.0);

// make_preset for the command line: a bad --n, or a size this process cannot
// allocate (ulimit -v), is a SceneError (exit 2), not an internal error.
std::optional<Scene> build_preset(const std::string& name, const PresetOptions& options);

// "name=value" -> (name, value); throws SceneError("--set", ...) on malformed input.
std::pair<std::string, double> parse_override(const std::string& text);
// The overrides a scene is loaded with: `given` (already parsed, Python's
// set={name: value}), each value checked as --set's are, then `sets` (--set's
// KEY=VALUE words) parsed, in that order. SceneError naming --set and the key.
ParameterOverrides parse_overrides(const ParameterOverrides& given, const std::vector<std::string>& sets);

}  // namespace psys::cli
