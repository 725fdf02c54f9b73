// validate_scene: the values a scene may hold, one rule per declared field
// (scene_fields.hpp), checked the same way for scene files and checkpoints.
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

std::string no_such_particle(std::int64_t i, std::int64_t particles) {
  return "particle " + std::to_string(i) + " does not exist (the scene has " + std::to_string(particles) +
         " particles)";
}

void validate_scene(const Scene& scene, const std::string& source) {
  for (const auto& p : parameter_table())
    check_parameter(p, scene.params.*(p.member), source, "parameters." + std::string(p.name));
  fields::for_each_array([&](const auto& d) { validate_array(scene, d, source); });
  // A particle that starts beyond escape_radius would be a blow-up at the first step.
  const double R = scene.params.escape_radius;
  for (std::size_t k = 0; k < scene.particles.x.size(); ++k)
    if (scene.particles.x[k].squaredNorm() > R * R)
      throw SceneError(source, "particles[" + std::to_string(k) + "].x",
                       "|x| = " + fmt(scene.particles.x[k].norm()) + " is beyond escape_radius " + fmt(R) +
                           " (a particle that far has escaped: move it, or raise parameters.escape_radius)");
}

}  // namespace psys
