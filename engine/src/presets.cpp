#include "psys/presets.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <stdexcept>
#include <string>

#include "psys/integrator.hpp"
#include "psys/scene_fields.hpp"

namespace psys {

namespace {

constexpr std::array<PresetInfo, 9> kPresets = {{
    {"single", "one particle at (-0.5, -0.5) thrown with velocity (14, -2); gravity, force collisions", false},
    {"circle", "100 particles on the circle of radius 0.9 moving tangentially; center force, force collisions", false},
    {"chain", "10 particles at (0.1 i, 0.8) joined by springs, particle 0 locked; gravity, force collisions", false},
    {"triangle", "3 particles, 3 springs and one area triangle; gravity, force collisions, area forces", false},
    {"octagon",
     "8 particles around a centre particle, springs and 8 area triangles, thrown with velocity (5, 5); "
     "gravity, force collisions, area forces",
     false},
    {"origin", "one particle at rest at the origin; gravity, force collisions", false},
    {"jelly",
     "a soft block of about n particles (default 1024) with springs and area triangles falling onto the "
     "floor; gravity, force collisions, area forces",
     true},
    {"gas",
     "n particles (default 1000) on a jittered lattice filling the box, pushing one another apart with the "
     "radius-limited repulsion (about 15 neighbours each) until they settle into an even spread",
     true},
    {"bodies",
     "about n / 9 small soft octagons (default 100) falling into the box and piling up, colliding with one "
     "another through the radius-limited repulsion; gravity, force collisions, area forces",
     true},
}};

Scene base(std::string_view name) {
  Scene s;
  s.name = std::string(name);
  s.add_box_walls();
  return s;
}

void add(Scene& s, Vec2 x, Vec2 v = Vec2::Zero(), bool locked = false) {
  s.particles.add(x, v, s.params.particle_mass, s.params.particle_radius, locked);
}

// Uniform in [0, 1) from the k-th output of SplitMix64: the same numbers on every
// platform (the standard library's distributions are implementation-defined).
double unit_random(std::uint64_t seed, std::uint64_t k) {
  std::uint64_t z = seed + (k + 1) * 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  return double(z >> 11) * 0x1.0p-53;
}

// jelly's lattice: side x side particles.
Index jelly_side(Index n) { return std::max<Index>(2, Index(std::lround(std::sqrt(double(n))))); }
// bodies' octagons, 9 particles each.
Index bodies_count(Index n) { return std::max<Index>(1, Index(std::lround(double(n) / 9.0))); }

}  // namespace

std::span<const PresetInfo> presets() { return kPresets; }

std::optional<PresetSize> sized_preset_size(std::string_view name, Index n) {
  if (name == "jelly") {
    const Index side = jelly_side(n), cells = (side - 1) * (side - 1);
    // Per row and column side - 1 structural springs; per cell two shear springs and two triangles.
    return PresetSize{side * side, 2 * side * (side - 1) + 2 * cells, 2 * cells};
  }
  if (name == "gas") return PresetSize{n, 0, 0};
  if (name == "bodies") {
    const Index bodies = bodies_count(n);
    return PresetSize{9 * bodies, 16 * bodies, 8 * bodies};
  }
  return std::nullopt;
}

Scene make_jelly(Index n) {
  const Index side = jelly_side(n);
  const double a = 0.8 / double(side - 1);
  const double m = 1.0 / double(side) / double(side);
  Scene s = base("jelly");
  // Symplectic Euler at h = 0.001 blows up within 22 steps at the default size
  // (its limit is about 6e-4 s there, and shrinks like 1/side); the implicit
  // step is stable at h = 0.001 at every size.
  s.recommended_integrator = IntegratorKind::implicit_euler;
  s.toggles.area = true;
  s.params.particle_mass = m;
  s.params.particle_radius = 0.5 * a;
  s.params.viscous_damping = 1.0 * m;  // d/m = 1/s, as 0.1 / 0.1 in the course
  s.params.spring_damping = 10.0 * m;  // k_d/m = 10/s, as 1 / 0.1 in the course
  s.params.area_stiffness = s.params.spring_stiffness / (a * a);
  auto id = [side](Index i, Index j) { return j * side + i; };  // column i, row j
  for (Index j = 0; j < side; ++j)
    for (Index i = 0; i < side; ++i) add(s, Vec2(-0.4 + a * double(i), -0.4 + a * double(j)));
  for (Index j = 0; j < side; ++j)
    for (Index i = 0; i < side; ++i) {
      if (i + 1 < side) s.add_spring(id(i, j), id(i + 1, j));
      if (j + 1 < side) s.add_spring(id(i, j), id(i, j + 1));
      if (i + 1 < side && j + 1 < side) {
        s.add_spring(id(i, j), id(i + 1, j + 1));
        s.add_spring(id(i + 1, j), id(i, j + 1));
        s.add_triangle(id(i, j), id(i + 1, j), id(i + 1, j + 1));
        s.add_triangle(id(i, j), id(i + 1, j + 1), id(i, j + 1));
      }
    }
  return s;
}

Scene make_gas(Index n) {
  constexpr double kSide = 1.9, kNeighbours = 15.0;
  constexpr std::uint64_t kSeed = 0x6761735f70737973ull;  // "gas_psys"
  const Index cols = std::max<Index>(1, Index(std::ceil(std::sqrt(double(n)))));
  const double a = kSide / double(cols);
  Scene s = base("gas");
  s.toggles.external = ExternalForce::none;
  s.toggles.repulsion = true;
  s.params.repulsion_radius = std::sqrt(kNeighbours * kSide * kSide / (std::numbers::pi * double(n)));
  s.params.particle_radius = std::min(s.params.particle_radius, 0.25 * a);
  for (Index k = 0; k < n; ++k) {
    const Index i = k % cols, j = k / cols;
    const double jx = 0.5 * (unit_random(kSeed, 2 * std::uint64_t(k)) - 0.5);
    const double jy = 0.5 * (unit_random(kSeed, 2 * std::uint64_t(k) + 1) - 0.5);
    add(s, Vec2(-0.5 * kSide + a * (double(i) + 0.5 + jx), -0.5 * kSide + a * (double(j) + 0.5 + jy)));
  }
  return s;
}

Scene make_bodies(Index n) {
  using std::numbers::pi;
  constexpr std::uint64_t kSeed = 0x626f64696573ull;  // "bodies"
  constexpr double kW = 1.9, kH = 1.45, kTop = 0.95;  // the lattice: [-0.95, 0.95] x [-0.5, 0.95]
  // R = kReach r is just short of the octagon's edge (2 sin(pi/8) r = 0.765 r), so
  // a body does not push on itself, while a particle of another body cannot slip
  // between two of its neighbours; C holds kHold times rows m g
  // (the weight of one particle per row of bodies).
  constexpr double kReach = 0.75, kHold = 50.0;
  const Index bodies = bodies_count(n);
  const Index cols = std::max<Index>(1, Index(std::ceil(std::sqrt(double(bodies) * kW / kH))));
  const Index rows = (bodies + cols - 1) / cols;
  const double pitch = std::min(kW / double(cols), kH / double(rows));
  const double r = 0.35 * pitch;
  const double g = Parameters{}.gravity;
  const double w = std::max(100.0, std::sqrt(double(rows) * g / (0.05 * r)));

  Scene s = base("bodies");
  s.toggles.area = true;
  s.toggles.repulsion = true;
  auto& P = s.params;
  P.particle_mass = 0.1 * (r / 0.2) * (r / 0.2);
  P.spring_stiffness = P.particle_mass * w * w;
  P.spring_damping = 0.1 * std::sqrt(P.spring_stiffness * P.particle_mass);
  P.area_stiffness = 4.0 * P.spring_stiffness / (r * r);
  P.viscous_damping = 5.0 * P.particle_mass;
  P.collision_stiffness = P.spring_stiffness;
  P.repulsion_radius = kReach * r;
  P.repulsion_strength = std::max(P.spring_stiffness * P.repulsion_radius, kHold * double(rows) * P.particle_mass * g);
  P.particle_radius = 0.3 * P.repulsion_radius;
  // The stiffest contact a step must resolve: a pair pressed to R / 4, 16 C / R.
  const double w_contact = std::sqrt(16.0 * P.repulsion_strength / P.repulsion_radius / P.particle_mass);
  P.time_step = std::min({0.001, 0.25 / w, 0.5 / w_contact});

  for (Index b = 0; b < bodies; ++b) {
    const Index i = b % cols, j = b / cols;
    const Vec2 c(-0.5 * kW + pitch * (double(i) + 0.5), kTop - pitch * (double(j) + 0.5));
    const double turn = 2.0 * pi * unit_random(kSeed, 3 * std::uint64_t(b));
    const Vec2 v(unit_random(kSeed, 3 * std::uint64_t(b) + 1) - 0.5,
                 unit_random(kSeed, 3 * std::uint64_t(b) + 2) - 0.5);
    const Index first = s.particles.size();
    for (int k = 0; k < 8; ++k) {
      const double a = turn + k * pi / 4;
      add(s, c + r * Vec2(std::cos(a), std::sin(a)), v);
    }
    add(s, c, v);
    const Index centre = first + 8;
    for (Index k = 0; k < 8; ++k) s.add_spring(first + k, first + (k + 1) % 8);
    for (Index k = 0; k < 8; ++k) s.add_spring(first + k, centre);
    for (Index k = 0; k < 8; ++k) s.add_triangle(first + k, first + (k + 1) % 8, centre);
  }
  return s;
}

std::optional<Scene> make_preset(std::string_view name, const PresetOptions& options) {
  using std::numbers::pi;
  const auto info = std::find_if(kPresets.begin(), kPresets.end(), [&](const PresetInfo& p) { return p.name == name; });
  if (info == kPresets.end()) return std::nullopt;
  // The messages name neither the command line's --n nor Python's n: each caller says which it was.
  // A count no preset takes first, then one this preset does not take.
  if (options.n && (*options.n < 4 || *options.n > kMaxPresetParticles))
    throw std::invalid_argument("must be in [4, " + std::to_string(kMaxPresetParticles) + "], got " +
                                std::to_string(*options.n));
  if (options.n && !info->sized) {
    std::string sized;
    for (const PresetInfo& p : kPresets)
      if (p.sized) sized += (sized.empty() ? "" : ", ") + std::string(p.name);
    throw std::invalid_argument("preset " + std::string(name) + " has a fixed size (a particle count is for " + sized +
                                ")");
  }
  if (name == "jelly") return make_jelly(options.n.value_or(kDefaultJellyParticles));
  if (name == "gas") return make_gas(options.n.value_or(kDefaultGasParticles));
  if (name == "bodies") return make_bodies(options.n.value_or(kDefaultBodiesParticles));
  Scene s = base(name);
  if (name == "single") {
    add(s, {-0.5, -0.5}, {14.0, -2.0});
  } else if (name == "circle") {
    s.toggles.external = ExternalForce::center;
    for (int i = 0; i < 100; ++i) {
      const double t = i * pi / 50.0;
      add(s, 0.9 * Vec2(std::cos(t), std::sin(t)), Vec2(-std::sin(t), std::cos(t)));
    }
  } else if (name == "chain") {
    for (int i = 0; i < 10; ++i) add(s, {0.1 * i, 0.8}, Vec2::Zero(), i == 0);
    for (Index i = 0; i + 1 < 10; ++i) s.add_spring(i, i + 1);
    // Bending springs along the links, off at the default bending_stiffness 0.
    for (Index i = 0; i + 2 < 10; ++i) fields::add_element(s, fields::array<Bends>(), i, i + 1, i + 2);
  } else if (name == "triangle") {
    s.toggles.area = true;
    add(s, {-0.1, 0.7});
    add(s, {0.0, 0.6});
    add(s, {0.1, 0.7});
    s.add_spring(0, 1);
    s.add_spring(1, 2);
    s.add_spring(2, 0);
    s.add_triangle(0, 1, 2);
  } else if (name == "octagon") {
    s.toggles.area = true;
    const Vec2 c(-0.5, -0.5), v(5.0, 5.0);
    for (int i = 0; i < 8; ++i) add(s, c + 0.2 * Vec2(std::cos(i * pi / 4), std::sin(i * pi / 4)), v);
    add(s, c, v);
    const Index centre = 8;
    for (Index i = 0; i < 8; ++i) s.add_spring(i, (i + 1) % 8);
    for (Index i = 0; i < 8; ++i) s.add_spring(i, centre);
    for (Index i = 0; i < 8; ++i) s.add_triangle(i, (i + 1) % 8, centre);
  } else if (name == "origin") {
    add(s, {0.0, 0.0});
  } else {
    return std::nullopt;
  }
  return s;
}

}  // namespace psys
