// validate_scene: the values a scene may hold, one rule per declared field
// (scene_fields.hpp), checked the same way for scene files and checkpoints.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <limits>
#include <numbers>
#include <sstream>
#include <string>
#include <type_traits>

#include "psys/scene_fields.hpp"
#include "psys/scene_io.hpp"

namespace psys {

namespace {

using fields::Check;
using fields::Kind;

std::string fmt(double v) { return number_text(v); }

bool in_range(double v, Check c) {
  if (!std::isfinite(v)) return c == Check::none;
  switch (c) {
    case Check::positive: return v > 0 && std::isfinite(1 / v);  // a mass: 1/m is used
    case Check::non_negative: return v >= 0;
    case Check::angle: return v > -std::numbers::pi && v <= std::numbers::pi;
    default: return true;
  }
}

std::string range_message(double v, Check c, std::string_view name) {
  if (!std::isfinite(v)) return "not a finite number";
  switch (c) {
    case Check::positive:
      if (v > 0) return std::string(name) + " " + fmt(v) + " is too small: 1/" + std::string(name) + " overflows";
      return "must be > 0, got " + fmt(v);
    case Check::non_negative: return "must be >= 0, got " + fmt(v);
    case Check::angle: return "must be an angle in (-pi, pi], got " + fmt(v);
    default: return "out of range, got " + fmt(v);
  }
}

// Checks one element of one array; `where(suffix)` names the element plus suffix ("springs[3]" + ".j"),
// built only when something fails.
template <class Where>
class ElementCheck {
 public:
  ElementCheck(const std::string& source, Where where, Index particles, std::string_view element)
      : source_(source), where_(where), particles_(particles), element_(element) {}

  [[noreturn]] void fail(const std::string& suffix, const std::string& what) const {
    throw SceneError(source_, where_(suffix), what);
  }

  template <class F, class T>
  void value(const F& f, const T& v) const {
    const auto key = [&f] { return "." + std::string(f.name); };  // built only on failure
    if constexpr (std::is_same_v<T, double>) {
      if (!in_range(v, f.check)) {
        // A value a file may leave out is then derived from the positions: say so, as it may not be the file's.
        const bool derived = f.fallback == fields::Default::computed && !std::isfinite(v);
        fail(key(),
             range_message(v, f.check, f.name) +
                 (derived ? " (left out, it is computed from its particles' positions: they are too far apart)" : ""));
      }
    } else if constexpr (std::is_same_v<T, Vec2>) {
      for (int c = 0; c < 2; ++c)
        if (!std::isfinite(v[c])) fail(key() + "[" + std::to_string(c) + "]", "not a finite number");
    } else if constexpr (std::is_same_v<T, std::uint8_t>) {
      if (f.check == Check::flag && v > 1) fail(key(), "must be 0 or 1 (false or true), got " + std::to_string(v));
    } else if constexpr (std::is_same_v<T, std::array<double, 3>>) {
      static_assert(sizeof(T) > 0);  // planes' (a, b, c)
      for (std::size_t c = 0; c < 3; ++c)
        if (!std::isfinite(v[c])) fail("." + std::string(f.key(c)), "not a finite number");
      if (v[0] == 0.0 && v[1] == 0.0) fail("", "a = b = 0 is not a plane (its normal (a, b) must be non-zero)");
      if (!std::isfinite(std::hypot(v[0], v[1]))) fail("", "(a, b) is too large to normalise");
      // The offset c / |(a, b)| is derived: its overflow is the file's a, b and c.
      if (!std::isfinite(v[2] / std::hypot(v[0], v[1])))
        fail("", "(a, b) = (" + fmt(v[0]) + ", " + fmt(v[1]) + ") is too small for c = " + fmt(v[2]) +
                     ": the offset c / |(a, b)| overflows");
    } else if constexpr (std::is_same_v<T, std::vector<Keyframe>>) {
      if (v.empty()) fail(key(), "empty (a drag spring needs at least one keyframe)");
      for (std::size_t q = 0; q < v.size(); ++q) {
        const auto wk = [&] { return key() + "[" + std::to_string(q) + "]"; };
        if (!std::isfinite(v[q].t)) fail(wk() + ".t", "not a finite number");
        for (int c = 0; c < 2; ++c)
          if (!std::isfinite(v[q].y[c])) fail(wk() + ".y[" + std::to_string(c) + "]", "not a finite number");
        if (q > 0 && !(v[q].t > v[q - 1].t))
          fail(wk() + ".t",
               "keyframe times must increase strictly (" + fmt(v[q].t) + " after " + fmt(v[q - 1].t) + ")");
      }
    } else {
      static_assert(sizeof(T) == 0, "validate_scene: a field type without a rule");
    }
  }

  // Particle indices: in range, and distinct within the element.
  template <class F, class T>
  void indices(const F& f, const T& e) const {
    constexpr std::size_t n = fields::index_count<T>();
    for (std::size_t c = 0; c < n; ++c) {
      const Index i = fields::index_of(e, c);
      if (i < 0 || i >= particles_) fail("." + std::string(f.key(c)), no_such_particle(i, particles_));
      for (std::size_t d = 0; d < c; ++d)
        if (fields::index_of(e, d) == i)
          fail("." + std::string(f.key(c)), "a " + std::string(element_) + " needs " + (n == 2 ? "two" : "three") +
                                                " different particles (" + std::string(f.key(c)) + " and " +
                                                std::string(f.key(d)) + " are both " + std::to_string(i) + ")");
    }
  }

  template <class F, class A>
  void derived(const F& f, const A& array, std::size_t k) const {
    using T = typename F::value_type;
    static_assert(std::is_same_v<T, double> || std::is_same_v<T, Vec2> || std::is_same_v<T, Index>,
                  "validate_scene: a derived field type without a rule");
    const T& v = (array.*f.member)[k];
    if (!f.agrees_with.empty() && !(v == f.derive(array, k)))
      fail("." + std::string(f.name), "does not match " + std::string(f.agrees_with));
    if constexpr (std::is_same_v<T, double>) {
      if (!in_range(v, f.check)) fail("." + std::string(f.name), range_message(v, f.check, f.name));
    } else if constexpr (std::is_same_v<T, Vec2>) {
      if (!v.allFinite()) fail("." + std::string(f.name), "not a finite number");
    }
  }

 private:
  const std::string& source_;
  Where where_;
  Index particles_;
  std::string_view element_;
};

template <class Decl>
void validate_array(const Scene& s, const Decl& d, const std::string& source) {
  const auto& a = s.*(d.member);
  const std::size_t n = (a.*(std::get<0>(d.fields).member)).size();
  const std::string name(d.name);
  if (d.required && n == 0)
    throw SceneError(source, name, "empty (a scene needs at least one " + std::string(d.element) + ")");
  if (n > std::size_t(std::numeric_limits<Index>::max()))
    throw SceneError(source, name, "more " + name + " than an index can hold");
  fields::for_each_field(d, [&](const auto& f) {
    if ((a.*f.member).size() != n)
      throw SceneError(source, name + "." + std::string(f.name),
                       std::to_string((a.*f.member).size()) + " entries for " + std::to_string(n) + " " + name);
  });
  const Index particles = s.particles.size();
  for (std::size_t k = 0; k < n; ++k) {
    const auto where = [&](const std::string& suffix) { return name + "[" + std::to_string(k) + "]" + suffix; };
    const ElementCheck check(source, where, particles, d.element);
    // The given values first: the derived ones are computed from them.
    fields::for_each_field(d, [&](const auto& f) {
      using T = typename std::remove_cvref_t<decltype(f)>::value_type;
      if constexpr (fields::kIndexType<T>) {
        if (f.kind == Kind::particles) check.indices(f, (a.*f.member)[k]);
      } else {
        if (f.kind == Kind::value) check.value(f, (a.*f.member)[k]);
      }
    });
    fields::for_each_field(d, [&](const auto& f) {
      using T = typename std::remove_cvref_t<decltype(f)>::value_type;
      if constexpr (std::is_same_v<T, double> || std::is_same_v<T, Vec2> || std::is_same_v<T, Index>)
        if (f.kind == Kind::derived) check.derived(f, a, k);
    });
  }
}

}  // namespace

std::string number_text(double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

namespace {
// The length of the UTF-8 sequence at text[i] (lead byte, continuation bytes
// 10xxxxxx, no overlong form, no surrogate, at most U+10FFFF), 0 if it is none.
std::size_t utf8_sequence(std::string_view text, std::size_t i) {
  const auto byte = [&](std::size_t k) { return static_cast<unsigned char>(text[k]); };
  const unsigned char c = byte(i);
  if (c < 0x80) return 1;
  const std::size_t len = c >= 0xc2 && c <= 0xdf ? 2 : c >= 0xe0 && c <= 0xef ? 3 : c >= 0xf0 && c <= 0xf4 ? 4 : 0;
  if (len == 0 || i + len > text.size()) return 0;
  for (std::size_t k = 1; k < len; ++k)
    if ((byte(i + k) & 0xc0) != 0x80) return 0;
  const unsigned char c1 = byte(i + 1);
  if ((c == 0xe0 && c1 < 0xa0) || (c == 0xed && c1 >= 0xa0) || (c == 0xf0 && c1 < 0x90) || (c == 0xf4 && c1 >= 0x90))
    return 0;
  return len;
}
}  // namespace

bool valid_utf8(std::string_view text) {
  for (std::size_t i = 0; i < text.size();) {
    const std::size_t len = utf8_sequence(text, i);
    if (len == 0) return false;
    i += len;
  }
  return true;
}

std::string printable_text(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  const auto escape = [&out](unsigned char c) {
    static constexpr char kHex[] = "0123456789abcdef";
    out += "\\x";
    out += kHex[c >> 4];
    out += kHex[c & 15];
  };
  for (std::size_t i = 0; i < text.size();) {
    const auto c = static_cast<unsigned char>(text[i]);
    const std::size_t len = utf8_sequence(text, i);
    // Control characters (C0, DEL and C1: U+0080..U+009F) act on terminals.
    const bool control =
        c < 0x20 || c == 0x7f || (c == 0xc2 && len == 2 && static_cast<unsigned char>(text[i + 1]) < 0xa0);
    if (len == 0 || control) {
      for (std::size_t k = 0; k < std::max<std::size_t>(len, 1); ++k) escape(static_cast<unsigned char>(text[i + k]));
      i += std::max<std::size_t>(len, 1);
      continue;
    }
    out.append(text.substr(i, len));
    i += len;
  }
  return out;
}

std::string no_such_particle(std::int64_t i, std::int64_t particles) {
  return "particle " + std::to_string(i) + " does not exist (the scene has " + std::to_string(particles) +
         " particles)";
}

void validate_scene(const Scene& scene, const std::string& source) {
  // Scene files are JSON text: a name that is not UTF-8 could not be written back.
  if (!valid_utf8(scene.name)) throw SceneError(source, "name", "not valid UTF-8 text");
  for (const auto& p : parameter_table())
    check_parameter(p, scene.params.*(p.member), source, "parameters." + std::string(p.name));
  // Values the kernels compute from several parameters: each valid alone, their
  // product could still overflow (the neighbour list squares its reach).
  const Parameters& p = scene.params;
  const double reach = p.repulsion_radius * (1.0 + p.repulsion_skin);
  if (!std::isfinite(reach * reach))
    throw SceneError(source, "parameters.repulsion_radius",
                     "the neighbour list's reach repulsion_radius (1 + repulsion_skin) = " + fmt(reach) +
                         " m overflows when squared (repulsion_radius " + fmt(p.repulsion_radius) +
                         ", repulsion_skin " + fmt(p.repulsion_skin) + "): at most about 1e150 m");
  fields::for_each_array([&](const auto& d) { validate_array(scene, d, source); });
  // A locked particle never moves; a velocity on one would still enter the damping
  // forces, and a scene file's reader sets it to zero.
  for (std::size_t k = 0; k < scene.particles.v.size(); ++k)
    if (scene.particles.locked[k] && scene.particles.v[k] != Vec2::Zero())
      throw SceneError(source, "particles[" + std::to_string(k) + "].v",
                       "particle " + std::to_string(k) + " is locked: its velocity must be zero, got (" +
                           fmt(scene.particles.v[k].x()) + ", " + fmt(scene.particles.v[k].y()) + ")");
  // A particle that starts beyond escape_radius would be a blow-up at the first step.
  const double R = scene.params.escape_radius;
  for (std::size_t k = 0; k < scene.particles.x.size(); ++k)
    if (scene.particles.x[k].squaredNorm() > R * R)
      throw SceneError(source, "particles[" + std::to_string(k) + "].x",
                       "|x| = " + fmt(scene.particles.x[k].norm()) + " is beyond escape_radius " + fmt(R) +
                           " (a particle that far has escaped: move it, or raise parameters.escape_radius)");
}

}  // namespace psys
