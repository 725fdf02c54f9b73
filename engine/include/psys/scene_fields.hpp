// The fields of the scene's element arrays (particles, springs, triangles, bends,
// planes, drag springs), declared once: how scene files spell each field, what a
// file that leaves it out means, which values are valid and which fields are
// particle indices.
//
// Everything that has to know every field iterates these tables instead of
// listing them: permute_particles (what moves with a particle, what is
// renumbered), the scene file reader and writer, checkpoints, validate_scene
// (used by both readers, so that they refuse the same things with the same
// messages), the tests' scene comparison. A field added to a struct without a
// declaration here fails the static_asserts at the end of this file.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <numbers>
#include <string_view>
#include <tuple>
#include <type_traits>
#include <vector>

#include "psys/scene.hpp"

namespace psys::fields {

enum class Kind {
  particles,  // particle indices (Index or std::array<Index, N>): required in files, one key per index,
              // in range and distinct within an element; renumbered when particles are reordered
  value,      // a per-element value given in files (or defaulted, below)
  derived,    // not in files: computed from the element's other fields by `derive`; checkpoints keep it
              // (so that a resumed run is bit-identical) and validate_scene checks it still agrees
};

// What a file that leaves a value out means.
enum class Default {
  required,   // it may not
  zero,       // zero / false; the writer leaves zero out
  parameter,  // the scene-wide Parameters member `parameter`; the writer leaves that value out
  computed,   // `computed(scene, k)` from the element's particles (rest lengths, areas, angles); always
              // written, so that a file does not change meaning when its positions are edited
};

// The values a field may take (every number must also be finite).
enum class Check {
  finite,
  positive,      // > 0
  non_negative,  // >= 0
  angle,         // in (-pi, pi], as bend_angle returns
  flag,          // 0 or 1: a bool stored as a byte
  plane,         // (a, b, c): (a, b) non-zero, and small enough to normalise
  path,          // keyframes: at least one, times strictly increasing
  none,          // anything (ids: the user's)
};

template <class Array, class T>
struct Field {
  using array_type = Array;
  using value_type = T;
  std::string_view name;  // in errors ("springs[3].stiffness"), and the file key of one-key fields
  std::vector<T> Array::*member;
  Kind kind = Kind::value;
  Default fallback = Default::required;
  Check check = Check::finite;
  std::array<std::string_view, 3> keys = {};  // file keys of the components: indices ("i", "j"), plane (a, b, c)
  double Parameters::*parameter = nullptr;    // Default::parameter
  double (*computed)(const Scene&, Index k) = nullptr;  // Default::computed
  // After an element is read from a file its value is derive(array, k): a derived field's whole value, or a
  // correction of the given one (a locked particle's velocity is zero).
  T (*derive)(const Array&, std::size_t k) = nullptr;
  std::string_view agrees_with = {};  // derived fields: validate_scene checks value == derive (names the inputs)

  // The keys this field takes in files (none for a derived field).
  constexpr std::size_t key_count() const {
    if (kind == Kind::derived) return 0;
    std::size_t n = 0;
    while (n < keys.size() && !keys[n].empty()) ++n;
    return n == 0 ? 1 : n;
  }
  constexpr std::string_view key(std::size_t c) const { return keys[0].empty() ? name : keys[c]; }
  constexpr bool required_in_files() const { return kind == Kind::particles || fallback == Default::required; }
};

// One element array of the scene: its name in files, checkpoints and errors, and its fields in the order
// checkpoints store them.
template <class Array, class Fields>
struct ArrayFields {
  using array_type = Array;
  std::string_view name;     // "springs": the file's key, the checkpoint's section, errors' prefix
  std::string_view element;  // "spring", in messages
  Array Scene::*member;
  bool required;            // particles: a scene needs at least one
  bool written_when_empty;  // "bends": [] is left out: a scene without bends writes no such key
  Fields fields;
};

// Field constructors, named for what a file does with the field.
template <class A, class T>
constexpr Field<A, T> indices(std::string_view name, std::vector<T> A::*m, std::array<std::string_view, 3> keys) {
  return {.name = name, .member = m, .kind = Kind::particles, .check = Check::none, .keys = keys};
}
template <class A, class T>
constexpr Field<A, T> required(std::string_view name, std::vector<T> A::*m, Check c = Check::finite,
                               std::array<std::string_view, 3> keys = {}) {
  return {.name = name, .member = m, .check = c, .keys = keys};
}
template <class A, class T>
constexpr Field<A, T> zero_by_default(std::string_view name, std::vector<T> A::*m, Check c,
                                      T (*derive)(const A&, std::size_t) = nullptr) {
  return {.name = name, .member = m, .fallback = Default::zero, .check = c, .derive = derive};
}
template <class A>
constexpr Field<A, double> from_parameter(std::string_view name, std::vector<double> A::*m, Check c,
                                          double Parameters::*p) {
  return {.name = name, .member = m, .fallback = Default::parameter, .check = c, .parameter = p};
}
template <class A>
constexpr Field<A, double> from_particles(std::string_view name, std::vector<double> A::*m, Check c,
                                          double (*computed)(const Scene&, Index)) {
  return {.name = name, .member = m, .fallback = Default::computed, .check = c, .computed = computed};
}
template <class A, class T>
constexpr Field<A, T> derived(std::string_view name, std::vector<T> A::*m, T (*derive)(const A&, std::size_t),
                              std::string_view agrees_with, Check c = Check::finite) {
  return {.name = name, .member = m, .kind = Kind::derived, .check = c, .derive = derive, .agrees_with = agrees_with};
}

// The derivations, shared with Particles::add, Planes::add and Scene::add_* so that a scene read from a file
// holds the same bits as one built in code.
inline double inv_mass_of(const Particles& p, std::size_t k) { return p.locked[k] ? 0.0 : 1.0 / p.mass[k]; }
inline Vec2 still_if_locked(const Particles& p, std::size_t k) { return p.locked[k] ? Vec2::Zero() : p.v[k]; }
inline Index id_is_index(const Particles&, std::size_t k) { return Index(k); }
inline Vec2 unit_normal_of(const Planes& p, std::size_t k) {
  const auto& g = p.given[k];
  const double len = std::hypot(g[0], g[1]);
  return {g[0] / len, g[1] / len};
}
inline double offset_of(const Planes& p, std::size_t k) {
  const auto& g = p.given[k];
  return g[2] / std::hypot(g[0], g[1]);
}
inline double rest_length_of(const Scene& s, Index k) {
  const auto [i, j] = s.springs.ij[std::size_t(k)];
  return (s.particles.x[std::size_t(i)] - s.particles.x[std::size_t(j)]).norm();
}
inline double rest_area_of(const Scene& s, Index k) {
  const auto [i, j, l] = s.triangles.ijk[std::size_t(k)];
  const auto& x = s.particles.x;
  return signed_area(x[std::size_t(i)], x[std::size_t(j)], x[std::size_t(l)]);
}
inline double rest_angle_of(const Scene& s, Index k) {
  const auto [i, j, l] = s.bends.ijk[std::size_t(k)];
  const auto& x = s.particles.x;
  return bend_angle(x[std::size_t(i)], x[std::size_t(j)], x[std::size_t(l)]);
}

// The declarations. The order of an array's fields is the order of its checkpoint section and of the keys
// in files.
inline constexpr std::tuple kParticleFields{
    required("x", &Particles::x),
    zero_by_default("v", &Particles::v, Check::finite, &still_if_locked),
    from_parameter("mass", &Particles::mass, Check::positive, &Parameters::particle_mass),
    derived("inv_mass", &Particles::inv_mass, &inv_mass_of, "the mass and the lock"),
    from_parameter("radius", &Particles::radius, Check::non_negative, &Parameters::particle_radius),
    zero_by_default("locked", &Particles::locked, Check::flag),
    // Not in files: a file's particles are numbered by their position; ids only differ after a reorder.
    derived("id", &Particles::id, &id_is_index, "", Check::none),
};
inline constexpr std::tuple kSpringFields{
    indices("ij", &Springs::ij, {"i", "j"}),
    from_particles("rest", &Springs::rest, Check::non_negative, &rest_length_of),
    from_parameter("stiffness", &Springs::stiffness, Check::non_negative, &Parameters::spring_stiffness),
    from_parameter("damping", &Springs::damping, Check::non_negative, &Parameters::spring_damping),
};
inline constexpr std::tuple kTriangleFields{
    indices("ijk", &Triangles::ijk, {"i", "j", "k"}),
    from_particles("rest_area", &Triangles::rest_area, Check::finite, &rest_area_of),
    from_parameter("stiffness", &Triangles::stiffness, Check::non_negative, &Parameters::area_stiffness),
};
inline constexpr std::tuple kBendFields{
    indices("ijk", &Bends::ijk, {"i", "j", "k"}),
    from_particles("rest_angle", &Bends::rest_angle, Check::angle, &rest_angle_of),
    from_parameter("stiffness", &Bends::stiffness, Check::non_negative, &Parameters::bending_stiffness),
    from_parameter("damping", &Bends::damping, Check::non_negative, &Parameters::bending_damping),
};
inline constexpr std::tuple kPlaneFields{
    derived("normal", &Planes::normal, &unit_normal_of, "a, b"),
    derived("offset", &Planes::offset, &offset_of, "a, b, c"),
    required("given", &Planes::given, Check::plane, {"a", "b", "c"}),
};
inline constexpr std::tuple kDragSpringFields{
    indices("particle", &DragSprings::particle, {}),
    from_parameter("stiffness", &DragSprings::stiffness, Check::non_negative, &Parameters::drag_stiffness),
    from_parameter("damping", &DragSprings::damping, Check::non_negative, &Parameters::drag_damping),
    required("path", &DragSprings::path, Check::path),
};

template <class A, class F>
constexpr ArrayFields<A, F> element_array(std::string_view name, std::string_view element, A Scene::*m, const F& fields,
                                          bool required = false, bool written_when_empty = true) {
  return {name, element, m, required, written_when_empty, fields};
}
// In the order of Scene's members, of checkpoints' sections and of files' keys.
inline constexpr std::tuple kArrays{
    element_array("particles", "particle", &Scene::particles, kParticleFields, true),
    element_array("springs", "spring", &Scene::springs, kSpringFields),
    element_array("triangles", "triangle", &Scene::triangles, kTriangleFields),
    element_array("bends", "bend", &Scene::bends, kBendFields, false, false),
    element_array("planes", "plane", &Scene::planes, kPlaneFields),
    element_array("drag_springs", "drag spring", &Scene::drags, kDragSpringFields),
};

// The particles' declaration: what moves with a particle when they are reordered.
inline constexpr const auto& kParticleArray = std::get<0>(kArrays);

// f(array declaration) for each element array, in order.
template <class F>
constexpr void for_each_array(F&& f) {
  std::apply([&](const auto&... a) { (f(a), ...); }, kArrays);
}
// f(field declaration) for each field of an array, in order.
template <class A, class F>
constexpr void for_each_field(const A& array, F&& f) {
  std::apply([&](const auto&... field) { (f(field), ...); }, array.fields);
}

// The types an index field may have: one particle, or a tuple of them.
template <class T>
inline constexpr bool kIndexType =
    std::is_same_v<T, Index> || std::is_same_v<T, std::array<Index, 2>> || std::is_same_v<T, std::array<Index, 3>>;

// The number of particle indices in one element of an index field.
template <class T>
constexpr std::size_t index_count() {
  if constexpr (std::is_same_v<T, Index>)
    return 1;
  else
    return std::tuple_size_v<T>;
}
template <class T>
constexpr Index& index_ref(T& e, std::size_t c) {
  if constexpr (std::is_same_v<T, Index>)
    return e;
  else
    return e[c];
}
template <class T>
constexpr Index index_of(const T& e, std::size_t c) {
  if constexpr (std::is_same_v<T, Index>)
    return e;
  else
    return e[c];
}

// Appends an element to d's array: its particles are `corners` (the index field),
// every other field what a file that leaves it out means (the scene-wide parameter,
// zero, or computed from the positions: a rest length, area or angle), derived fields
// derived. A field files require (a drag spring's path) starts empty: the caller sets
// it. Returns the element's index. Scene::add_spring and the like, the presets and
// the viewer's drag springs build elements through this, so that an element built in
// code holds the same bits as one read from a file.
template <class Decl, class... I>
std::size_t add_element(Scene& s, const Decl& d, I... corners) {
  auto& a = s.*(d.member);
  std::size_t k = 0;
  for_each_field(d, [&](const auto& f) {
    using T = typename std::remove_cvref_t<decltype(f)>::value_type;
    auto& v = a.*f.member;
    k = v.size();
    if constexpr (kIndexType<T>) {
      static_assert(index_count<T>() == sizeof...(I), "one particle index per corner");
      if (f.kind == Kind::particles) {
        T e{};
        std::size_t c = 0;
        ((index_ref(e, c++) = Index(corners)), ...);
        return v.push_back(e);
      }
    }
    if constexpr (std::is_same_v<T, double>) {
      if (f.fallback == Default::parameter) return v.push_back(s.params.*(f.parameter));
    }
    if constexpr (std::is_same_v<T, Vec2>)
      v.push_back(Vec2::Zero());
    else
      v.push_back(T{});
  });
  // Now that the particles are in place: what is computed from them, then what is derived.
  for_each_field(d, [&](const auto& f) {
    if constexpr (std::is_same_v<typename std::remove_cvref_t<decltype(f)>::value_type, double>)
      if (f.fallback == Default::computed) (a.*f.member)[k] = f.computed(s, Index(k));
  });
  for_each_field(d, [&](const auto& f) {
    if (f.kind == Kind::derived && f.derive) (a.*f.member)[k] = f.derive(a, k);
  });
  return k;
}

// The declaration of the element array of type A (fields::add_element(s, array<Bends>(), i, j, k)).
template <class A, std::size_t I = 0>
constexpr const auto& array() {
  if constexpr (std::is_same_v<typename std::remove_cvref_t<decltype(std::get<I>(kArrays))>::array_type, A>)
    return std::get<I>(kArrays);
  else
    return array<A, I + 1>();
}

// Removes element k from every field of d's array.
template <class Decl>
void erase_element(Scene& s, const Decl& d, std::size_t k) {
  auto& a = s.*(d.member);
  for_each_field(d, [&](const auto& f) {
    auto& v = a.*f.member;
    v.erase(v.begin() + std::ptrdiff_t(k));
  });
}

// f(values) for each per-element array whose default is the parameter p (the viewer's sliders scale them).
template <class F>
void for_each_following(double Parameters::*p, Scene& s, F&& f) {
  for_each_array([&](const auto& d) {
    for_each_field(d, [&](const auto& field) {
      if constexpr (std::is_same_v<typename std::remove_cvref_t<decltype(field)>::value_type, double>)
        if (field.fallback == Default::parameter && field.parameter == p) f(s.*(d.member).*field.member);
    });
  });
}

// Every member of each struct is declared: a struct that gains a vector without a declaration fails here.
template <class Decl>
constexpr bool declares_every_member(const Decl&) {
  using A = typename Decl::array_type;
  return sizeof(A) == std::tuple_size_v<decltype(Decl::fields)> * sizeof(std::vector<double>);
}
static_assert(declares_every_member(std::get<0>(kArrays)), "declare Particles' new field in kParticleFields");
static_assert(declares_every_member(std::get<1>(kArrays)), "declare Springs' new field in kSpringFields");
static_assert(declares_every_member(std::get<2>(kArrays)), "declare Triangles' new field in kTriangleFields");
static_assert(declares_every_member(std::get<3>(kArrays)), "declare Bends' new field in kBendFields");
static_assert(declares_every_member(std::get<4>(kArrays)), "declare Planes' new field in kPlaneFields");
static_assert(declares_every_member(std::get<5>(kArrays)), "declare DragSprings' new field in kDragSpringFields");

}  // namespace psys::fields
