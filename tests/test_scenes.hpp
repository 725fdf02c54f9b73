// Scenes built in code that several test files share.
#pragma once

#include <cmath>
#include <numbers>

#include <gtest/gtest.h>

#include <cstring>
#include <vector>

#include "psys/scene.hpp"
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

// Every field of two scenes equal; positions, velocities and normals bit for bit
// (scene files and checkpoints both promise exact round trips).
inline void expect_same_scene(const Scene& a, const Scene& b) {
  const auto same_bits = [](const std::vector<Vec2>& u, const std::vector<Vec2>& w) {
    return u.size() == w.size() && std::memcmp(u.data(), w.data(), u.size() * sizeof(Vec2)) == 0;
  };
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.recommended_integrator, b.recommended_integrator);
  for (const auto& p : parameter_table()) EXPECT_EQ(a.params.*(p.member), b.params.*(p.member)) << p.name;
  EXPECT_EQ(a.toggles.external, b.toggles.external);
  EXPECT_EQ(a.toggles.collisions, b.toggles.collisions);
  EXPECT_EQ(a.toggles.area, b.toggles.area);
  EXPECT_EQ(a.toggles.repulsion, b.toggles.repulsion);
  EXPECT_TRUE(same_bits(a.particles.x, b.particles.x));
  EXPECT_TRUE(same_bits(a.particles.v, b.particles.v));
  EXPECT_EQ(a.particles.mass, b.particles.mass);
  EXPECT_EQ(a.particles.inv_mass, b.particles.inv_mass);
  EXPECT_EQ(a.particles.radius, b.particles.radius);
  EXPECT_EQ(a.particles.locked, b.particles.locked);
  EXPECT_EQ(a.particles.id, b.particles.id);
  EXPECT_EQ(a.springs.ij, b.springs.ij);
  EXPECT_EQ(a.springs.rest, b.springs.rest);
  EXPECT_EQ(a.springs.stiffness, b.springs.stiffness);
  EXPECT_EQ(a.springs.damping, b.springs.damping);
  EXPECT_EQ(a.triangles.ijk, b.triangles.ijk);
  EXPECT_EQ(a.triangles.rest_area, b.triangles.rest_area);
  EXPECT_EQ(a.triangles.stiffness, b.triangles.stiffness);
  EXPECT_TRUE(same_bits(a.planes.normal, b.planes.normal));
  EXPECT_EQ(a.planes.offset, b.planes.offset);
  EXPECT_EQ(a.planes.given, b.planes.given);
  EXPECT_EQ(a.drags.particle, b.drags.particle);
  EXPECT_EQ(a.drags.stiffness, b.drags.stiffness);
  EXPECT_EQ(a.drags.damping, b.drags.damping);
  ASSERT_EQ(a.drags.path.size(), b.drags.path.size());
  for (std::size_t d = 0; d < a.drags.path.size(); ++d) {
    ASSERT_EQ(a.drags.path[d].size(), b.drags.path[d].size());
    for (std::size_t k = 0; k < a.drags.path[d].size(); ++k) {
      EXPECT_EQ(a.drags.path[d][k].t, b.drags.path[d][k].t);
      EXPECT_EQ(a.drags.path[d][k].y, b.drags.path[d][k].y);
    }
  }
}

}  // namespace psys::test
