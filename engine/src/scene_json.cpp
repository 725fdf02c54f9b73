// Scene files (format version 1). The reader walks the document with a path
// ("springs[3].j") so that every error names the element and the field.
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <span>
#include <sstream>
#include <type_traits>
#include <vector>

#include "psys/atomic_file.hpp"
#include "psys/integrator.hpp"
#include "psys/scene_fields.hpp"
#include "psys/scene_io.hpp"
#include "psys/toggles.hpp"

namespace psys {

using json = nlohmann::ordered_json;

SceneError::SceneError(std::string source, std::string where, std::string what)
    : std::runtime_error(printable_text(source + ": " + (where.empty() ? "" : where + ": ") + what)),
      source_(std::move(source)),
      where_(std::move(where)),
      what_(std::move(what)) {}

namespace {

using R = ParameterInfo::Range;
#define PSYS_PARAMETER_INFO(name, value, unit, meaning, range, group, slider_min, slider_max) \
  ParameterInfo{#name, unit, meaning, &Parameters::name, ParameterInfo::Range::range, group, slider_min, slider_max},
const ParameterInfo kParameters[] = {PSYS_PARAMETERS(PSYS_PARAMETER_INFO)};
#undef PSYS_PARAMETER_INFO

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

std::string fmt(double v) { return number_text(v); }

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
    keys(obj, where, std::span<const std::string_view>(allowed.begin(), allowed.size()),
         std::span<const std::string_view>(required.begin(), required.size()));
  }
  void keys(const json& obj, const std::string& where, std::span<const std::string_view> allowed,
            std::span<const std::string_view> required) const {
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
        // 1/v is used (1/mass, 1/h...): a denormal would make it infinite.
        if (!std::isfinite(1 / v)) fail(where, fmt(v) + " is too small: its reciprocal overflows");
        break;
      case R::non_negative:
        if (!(v >= 0)) fail(where, "must be >= 0, got " + fmt(v));
        break;
      case R::unit_interval:
        if (!(v >= 0 && v <= 1)) fail(where, "must be in [0, 1], got " + fmt(v));
        break;
      case R::tolerance:
        if (!(v >= 1e-15 && v < 1))
          fail(where, "must be in [1e-15, 1) (below, double precision's round-off; at 1, no iteration), got " + fmt(v));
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
    if (v < 0 || v >= particles) fail(where, no_such_particle(v, particles));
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

// The index of the name `j` holds among `choices` (a toggle's values).
int parse_choice(const Reader& r, const json& j, const std::string& where, std::span<const std::string_view> choices) {
  const std::string s = r.string(j, where);
  std::string list;
  for (std::size_t k = 0; k < choices.size(); ++k) {
    if (choices[k] == s) return int(k);
    list += (list.empty() ? "" : ", ") + std::string(choices[k]);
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

namespace fields = psys::fields;

template <class T>
T read_value(const Reader& r, const json& j, const std::string& where) {
  if constexpr (std::is_same_v<T, double>) {
    return r.number(j, where);
  } else if constexpr (std::is_same_v<T, Vec2>) {
    return r.vec2(j, where);
  } else if constexpr (std::is_same_v<T, std::uint8_t>) {
    return r.boolean(j, where) ? 1 : 0;
  } else if constexpr (std::is_same_v<T, std::vector<Keyframe>>) {
    const json& path = r.array(j, where);
    std::vector<Keyframe> keys;
    keys.reserve(path.size());
    for (std::size_t q = 0; q < path.size(); ++q) {
      const std::string wk = Reader::at(where, q);
      r.keys(path[q], wk, {"t", "y"}, {"t", "y"});
      keys.push_back({r.number(path[q]["t"], wk + ".t"), r.vec2(path[q]["y"], wk + ".y")});
    }
    return keys;
  } else {
    static_assert(sizeof(T) == 0, "scene files: a field type without a reader");
  }
}

template <class T>
T zero() {
  if constexpr (std::is_same_v<T, Vec2>)
    return Vec2::Zero();
  else
    return T{};
}

// Appends the element's value of field f, read from e or defaulted. Only types are
// checked here; ranges by validate_scene, once the scene is whole (except particle
// indices, needed in range to compute the defaults that depend on positions).
template <class A, class F>
void read_field(const Reader& r, const json& e, const std::string& w, const Scene& s, A& a, const F& f) {
  using T = typename F::value_type;
  auto& v = a.*f.member;
  const auto k = Index(v.size());
  if (f.kind == fields::Kind::derived) {
    v.push_back(zero<T>());  // set by f.derive once the element is read
    return;
  }
  if constexpr (fields::kIndexType<T>) {
    T e_indices{};
    for (std::size_t c = 0; c < fields::index_count<T>(); ++c) {
      const std::string key(f.key(c));
      fields::index_ref(e_indices, c) = r.particle(e[key], w + "." + key, s.particles.size());
    }
    v.push_back(e_indices);
  } else if constexpr (std::is_same_v<T, std::array<double, 3>>) {
    T g{};
    for (std::size_t c = 0; c < 3; ++c) g[c] = r.number(e[std::string(f.key(c))], w + "." + std::string(f.key(c)));
    v.push_back(g);
  } else {
    const std::string key(f.name);
    if (e.contains(key)) {
      v.push_back(read_value<T>(r, e[key], w + "." + key));
      return;
    }
    if constexpr (std::is_same_v<T, double>) {
      if (f.fallback == fields::Default::parameter) return v.push_back(s.params.*(f.parameter));
      if (f.fallback == fields::Default::computed) return v.push_back(f.computed(s, k));
    }
    v.push_back(zero<T>());  // Default::zero (a required key was checked by Reader::keys)
  }
}

template <class Decl>
void read_array(const Reader& r, const json& doc, Scene& s, const Decl& d) {
  const std::string name(d.name);
  if (!doc.contains(name)) {
    if (d.required) r.fail(name, "missing (a scene needs at least one " + std::string(d.element) + ")");
    return;
  }
  const json& arr = r.array(doc[name], name);
  if (arr.size() > static_cast<std::size_t>(std::numeric_limits<Index>::max() / 2)) r.fail(name, "too many " + name);
  std::vector<std::string_view> allowed, required;
  fields::for_each_field(d, [&](const auto& f) {
    for (std::size_t c = 0; c < f.key_count(); ++c) {
      allowed.push_back(f.key(c));
      if (f.required_in_files()) required.push_back(f.key(c));
    }
  });
  auto& a = s.*(d.member);
  for (std::size_t k = 0; k < arr.size(); ++k) {
    const std::string w = Reader::at(name, k);
    const json& e = arr[k];
    r.keys(e, w, allowed, required);
    fields::for_each_field(d, [&](const auto& f) { read_field(r, e, w, s, a, f); });
    fields::for_each_field(d, [&](const auto& f) {
      if (f.derive) (a.*f.member)[k] = f.derive(a, k);
    });
  }
}

template <class A, class F>
void write_field(json& e, const Scene& s, const A& a, const F& f, std::size_t k) {
  using T = typename F::value_type;
  if (f.kind == fields::Kind::derived) return;
  const T& v = (a.*f.member)[k];
  if constexpr (fields::kIndexType<T>) {
    for (std::size_t c = 0; c < fields::index_count<T>(); ++c) e[std::string(f.key(c))] = fields::index_of(v, c);
  } else if constexpr (std::is_same_v<T, std::array<double, 3>>) {
    for (std::size_t c = 0; c < 3; ++c) e[std::string(f.key(c))] = v[c];
  } else {
    if constexpr (!std::is_same_v<T, std::vector<Keyframe>>)
      if (f.fallback == fields::Default::zero && v == zero<T>()) return;
    if constexpr (std::is_same_v<T, double>)
      if (f.fallback == fields::Default::parameter && v == s.params.*(f.parameter)) return;
    json& out = e[std::string(f.name)];
    if constexpr (std::is_same_v<T, Vec2>) {
      out = json::array({v.x(), v.y()});
    } else if constexpr (std::is_same_v<T, std::uint8_t>) {
      out = v != 0;
    } else if constexpr (std::is_same_v<T, std::vector<Keyframe>>) {
      out = json::array();
      for (const auto& kf : v) out.push_back({{"t", kf.t}, {"y", json::array({kf.y.x(), kf.y.y()})}});
    } else {
      out = v;
    }
  }
}

template <class Decl>
void write_array(json& doc, const Scene& s, const Decl& d) {
  const auto& a = s.*(d.member);
  const std::size_t n = (a.*(std::get<0>(d.fields).member)).size();
  if (n == 0 && !d.written_when_empty) return;
  json out = json::array();
  for (std::size_t k = 0; k < n; ++k) {
    json e = json::object();
    fields::for_each_field(d, [&](const auto& f) { write_field(e, s, a, f, k); });
    out.push_back(std::move(e));
  }
  doc[std::string(d.name)] = std::move(out);
}

}  // namespace

std::span<const ParameterInfo> parameter_table() { return kParameters; }

void check_parameter(const ParameterInfo& info, double value, const std::string& source, const std::string& where) {
  Reader r(source);
  if (!std::isfinite(value)) r.fail(where, "not a finite number");
  r.check_range(value, where, info.range);
}

namespace {

// Builds the document from the parser's events (nlohmann's SAX interface) and
// refuses a key given twice in any object, naming the element and the key
// (nlohmann would keep the last value silently). Its own builder because both of
// nlohmann's take time quadratic in a container's size on hostile input: the
// callback parser scans the parent array at every object's end, and both look a
// key up linearly in an ordered object before inserting it. Here a value is
// appended in O(1) and a key checked in O(log k).
class TreeBuilder final : public nlohmann::json_sax<json> {
 public:
  TreeBuilder(json& root, const std::string& source) : root_(root), source_(source) {}

  bool null() override { return value(nullptr); }
  bool boolean(bool v) override { return value(v); }
  bool number_integer(number_integer_t v) override { return value(v); }
  bool number_unsigned(number_unsigned_t v) override { return value(v); }
  bool number_float(number_float_t v, const string_t&) override { return value(v); }
  bool string(string_t& v) override { return value(std::move(v)); }
  bool binary(binary_t& v) override { return value(json::binary(std::move(v))); }
  bool start_object(std::size_t) override { return open(json::object(), true); }
  bool start_array(std::size_t) override { return open(json::array(), false); }
  bool end_object() override { return close(); }
  bool end_array() override { return close(); }
  bool key(string_t& k) override {
    Frame& f = frames_.back();
    if (!f.keys.insert(k).second) {
      const std::string where = path();
      throw SceneError(source_, where.empty() ? k : where + "." + k,
                       "duplicate key \"" + k + "\" (each key may be given once)");
    }
    f.key = std::move(k);
    return true;
  }
  bool parse_error(std::size_t, const std::string&, const nlohmann::detail::exception& e) override {
    std::string msg = e.what();
    if (e.id == 406) {  // a number literal beyond double's range, e.g. 1e999
      if (auto p = msg.find("] "); p != std::string::npos) msg = msg.substr(p + 2);
      throw SceneError(source_, value_path(), "malformed JSON: " + msg + " (not a finite number)");
    }
    if (auto p = msg.find("parse error"); p != std::string::npos) msg = msg.substr(p);  // names line and column
    throw SceneError(source_, "", "malformed JSON: " + msg);
  }

 private:
  struct Frame {
    Frame(json* c, bool is_object) : container(c), object(is_object) {}
    json* container;
    bool object;
    std::set<std::string> keys;  // objects: the keys so far
    std::string key;             // objects: the current key
  };
  // Where the next value goes: the root, the end of an array, or the current key.
  json* place() {
    if (frames_.empty()) return &root_;
    Frame& f = frames_.back();
    if (f.object) {
      auto& members =
          static_cast<std::vector<std::pair<const std::string, json>>&>(f.container->get_ref<json::object_t&>());
      return &members.emplace_back(f.key, nullptr).second;  // a copy: path() names the key while its value is read
    }
    return &f.container->get_ref<json::array_t&>().emplace_back();
  }
  bool value(json v) {
    *place() = std::move(v);
    return true;
  }
  bool open(json empty, bool object) {
    json* c = place();
    *c = std::move(empty);
    frames_.emplace_back(c, object);
    return true;
  }
  bool close() {
    frames_.pop_back();
    return true;
  }
  // The path of the innermost object, as the Reader names it ("springs[2]").
  std::string path() const {
    std::string p;
    for (std::size_t i = 0; i + 1 < frames_.size(); ++i) {
      const Frame& f = frames_[i];
      if (f.object)
        p += (p.empty() ? "" : ".") + f.key;
      else
        p.append("[").append(std::to_string(f.container->size() - 1)).append("]");
    }
    return p;
  }

  // The path of the value being parsed ("particles[0].x[1]").
  std::string value_path() const {
    std::string p = path();
    if (frames_.empty()) return p;
    const Frame& f = frames_.back();
    if (f.object) return p.empty() ? f.key : p + "." + f.key;
    return p + "[" + std::to_string(f.container->size()) + "]";
  }

  json& root_;
  const std::string& source_;
  std::vector<Frame> frames_;
};

}  // namespace

namespace {
// glibc malloc's chunk for a request of n bytes (16-byte granules, 8 of header, 32 at least).
constexpr std::uint64_t chunk(std::uint64_t n) { return std::max<std::uint64_t>(32, (n + 8 + 15) / 16 * 16); }
// What a std::vector of n elements that grew by push_back holds: capacity the next power of two.
constexpr std::uint64_t grown(std::uint64_t n, std::uint64_t element) {
  return n == 0 ? 0 : chunk(std::bit_ceil(n) * element);
}
}  // namespace

std::uint64_t scene_parse_bytes(std::string_view text) {
  // The tree is a nlohmann::ordered_json: a value is 16 bytes in its parent's
  // vector; an object holds its members as (std::string key, value) pairs of 48
  // bytes in a vector of its own, an array its values (16 bytes each); a string
  // longer than std::string's 15 inline characters has its own chunk.
  constexpr std::uint64_t kValue = sizeof(json), kMember = sizeof(std::pair<const std::string, json>);
  constexpr std::uint64_t kContainer = chunk(sizeof(std::vector<json>));
  struct Open {
    bool object;
    std::uint64_t items;
  };
  std::vector<Open> open;  // the containers being read
  std::uint64_t tree = 0, copies = 0;
  auto item = [&] {
    if (!open.empty()) ++open.back().items;
  };
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    switch (c) {
      case '{':
      case '[':
        if (open.empty() || !open.back().object) item();  // in an object its key counted it
        tree += kContainer;
        open.push_back({c == '{', 0});
        break;
      case '}':
      case ']':
        if (!open.empty()) {
          tree += grown(open.back().items, open.back().object ? kMember : kValue);
          open.pop_back();
        }
        break;
      case '"': {
        const std::size_t start = ++i;
        while (i < text.size() && text[i] != '"') i += text[i] == '\\' ? 2 : 1;
        const std::uint64_t length = i - start;                            // escapes make it at most this long
        if (length > 15) tree += chunk(length + 1), copies += 2 * length;  // the scene's copy, and the run's
        // A key is counted as its member; a string value as an item of an array
        // (in an object its key counted it).
        const std::size_t next = text.find_first_not_of(" \t\r\n", i + 1);
        const bool key = next != std::string_view::npos && text[next] == ':';
        if (key || open.empty() || !open.back().object) item();
        break;
      }
      default:
        // A number, true, false or null starts an item in an array (in an object
        // its key counted it); the rest of the token is skipped.
        if (!open.empty() && !open.back().object &&
            (c == '-' || (c >= '0' && c <= '9') || c == 't' || c == 'f' || c == 'n')) {
          item();
          while (i + 1 < text.size() && text[i + 1] != ',' && text[i + 1] != ']' && text[i + 1] != '}' &&
                 text[i + 1] != ' ' && text[i + 1] != '\n')
            ++i;
        }
        break;
    }
  }
  // The scene built while the tree is alive holds less than half of it per
  // element (a spring: 32 bytes in the scene, 176 in the tree); see the README's
  // measured ratios.
  return std::uint64_t(text.size()) + tree + tree / 2 + copies;
}

Scene scene_from_json(std::string_view text, const std::string& source, const ParameterOverrides& overrides) {
  // The JSON parser takes a NUL byte for the end of the input: what follows one
  // would go unread.
  if (const std::size_t nul = text.find('\0'); nul != std::string_view::npos)
    throw SceneError(source, "",
                     "byte " + std::to_string(nul) + " is a NUL character: a scene file is JSON text, which has none");
  json doc;
  TreeBuilder builder(doc, source);
  json::sax_parse(text.begin(), text.end(), &builder);
  const Reader r(source);
  std::vector<std::string_view> top = {"format", "version", "name", "integrator", "parameters", "toggles"};
  fields::for_each_array([&](const auto& d) { top.push_back(d.name); });
  const std::string_view version[] = {"version"};
  r.keys(doc, "", top, version);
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
    std::vector<std::string_view> names;
    for (const ToggleInfo& info : toggle_table()) names.push_back(info.name);
    r.keys(t, "toggles", names, {});
    for (const ToggleInfo& info : toggle_table()) {
      const std::string key(info.name), where = "toggles." + key;
      if (t.contains(key))
        info.set(s.toggles,
                 info.on_off() ? int(r.boolean(t[key], where)) : parse_choice(r, t[key], where, info.choices));
    }
  }
  fields::for_each_array([&](const auto& d) {
    read_array(r, doc, s, d);
    // The particles checked before the elements that index them, so that an empty
    // scene is refused as such, as checkpoints refuse it.
    if constexpr (std::is_same_v<typename std::remove_cvref_t<decltype(d)>::array_type, Particles>)
      validate_scene(s, source);
  });
  validate_scene(s, source);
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
  json toggles = json::object();
  for (const ToggleInfo& t : toggle_table()) {
    const int v = t.get(s.toggles);
    toggles[std::string(t.name)] = t.on_off() ? json(v != 0) : json(std::string(t.choice(v)));
  }
  doc["toggles"] = toggles;
  fields::for_each_array([&](const auto& d) { write_array(doc, s, d); });
  return doc.dump(1) + "\n";
}

void save_scene_file(const Scene& scene, const std::filesystem::path& path) {
  write_file_atomically(path, scene_to_json(scene));
}

}  // namespace psys
