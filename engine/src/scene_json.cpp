// Scene files (format version 1). The reader walks the document with a path
// ("springs[3].j") so that every error names the element and the field.
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <initializer_list>
#include <set>
#include <vector>
#include <nlohmann/json.hpp>
#include <sstream>

#include "psys/integrator.hpp"
#include "psys/scene_io.hpp"

namespace psys {

using json = nlohmann::ordered_json;

SceneError::SceneError(std::string source, std::string where, std::string what)
    : std::runtime_error(source + ": " + (where.empty() ? "" : where + ": ") + what),
      source_(std::move(source)),
      where_(std::move(where)),
      what_(std::move(what)) {}

namespace {

using R = ParameterInfo::Range;
#define PSYS_PARAM(name, unit, meaning, range) \
  ParameterInfo { #name, unit, meaning, &Parameters::name, range }
const ParameterInfo kParameters[] = {
    PSYS_PARAM(time_step, "s", "integration step h", R::positive),
    PSYS_PARAM(gravity, "m/s^2", "gravitational acceleration |g|, pointing along -y", R::any),
    PSYS_PARAM(particle_mass, "kg", "default particle mass", R::positive),
    PSYS_PARAM(particle_radius, "m", "default particle radius (collisions)", R::non_negative),
    PSYS_PARAM(viscous_damping, "kg/s", "d of the viscous damping f = -d v", R::non_negative),
    PSYS_PARAM(collision_stiffness, "N/m", "k_col of force-based plane collisions", R::non_negative),
    PSYS_PARAM(spring_stiffness, "N/m", "default spring stiffness k_s", R::non_negative),
    PSYS_PARAM(spring_damping, "kg/s", "default spring damping k_d", R::non_negative),
    PSYS_PARAM(area_stiffness, "N/m^3", "default triangle area stiffness k_A", R::non_negative),
    PSYS_PARAM(center_strength, "N/m", "C of the center force f = -C x", R::non_negative),
    PSYS_PARAM(restitution, "1", "e of impulse-based collisions", R::unit_interval),
    PSYS_PARAM(repulsion_strength, "N", "C of the radius-limited repulsion", R::non_negative),
    PSYS_PARAM(repulsion_radius, "m", "cut-off radius R of the repulsion", R::positive),
    PSYS_PARAM(drag_stiffness, "N/m", "default drag spring stiffness", R::non_negative),
    PSYS_PARAM(drag_damping, "kg/s", "default drag spring damping", R::non_negative),
    PSYS_PARAM(escape_radius, "m", "a particle farther than this from the origin has escaped (blow-up)", R::positive),
    PSYS_PARAM(cg_tolerance, "1", "implicit step: CG stops when |r| <= cg_tolerance |b|", R::positive),
    PSYS_PARAM(cg_max_iterations, "1", "implicit step: CG iteration cap", R::positive_integer),
};
#undef PSYS_PARAM

const ParameterInfo* find_parameter(std::string_view name) {
  for (const auto& p : kParameters)
    if (p.name == name) return &p;
  return nullptr;
}

std::string type_name(const json& j) {
  if (j.is_number()) return "a number";
  if (j.is_boolean()) return "a boolean";
  if (j.is_string()) return "a string";
  if (j.is_array()) return "an array";
  if (j.is_object()) return "an object";
  return "null";
}

std::string fmt(double v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

// Reads one document, failing with the source and the path of the offending value.
class Reader {
 public:
  explicit Reader(std::string source) : source_(std::move(source)) {}

  [[noreturn]] void fail(const std::string& where, const std::string& what) const {
    throw SceneError(source_, where, what);
  }
  const std::string& source() const { return source_; }

  void keys(const json& obj, const std::string& where, std::initializer_list<std::string_view> allowed,
            std::initializer_list<std::string_view> required = {}) const {
    if (!obj.is_object()) fail(where, "expected an object, found " + type_name(obj));
    for (const auto& [key, value] : obj.items()) {
      bool known = false;
      for (auto a : allowed) known = known || a == key;
      if (!known) {
        std::string list;
        for (auto a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
        fail(join(where, key), "unknown key (allowed: " + list + ")");
      }
    }
    for (auto r : required)
      if (!obj.contains(r)) fail(join(where, std::string(r)), "missing (required)");
  }

  double number(const json& j, const std::string& where) const {
    if (!j.is_number()) fail(where, "expected a number, found " + type_name(j));
    const double v = j.get<double>();
    if (!std::isfinite(v)) fail(where, "not a finite number");
    return v;
  }

  double number_in(const json& j, const std::string& where, R range) const {
    const double v = number(j, where);
    check_range(v, where, range);
    return v;
  }

  void check_range(double v, const std::string& where, R range) const {
    switch (range) {
      case R::any: break;
      case R::positive:
        if (!(v > 0)) fail(where, "must be > 0, got " + fmt(v));
        break;
      case R::non_negative:
        if (!(v >= 0)) fail(where, "must be >= 0, got " + fmt(v));
        break;
      case R::unit_interval:
        if (!(v >= 0 && v <= 1)) fail(where, "must be in [0, 1], got " + fmt(v));
        break;
      case R::positive_integer:
        if (!(v >= 1 && v <= 1e9 && v == std::floor(v)))
          fail(where, "must be a whole number in [1, 10^9], got " + fmt(v));
        break;
    }
  }

  Index particle(const json& j, const std::string& where, Index particles) const {
    if (!j.is_number_integer()) fail(where, "expected a particle index (an integer), found " + type_name(j));
    const auto v = j.get<std::int64_t>();
    if (v < 0 || v >= particles)
      fail(where, "particle " + std::to_string(v) + " does not exist (the scene has " + std::to_string(particles) +
                      " particles)");
    return static_cast<Index>(v);
  }

  bool boolean(const json& j, const std::string& where) const {
    if (!j.is_boolean()) fail(where, "expected true or false, found " + type_name(j));
    return j.get<bool>();
  }

  std::string string(const json& j, const std::string& where) const {
    if (!j.is_string()) fail(where, "expected a string, found " + type_name(j));
    return j.get<std::string>();
  }

  Vec2 vec2(const json& j, const std::string& where) const {
    if (!j.is_array() || j.size() != 2) fail(where, "expected [x, y], found " + type_name(j));
    return {number(j[0], where + "[0]"), number(j[1], where + "[1]")};
  }

  const json& array(const json& j, const std::string& where) const {
    if (!j.is_array()) fail(where, "expected an array, found " + type_name(j));
    return j;
  }

  static std::string join(const std::string& where, const std::string& key) {
    return where.empty() ? key : where + "." + key;
  }
  static std::string at(const std::string& where, std::size_t i) { return where + "[" + std::to_string(i) + "]"; }

 private:
  std::string source_;
};

template <class E, class Values = std::initializer_list<E>>
E parse_enum(const Reader& r, const json& j, const std::string& where, const Values& values) {
  const std::string s = r.string(j, where);
  std::string list;
  for (E e : values) {
    if (to_string(e) == s) return e;
    list += (list.empty() ? "" : ", ") + std::string(to_string(e));
  }
  r.fail(where, "unknown value \"" + s + "\" (expected one of: " + list + ")");
}

void read_parameters(const Reader& r, const json& doc, Parameters& p, const ParameterOverrides& overrides) {
  if (doc.contains("parameters")) {
    const json& j = doc["parameters"];
    if (!j.is_object()) r.fail("parameters", "expected an object, found " + type_name(j));
    for (const auto& [key, value] : j.items()) {
      const ParameterInfo* info = find_parameter(key);
      if (!info) r.fail("parameters." + key, "unknown parameter (see `psys run --help-parameters`)");
      p.*(info->member) = r.number_in(value, "parameters." + key, info->range);
    }
  }
  for (const auto& [name, value] : overrides) {
    const ParameterInfo* info = find_parameter(name);
    if (!info) throw SceneError("--set", name, "unknown parameter (see `psys run --help-parameters`)");
    check_parameter(*info, value, "--set", name);
    p.*(info->member) = value;
  }
}

void read_particles(const Reader& r, const json& doc, Scene& s) {
  if (!doc.contains("particles")) r.fail("particles", "missing (a scene needs at least one particle)");
  const json& arr = r.array(doc["particles"], "particles");
  if (arr.empty()) r.fail("particles", "empty (a scene needs at least one particle)");
  if (arr.size() > static_cast<std::size_t>(std::numeric_limits<Index>::max() / 2))
    r.fail("particles", "too many particles");
  for (std::size_t i = 0; i < arr.size(); ++i) {
    const std::string w = Reader::at("particles", i);
    const json& e = arr[i];
    r.keys(e, w, {"x", "v", "mass", "radius", "locked"}, {"x"});
    const Vec2 x = r.vec2(e["x"], w + ".x");
    const Vec2 v = e.contains("v") ? r.vec2(e["v"], w + ".v") : Vec2::Zero();
    const double m = e.contains("mass") ? r.number_in(e["mass"], w + ".mass", R::positive) : s.params.particle_mass;
    const double rad =
        e.contains("radius") ? r.number_in(e["radius"], w + ".radius", R::non_negative) : s.params.particle_radius;
    const bool locked = e.contains("locked") && r.boolean(e["locked"], w + ".locked");
    s.particles.add(x, v, m, rad, locked);
  }
}

void read_springs(const Reader& r, const json& doc, Scene& s) {
  if (!doc.contains("springs")) return;
  const json& arr = r.array(doc["springs"], "springs");
  const Index n = s.particles.size();
  for (std::size_t k = 0; k < arr.size(); ++k) {
    const std::string w = Reader::at("springs", k);
    const json& e = arr[k];
    r.keys(e, w, {"i", "j", "rest", "stiffness", "damping"}, {"i", "j"});
    const Index i = r.particle(e["i"], w + ".i", n), j = r.particle(e["j"], w + ".j", n);
    if (i == j) r.fail(w + ".j", "a spring needs two different particles (both are " + std::to_string(i) + ")");
    s.add_spring(i, j);
    if (e.contains("rest")) s.springs.rest.back() = r.number_in(e["rest"], w + ".rest", R::non_negative);
    if (e.contains("stiffness"))
      s.springs.stiffness.back() = r.number_in(e["stiffness"], w + ".stiffness", R::non_negative);
    if (e.contains("damping")) s.springs.damping.back() = r.number_in(e["damping"], w + ".damping", R::non_negative);
  }
}

void read_triangles(const Reader& r, const json& doc, Scene& s) {
  if (!doc.contains("triangles")) return;
  const json& arr = r.array(doc["triangles"], "triangles");
  const Index n = s.particles.size();
  for (std::size_t k = 0; k < arr.size(); ++k) {
    const std::string w = Reader::at("triangles", k);
    const json& e = arr[k];
    r.keys(e, w, {"i", "j", "k", "rest_area", "stiffness"}, {"i", "j", "k"});
    const Index a = r.particle(e["i"], w + ".i", n), b = r.particle(e["j"], w + ".j", n),
                c = r.particle(e["k"], w + ".k", n);
    if (a == b || b == c || a == c) r.fail(w, "a triangle needs three different particles");
    s.add_triangle(a, b, c);
    if (e.contains("rest_area")) s.triangles.rest_area.back() = r.number(e["rest_area"], w + ".rest_area");
    if (e.contains("stiffness"))
      s.triangles.stiffness.back() = r.number_in(e["stiffness"], w + ".stiffness", R::non_negative);
  }
}

void read_planes(const Reader& r, const json& doc, Scene& s) {
  if (!doc.contains("planes")) return;
  const json& arr = r.array(doc["planes"], "planes");
  for (std::size_t k = 0; k < arr.size(); ++k) {
    const std::string w = Reader::at("planes", k);
    const json& e = arr[k];
    r.keys(e, w, {"a", "b", "c"}, {"a", "b", "c"});
    const double a = r.number(e["a"], w + ".a"), b = r.number(e["b"], w + ".b"), c = r.number(e["c"], w + ".c");
    if (a == 0.0 && b == 0.0) r.fail(w, "a = b = 0 is not a plane (its normal (a, b) must be non-zero)");
    if (!std::isfinite(std::hypot(a, b))) r.fail(w, "(a, b) is too large to normalise");
    s.planes.add(a, b, c);
  }
}

void read_drags(const Reader& r, const json& doc, Scene& s) {
  if (!doc.contains("drag_springs")) return;
  const json& arr = r.array(doc["drag_springs"], "drag_springs");
  const Index n = s.particles.size();
  for (std::size_t k = 0; k < arr.size(); ++k) {
    const std::string w = Reader::at("drag_springs", k);
    const json& e = arr[k];
    r.keys(e, w, {"particle", "stiffness", "damping", "path"}, {"particle", "path"});
    auto& d = s.drags;
    d.particle.push_back(r.particle(e["particle"], w + ".particle", n));
    d.stiffness.push_back(e.contains("stiffness") ? r.number_in(e["stiffness"], w + ".stiffness", R::non_negative)
                                                  : s.params.drag_stiffness);
    d.damping.push_back(e.contains("damping") ? r.number_in(e["damping"], w + ".damping", R::non_negative)
                                              : s.params.drag_damping);
    const json& path = r.array(e["path"], w + ".path");
    if (path.empty()) r.fail(w + ".path", "empty (a drag spring needs at least one keyframe)");
    std::vector<Keyframe> keys;
    for (std::size_t q = 0; q < path.size(); ++q) {
      const std::string wk = Reader::at(w + ".path", q);
      r.keys(path[q], wk, {"t", "y"}, {"t", "y"});
      Keyframe kf{r.number(path[q]["t"], wk + ".t"), r.vec2(path[q]["y"], wk + ".y")};
      if (!keys.empty() && !(kf.t > keys.back().t))
        r.fail(wk + ".t", "keyframe times must increase strictly (" + fmt(kf.t) + " after " + fmt(keys.back().t) + ")");
      keys.push_back(kf);
    }
    d.path.push_back(std::move(keys));
  }
}

json vec(const Vec2& v) { return json::array({v.x(), v.y()}); }

}  // namespace

std::span<const ParameterInfo> parameter_table() { return kParameters; }

void check_parameter(const ParameterInfo& info, double value, const std::string& source, const std::string& where) {
  Reader r(source);
  if (!std::isfinite(value)) r.fail(where, "not a finite number");
  r.check_range(value, where, info.range);
}

namespace {

// Refuses a key given twice in any object of the document, while it is parsed
// (nlohmann keeps the last value silently). Tracks the path of the object being
// read ("particles[3]") so that the error names the element and the key.
class DuplicateKeyCheck {
 public:
  explicit DuplicateKeyCheck(const std::string& source) : source_(source) {}

  bool operator()(int /*depth*/, json::parse_event_t event, json& parsed) {
    using E = json::parse_event_t;
    switch (event) {
      case E::object_start: frames_.emplace_back(true); break;
      case E::array_start: frames_.emplace_back(false); break;
      case E::key: {
        Frame& f = frames_.back();
        std::string key = parsed.get<std::string>();
        if (!f.keys.insert(key).second) {
          const std::string where = path();
          throw SceneError(source_, where.empty() ? key : where + "." + key,
                           "duplicate key \"" + key + "\" (each key may be given once)");
        }
        f.key = std::move(key);
        break;
      }
      case E::object_end:
      case E::array_end:
        frames_.pop_back();
        next_element();
        break;
      case E::value: next_element(); break;
    }
    return true;
  }

 private:
  struct Frame {
    explicit Frame(bool is_object) : object(is_object) {}
    bool object = false;
    std::set<std::string> keys;  // objects: the keys so far
    std::string key;             // objects: the current key
    std::size_t index = 0;       // arrays: the current element
  };
  void next_element() {
    if (!frames_.empty() && !frames_.back().object) ++frames_.back().index;
  }
  // The path of the innermost frame, as the Reader names it ("springs[2]").
  std::string path() const {
    std::string p;
    for (std::size_t i = 0; i + 1 < frames_.size(); ++i) {
      const Frame& f = frames_[i];
      if (f.object)
        p += (p.empty() ? "" : ".") + f.key;
      else
        p += "[" + std::to_string(f.index) + "]";
    }
    return p;
  }

  const std::string& source_;
  std::vector<Frame> frames_;
};

}  // namespace

Scene scene_from_json(std::string_view text, const std::string& source, const ParameterOverrides& overrides) {
  json doc;
  try {
    doc = json::parse(text.begin(), text.end(), DuplicateKeyCheck(source));
  } catch (const json::parse_error& e) {
    // nlohmann's message names the line and column.
    std::string msg = e.what();
    if (auto p = msg.find("parse error"); p != std::string::npos) msg = msg.substr(p);
    throw SceneError(source, "", "malformed JSON: " + msg);
  } catch (const json::out_of_range& e) {  // a number literal beyond double's range, e.g. 1e999
    std::string msg = e.what();
    if (auto p = msg.find("] "); p != std::string::npos) msg = msg.substr(p + 2);
    throw SceneError(source, "", "malformed JSON: " + msg + " (not a finite number)");
  }
  const Reader r(source);
  r.keys(doc, "",
         {"format", "version", "name", "integrator", "parameters", "toggles", "particles", "springs", "triangles",
          "planes", "drag_springs"},
         {"version"});
  if (doc.contains("format") && r.string(doc["format"], "format") != "psys-scene")
    r.fail("format", "expected \"psys-scene\"");
  if (!doc["version"].is_number_integer() || doc["version"].get<std::int64_t>() != kSceneFormatVersion)
    r.fail("version", "unsupported scene format version " + doc["version"].dump() + " (this psys reads version " +
                          std::to_string(kSceneFormatVersion) + ")");

  Scene s;
  s.name = doc.contains("name") ? r.string(doc["name"], "name") : "scene";
  if (doc.contains("integrator"))
    s.recommended_integrator = parse_enum<IntegratorKind>(r, doc["integrator"], "integrator", kAllIntegrators);
  read_parameters(r, doc, s.params, overrides);
  if (doc.contains("toggles")) {
    const json& t = doc["toggles"];
    r.keys(t, "toggles", {"external", "collisions", "area", "repulsion"});
    if (t.contains("external"))
      s.toggles.external = parse_enum<ExternalForce>(
          r, t["external"], "toggles.external", {ExternalForce::none, ExternalForce::center, ExternalForce::gravity});
    if (t.contains("collisions"))
      s.toggles.collisions =
          parse_enum<CollisionMode>(r, t["collisions"], "toggles.collisions",
                                    {CollisionMode::none, CollisionMode::force, CollisionMode::impulse});
    if (t.contains("area")) s.toggles.area = r.boolean(t["area"], "toggles.area");
    if (t.contains("repulsion")) s.toggles.repulsion = r.boolean(t["repulsion"], "toggles.repulsion");
  }
  read_particles(r, doc, s);
  read_springs(r, doc, s);
  read_triangles(r, doc, s);
  read_planes(r, doc, s);
  read_drags(r, doc, s);
  return s;
}

Scene load_scene_file(const std::filesystem::path& path, const ParameterOverrides& overrides) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw SceneError(path.string(), "", "is a directory, not a scene file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw SceneError(path.string(), "", "cannot open the file");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw SceneError(path.string(), "", "cannot read the file");
  return scene_from_json(text.str(), path.string(), overrides);
}

std::string scene_to_json(const Scene& s) {
  json doc;
  doc["format"] = "psys-scene";
  doc["version"] = kSceneFormatVersion;
  doc["name"] = s.name;
  if (s.recommended_integrator) doc["integrator"] = to_string(*s.recommended_integrator);
  json params = json::object();
  for (const auto& p : kParameters) params[std::string(p.name)] = s.params.*(p.member);
  doc["parameters"] = params;
  doc["toggles"] = {{"external", to_string(s.toggles.external)},
                    {"collisions", to_string(s.toggles.collisions)},
                    {"area", s.toggles.area},
                    {"repulsion", s.toggles.repulsion}};
  json particles = json::array();
  const auto& P = s.particles;
  for (Index i = 0; i < P.size(); ++i) {
    json e = {{"x", vec(P.x[i])}};
    if (!P.v[i].isZero(0.0)) e["v"] = vec(P.v[i]);
    if (P.mass[i] != s.params.particle_mass) e["mass"] = P.mass[i];
    if (P.radius[i] != s.params.particle_radius) e["radius"] = P.radius[i];
    if (P.locked[i]) e["locked"] = true;
    particles.push_back(std::move(e));
  }
  doc["particles"] = std::move(particles);
  json springs = json::array();
  for (Index k = 0; k < s.springs.size(); ++k) {
    json e = {{"i", s.springs.ij[k][0]}, {"j", s.springs.ij[k][1]}, {"rest", s.springs.rest[k]}};
    if (s.springs.stiffness[k] != s.params.spring_stiffness) e["stiffness"] = s.springs.stiffness[k];
    if (s.springs.damping[k] != s.params.spring_damping) e["damping"] = s.springs.damping[k];
    springs.push_back(std::move(e));
  }
  doc["springs"] = std::move(springs);
  json triangles = json::array();
  for (Index k = 0; k < s.triangles.size(); ++k) {
    const auto& t = s.triangles.ijk[k];
    json e = {{"i", t[0]}, {"j", t[1]}, {"k", t[2]}, {"rest_area", s.triangles.rest_area[k]}};
    if (s.triangles.stiffness[k] != s.params.area_stiffness) e["stiffness"] = s.triangles.stiffness[k];
    triangles.push_back(std::move(e));
  }
  doc["triangles"] = std::move(triangles);
  json planes = json::array();
  for (const auto& g : s.planes.given) planes.push_back({{"a", g[0]}, {"b", g[1]}, {"c", g[2]}});
  doc["planes"] = std::move(planes);
  json drags = json::array();
  for (Index k = 0; k < s.drags.size(); ++k) {
    json e = {{"particle", s.drags.particle[k]}};
    if (s.drags.stiffness[k] != s.params.drag_stiffness) e["stiffness"] = s.drags.stiffness[k];
    if (s.drags.damping[k] != s.params.drag_damping) e["damping"] = s.drags.damping[k];
    json path = json::array();
    for (const auto& kf : s.drags.path[k]) path.push_back({{"t", kf.t}, {"y", vec(kf.y)}});
    e["path"] = std::move(path);
    drags.push_back(std::move(e));
  }
  doc["drag_springs"] = std::move(drags);
  return doc.dump(1) + "\n";
}

void save_scene_file(const Scene& scene, const std::filesystem::path& path) {
  const std::string text = scene_to_json(scene);
  std::filesystem::path tmp = path;
  tmp += ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw std::runtime_error(path.string() + ": cannot write (" + tmp.string() + ")");
    out << text;
    out.flush();
    if (!out) {
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      throw std::runtime_error(path.string() + ": write failed");
    }
  }
  std::error_code renamed;
  std::filesystem::rename(tmp, path, renamed);
  if (renamed) {  // e.g. path became a directory meanwhile: no temporary file is left behind
    std::error_code ec;
    std::filesystem::remove(tmp, ec);
    throw std::runtime_error(path.string() + ": cannot write: " + renamed.message());
  }
}

}  // namespace psys
