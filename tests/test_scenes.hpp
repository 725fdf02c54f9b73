// Scenes built in code that several test files share.
#pragma once

#include <cmath>
#include <numbers>

#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include "psys/scene.hpp"
#include "psys/scene_fields.hpp"
#include "psys/scene_io.hpp"

namespace psys::test {

// An undamped spring oscillator: particle 0 locked at the origin, particle 1 at
// (L + A, 0), one spring of stiffness k and rest length L, no other force. The motion
// stays on the x axis: x(t) = L + A cos(omega t), v(t) = -A omega sin(omega t),
// omega = sqrt(k / m).
struct Oscillator {
  double k = 100.0;  // [N/m]
  double m = 1.0;    // [kg]
  double L = 1.0;    // rest length [m]
  double A = 0.1;    // amplitude [m] (A < L: the spring never passes through zero length)

  double omega() const { return std::sqrt(k / m); }
  double period() const { return 2.0 * std::numbers::pi / omega(); }
  double x_exact(double t) const { return L + A * std::cos(omega() * t); }
  double v_exact(double t) const { return -A * omega() * std::sin(omega() * t); }
  // The total energy: 1/2 m v^2 + 1/2 k (l - L)^2, constant in exact arithmetic.
  double energy() const { return 0.5 * k * A * A; }

  Scene scene(double h) const {
    Scene s;
    s.name = "oscillator";
    s.params.time_step = h;
    s.params.viscous_damping = 0.0;
    s.toggles.external = ExternalForce::none;
    s.toggles.collisions = CollisionMode::none;
    s.particles.add(Vec2(0.0, 0.0), Vec2::Zero(), m, 0.03, true);
    s.particles.add(Vec2(L + A, 0.0), Vec2::Zero(), m, 0.03, false);
    s.springs.ij.push_back({0, 1});
    s.springs.rest.push_back(L);
    s.springs.stiffness.push_back(k);
    s.springs.damping.push_back(0.0);
    return s;
  }
};

// A cloth-like grid of nx * ny particles near the floor of the box: springs between
// horizontal, vertical and diagonal neighbours, two area triangles per cell,
// repulsion (vertical neighbours are inside the cut-off), gravity,
// force-based walls (the bottom row starts inside the floor), a locked corner, a
// drag spring, and irregular initial velocities so that no two particles see the
// same numbers.
inline Scene make_grid(int nx, int ny, CollisionMode collisions = CollisionMode::force) {
  Scene s;
  s.name = "grid";
  s.add_box_walls();
  s.params.repulsion_radius = 0.025;
  s.params.area_stiffness = 1000.0;
  s.toggles.external = ExternalForce::gravity;
  s.toggles.collisions = collisions;
  s.toggles.area = true;
  s.toggles.repulsion = true;
  const double dx = 1.9 / (nx - 1), dy = 0.02;
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const double k = i * 0.37 + j * 1.13;
      const Vec2 x(-0.95 + dx * i + 0.002 * std::sin(3.1 * k), -0.99 + dy * j + 0.002 * std::cos(1.7 * k));
      const Vec2 v(0.5 * std::sin(k), 0.5 * std::cos(2.3 * k));
      s.particles.add(x, v, s.params.particle_mass, 0.01, i == 0 && j == ny - 1);
    }
  auto id = [nx](int i, int j) { return Index(j * nx + i); };
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      if (i + 1 < nx) s.add_spring(id(i, j), id(i + 1, j));
      if (j + 1 < ny) s.add_spring(id(i, j), id(i, j + 1));
      if (i + 1 < nx && j + 1 < ny) {
        s.add_spring(id(i, j), id(i + 1, j + 1));
        s.add_triangle(id(i, j), id(i + 1, j), id(i + 1, j + 1));
        s.add_triangle(id(i, j), id(i + 1, j + 1), id(i, j + 1));
      }
    }
  s.drags.particle.push_back(id(nx - 1, ny - 1));
  s.drags.stiffness.push_back(s.params.drag_stiffness);
  s.drags.damping.push_back(s.params.drag_damping);
  s.drags.path.push_back({Keyframe{0.0, s.particles.x[id(nx - 1, ny - 1)]}, Keyframe{0.1, Vec2(0.5, 0.5)}});
  return s;
}

// The bytes of a field's values (drag paths: each path's keyframes).
template <class T>
std::string field_bytes(const std::vector<T>& v) {
  return std::string(reinterpret_cast<const char*>(static_cast<const void*>(v.data())), v.size() * sizeof(T));
}
inline std::string field_bytes(const std::vector<std::vector<Keyframe>>& v) {
  std::string b;
  for (const auto& path : v) {
    b += std::to_string(path.size()) + ":";
    for (const Keyframe& kf : path) {  // field by field: Keyframe has padding
      const double values[] = {kf.t, kf.y.x(), kf.y.y()};
      b.append(reinterpret_cast<const char*>(values), sizeof values);
    }
  }
  return b;
}

// Every field of two scenes equal, bit for bit (scene files and checkpoints both
// promise exact round trips); the element arrays field by field from their
// declarations (scene_fields.hpp), so that a new field is compared too.
inline void expect_same_scene(const Scene& a, const Scene& b) {
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.recommended_integrator, b.recommended_integrator);
  for (const auto& p : parameter_table()) EXPECT_EQ(a.params.*(p.member), b.params.*(p.member)) << p.name;
  EXPECT_EQ(a.toggles.external, b.toggles.external);
  EXPECT_EQ(a.toggles.collisions, b.toggles.collisions);
  EXPECT_EQ(a.toggles.area, b.toggles.area);
  EXPECT_EQ(a.toggles.repulsion, b.toggles.repulsion);
  fields::for_each_array([&](const auto& d) {
    fields::for_each_field(d, [&](const auto& f) {
      const auto& u = a.*(d.member).*f.member;
      const auto& w = b.*(d.member).*f.member;
      EXPECT_EQ(u.size(), w.size()) << d.name << "." << f.name;
      EXPECT_TRUE(field_bytes(u) == field_bytes(w)) << d.name << "." << f.name << " differs";
    });
  });
}

}  // namespace psys::test
