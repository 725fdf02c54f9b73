// Scene files: JSON, format version 1 (every key is documented in the README).
// Reading validates everything and throws SceneError naming the source, the
// element and the field; unknown keys are errors.
#pragma once

#include <cstdint>
#include <filesystem>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "psys/scene.hpp"

namespace psys {

inline constexpr int kSceneFormatVersion = 1;

// "<source>: <where>: <what>", e.g. "box.json: springs[3].j: particle 12 does not exist".
class SceneError : public std::runtime_error {
 public:
  SceneError(std::string source, std::string where, std::string what);
  const std::string& source() const { return source_; }
  const std::string& where() const { return where_; }
  const std::string& what_failed() const { return what_; }

 private:
  std::string source_, where_, what_;
};

// One scene-wide parameter (PSYS_PARAMETERS in scene.hpp), addressable by name
// (scene files and --set).
struct ParameterInfo {
  std::string_view name;
  std::string_view unit;
  std::string_view meaning;
  double Parameters::*member;
  // tolerance: a relative tolerance, [1e-15, 1): from double precision's round-off
  // up to, not including, 1 (where an iteration stops before it starts).
  enum class Range { any, positive, non_negative, unit_interval, tolerance, positive_integer } range;
  std::string_view group;         // the force kind's name, or "step", "scene", "collisions", "implicit"
  double slider_min, slider_max;  // the viewer's slider; slider_max 0: not editable there
};
std::span<const ParameterInfo> parameter_table();

// Throws SceneError("<source>", "parameters.<name>", ...) for an unknown name or a
// value out of its range.
void check_parameter(const ParameterInfo& info, double value, const std::string& source, const std::string& where);

// Throws SceneError("<source>", "<array>[<k>].<field>", ...) for the first value no
// reader may accept: a parameter out of its range, an array with no particle,
// a particle index out of range or repeated within an element, a non-finite
// number, a negative stiffness or damping, a bend's rest angle outside (-pi, pi],
// keyframe times that do not increase strictly, a plane with (a, b) = 0, a derived
// value (inverse mass, plane normal) that does not match its inputs. The rules are
// the field declarations' (scene_fields.hpp); scene files and checkpoints are both
// checked with it, so that they refuse the same things with the same messages.
void validate_scene(const Scene& scene, const std::string& source);
// "particle 12 does not exist (the scene has 4 particles)".
std::string no_such_particle(std::int64_t i, std::int64_t particles);
// A number as messages print it: the shortest text that reads back as the same
// double (10.000001, 1e-300, 1e+300), never std::to_string's fixed 6 decimals.
std::string number_text(double v);
// `text` safe to print on a terminal and to hand to Python: valid UTF-8 kept,
// control characters (an escape sequence, a NUL) and bytes that are not UTF-8
// written as \xNN. Messages quote names and paths through it.
std::string printable_text(std::string_view text);
// Whether `text` is well-formed UTF-8 (what JSON text holds).
bool valid_utf8(std::string_view text);

using ParameterOverrides = std::vector<std::pair<std::string, double>>;

// Parses and validates a scene. `overrides` replace parameters before the elements
// are read, so they also change the per-element values left at their defaults.
Scene scene_from_json(std::string_view text, const std::string& source, const ParameterOverrides& overrides = {});
Scene load_scene_file(const std::filesystem::path& path, const ParameterOverrides& overrides = {});
// The memory scene_from_json(text) peaks at, in bytes, at least: the text, the
// JSON tree parsed from it and the scene built from that, estimated by counting
// the document's values and containers in one pass over the text (without
// parsing it), so that a caller can refuse a file before reading it costs that.
// Malformed text gets an estimate too (its parse then fails).
std::uint64_t scene_parse_bytes(std::string_view text);

// Writes a scene that scene_from_json reads back to the same simulation.
// Per-element values equal to the scene-wide default are left out.
std::string scene_to_json(const Scene& scene);
// Atomic: writes a temporary file beside `path`, then renames it; std::runtime_error
// if it cannot, with no temporary file left behind.
void save_scene_file(const Scene& scene, const std::filesystem::path& path);

}  // namespace psys
