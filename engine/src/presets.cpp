#include "psys/presets.hpp"

#include <array>
#include <cmath>
#include <numbers>

namespace psys {

namespace {

constexpr std::array<PresetInfo, 6> kPresets = {{
    {"single", "one particle at (-0.5, -0.5) thrown with velocity (14, -2); gravity, force collisions"},
    {"circle", "100 particles on the circle of radius 0.9 moving tangentially; center force, force collisions"},
    {"chain", "10 particles at (0.1 i, 0.8) joined by springs, particle 0 locked; gravity, force collisions"},
    {"triangle", "3 particles, 3 springs and one area triangle; gravity, force collisions, area forces"},
    {"octagon",
     "8 particles around a centre particle, springs and 8 area triangles, thrown with velocity (5, 5); "
     "gravity, force collisions, area forces"},
    {"origin", "one particle at rest at the origin; gravity, force collisions"},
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

}  // namespace

std::span<const PresetInfo> presets() { return kPresets; }

std::optional<Scene> make_preset(std::string_view name) {
  using std::numbers::pi;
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
