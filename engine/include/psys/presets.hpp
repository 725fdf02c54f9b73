// Built-in scenes: the course framework's six, with its exact geometry and
// default parameters (PHYSICS.md). One place builds them for the command line,
// the tests and the benchmarks.
#pragma once

#include <optional>
#include <span>
#include <string_view>

#include "psys/scene.hpp"

namespace psys {

struct PresetInfo {
  std::string_view name;
  std::string_view description;
};
std::span<const PresetInfo> presets();

// The preset called `name`, or nullopt if there is none.
std::optional<Scene> make_preset(std::string_view name);

}  // namespace psys
