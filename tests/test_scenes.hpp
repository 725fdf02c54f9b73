// Scenes built in code that several test files share.
#pragma once

#include <cmath>
#include <numbers>

#include "psys/scene.hpp"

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

}  // namespace psys::test
