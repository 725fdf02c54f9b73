// The integrator classes; each is defined in its own file.
#pragma once

#include "psys/integrator.hpp"

namespace psys::detail {

// x' = x + h v, v' = v + h a(x, v). Order 1; gains energy on oscillators.
class ExplicitEuler final : public Integrator {
 public:
  IntegratorKind kind() const override { return IntegratorKind::explicit_euler; }
  void step(const StepContext& c) override;

 private:
  std::vector<Vec2> f_;
};

// v' = v + h a(x, v), x' = x + h v'. Order 1, symplectic (the course framework's "Euler").
class SymplecticEuler final : public Integrator {
 public:
  IntegratorKind kind() const override { return IntegratorKind::symplectic_euler; }
  void step(const StepContext& c) override;

 private:
  std::vector<Vec2> f_;
};

// RK2 midpoint: (x_m, v_m) = (x, v) + h/2 (v, a(x, v)); (x', v') = (x, v) + h (v_m, a(x_m, v_m)). Order 2.
class Midpoint final : public Integrator {
 public:
  IntegratorKind kind() const override { return IntegratorKind::midpoint; }
  void step(const StepContext& c) override;

 private:
  std::vector<Vec2> f_, xm_, vm_;
};

// Velocity Verlet: x' = x + h v + h^2/2 a(x, v); v' = v + h/2 (a + a(x', v)).
// a' uses the old velocity, as the course framework does. Order 2, symplectic for
// conservative forces.
class Verlet final : public Integrator {
 public:
  IntegratorKind kind() const override { return IntegratorKind::verlet; }
  void step(const StepContext& c) override;

 private:
  std::vector<Vec2> f0_, f1_;
};

}  // namespace psys::detail
