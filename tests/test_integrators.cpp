// Integrator tests: order of accuracy on an exactly solvable oscillator, energy
// behaviour, locked particles, impulse collisions, drag springs and blow-up detection.
#include <gtest/gtest.h>

#include "test_scenes.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iterator>
#include <memory>
#include <numbers>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "psys/collisions.hpp"
#include "psys/integrator.hpp"
#include "psys/presets.hpp"
#include "psys/scene.hpp"
#include "psys/simulation.hpp"

namespace {

using namespace psys;

std::string name_of(IntegratorKind k) { return std::string(to_string(k)); }

// ---------------------------------------------------------------------------------
// The undamped spring oscillator: particle 0 locked at the origin, particle 1 at
// (L + A, 0) at rest, one spring of stiffness k, rest length L, no damping of any
// kind, no external force, no collisions, no walls. The motion stays on the x axis
// and x(t) = L + A cos(omega t), v(t) = -A omega sin(omega t), omega = sqrt(k / m).
using test::Oscillator;

// Runs the oscillator to time `steps * h` and returns the error at that time in the
// phase-space norm sqrt(dx^2 + (dv / omega)^2) (position and velocity combined, both
// in metres, so that neither a zero of the position error nor of the velocity error
// can fake a ratio).
double oscillator_error(const Oscillator& osc, IntegratorKind kind, double h, int steps) {
  Simulation sim(osc.scene(h), SimulationOptions{kind});
  for (int i = 0; i < steps; ++i) {
    if (!sim.step()) {
      ADD_FAILURE() << name_of(kind) << ": blow-up at step " << i << " with h = " << h;
      return std::nan("");
    }
  }
  const double T = sim.time();
  EXPECT_NEAR(T, steps * h, 1e-12 * T);
  const Vec2 x = sim.scene().particles.x[1];
  const Vec2 v = sim.scene().particles.v[1];
  // The motion must stay 1D exactly: nothing ever pushes off the axis.
  EXPECT_EQ(x.y(), 0.0);
  EXPECT_EQ(v.y(), 0.0);
  const double dx = x.x() - osc.x_exact(T);
  const double dv = (v.x() - osc.v_exact(T)) / osc.omega();
  return std::hypot(dx, dv);
}

TEST(IntegratorOrder, ErrorRatioMatchesOrderOfAccuracy) {
  const Oscillator osc;
  // T = 3 periods and an eighth: the end point is off the axes of phase space, where
  // the O(h) orbit-shape error of symplectic Euler is largest rather than zero.
  const double T = (6.0 * std::numbers::pi + 0.25 * std::numbers::pi) / osc.omega();
  for (IntegratorKind kind : kAllIntegrators) {
    SCOPED_TRACE(name_of(kind));
    const int order = order_of_accuracy(kind);
    // h = T / 2000 ~ 1e-3: omega h ~ 0.01, well inside the asymptotic regime; a
    // fourth-order method at T / 100 (omega h ~ 0.2), so that its error at h / 4
    // stays far above round-off.
    const int n0 = order >= 4 ? 100 : 2000;
    const double h = T / n0;
    const double e1 = oscillator_error(osc, kind, h, n0);
    const double e2 = oscillator_error(osc, kind, h / 2, 2 * n0);
    const double e4 = oscillator_error(osc, kind, h / 4, 4 * n0);
    const double r12 = e1 / e2, r24 = e2 / e4;
    std::printf("[ order    ] %-17s order %d  e(h)=%.3e e(h/2)=%.3e e(h/4)=%.3e  ratios %.4f %.4f\n",
                name_of(kind).c_str(), order, e1, e2, e4, r12, r24);
    ASSERT_TRUE(order == 1 || order == 2 || order == 4) << "order_of_accuracy = " << order;
    // The errors must be real discretisation errors, far above round-off.
    EXPECT_GT(e4, 1e-9);
    // 2^order within 15 %.
    const double expected = std::pow(2.0, order);
    EXPECT_NEAR(r12, expected, 0.15 * expected);
    EXPECT_NEAR(r24, expected, 0.15 * expected);
  }
}

// The same oscillator with damping on, of both kinds the default scenes have:
// viscous (f = -d_v v) and spring damping (along the spring, -k_d v here), so
// m x'' = -k (x - L) - d x' with d = d_v + k_d. Underdamped (gamma = d / 2m <
// omega), from rest at L + A:
//   x - L = A e^(-gamma t) (cos(wd t) + gamma / wd sin(wd t)),
//   v     = -A omega^2 / wd e^(-gamma t) sin(wd t),  wd = sqrt(omega^2 - gamma^2).
// A method whose velocity-dependent forces are read at a first-order velocity
// (Verlet's end with the old v) shows order 1 here although it has order 2 on
// the undamped one.
double damped_oscillator_error(const Oscillator& osc, IntegratorKind kind, double h, int steps, double d_v,
                               double k_d) {
  Scene s = osc.scene(h);
  s.params.viscous_damping = d_v;
  s.springs.damping[0] = k_d;
  Simulation sim(std::move(s), SimulationOptions{kind});
  for (int i = 0; i < steps; ++i)
    if (!sim.step()) {
      ADD_FAILURE() << name_of(kind) << ": blow-up at step " << i << " with h = " << h;
      return std::nan("");
    }
  const double T = sim.time();
  const double omega = osc.omega(), gamma = (d_v + k_d) / (2.0 * osc.m);
  const double wd = std::sqrt(omega * omega - gamma * gamma), decay = std::exp(-gamma * T);
  const double x_exact = osc.L + osc.A * decay * (std::cos(wd * T) + gamma / wd * std::sin(wd * T));
  const double v_exact = -osc.A * omega * omega / wd * decay * std::sin(wd * T);
  const Vec2 x = sim.scene().particles.x[1], v = sim.scene().particles.v[1];
  return std::hypot(x.x() - x_exact, (v.x() - v_exact) / omega);
}

TEST(IntegratorOrder, ErrorRatioMatchesOrderWithDampingOn) {
  const Oscillator osc;
  const double T = (6.0 * std::numbers::pi + 0.25 * std::numbers::pi) / osc.omega();
  // Viscous damping alone, spring damping alone, both: every velocity-dependent kind.
  for (const auto& [d_v, k_d] : {std::pair{0.6, 0.0}, std::pair{0.0, 0.6}, std::pair{0.3, 0.4}})
    for (IntegratorKind kind : kAllIntegrators) {
      SCOPED_TRACE(name_of(kind) + " viscous " + std::to_string(d_v) + " spring " + std::to_string(k_d));
      // Fewer steps for a fourth-order method: its error at h / 4 stays far above round-off.
      const int order = order_of_accuracy(kind);
      const int n0 = order >= 4 ? 100 : 2000;
      const double h = T / n0;
      const double e1 = damped_oscillator_error(osc, kind, h, n0, d_v, k_d);
      const double e2 = damped_oscillator_error(osc, kind, h / 2, 2 * n0, d_v, k_d);
      const double e4 = damped_oscillator_error(osc, kind, h / 4, 4 * n0, d_v, k_d);
      const double r12 = e1 / e2, r24 = e2 / e4;
      std::printf("[ order    ] damped %-17s e(h)=%.3e e(h/2)=%.3e e(h/4)=%.3e  ratios %.4f %.4f\n",
                  name_of(kind).c_str(), e1, e2, e4, r12, r24);
      EXPECT_GT(e4, 1e-9);
      const double expected = std::pow(2.0, order);
      EXPECT_NEAR(r12, expected, 0.15 * expected);
      EXPECT_NEAR(r24, expected, 0.15 * expected);
    }
}

// ---------------------------------------------------------------------------------
// Energy on the undamped oscillator over many periods.

struct EnergyRun {
  double max_rel_dev = 0.0;        // max |E - E0| / E0 over the whole run
  double max_rel_dev_first = 0.0;  // ... over the first tenth of the run
  double max_rel_dev_last = 0.0;   // ... over the last tenth
  double final_ratio = 0.0;        // E_end / E0
  bool finished = false;
};

EnergyRun run_energy(const Oscillator& osc, IntegratorKind kind, int steps_per_period, int periods,
                     double escape_radius = 100.0) {
  const double h = osc.period() / steps_per_period;
  Scene s = osc.scene(h);
  s.params.escape_radius = escape_radius;
  Simulation sim(std::move(s), SimulationOptions{kind});
  const double E0 = sim.energy().total();
  EXPECT_NEAR(E0, osc.energy(), 1e-12 * osc.energy());
  const int steps = steps_per_period * periods;
  const int tenth = steps / 10;
  EnergyRun r;
  for (int i = 1; i <= steps; ++i) {
    if (!sim.step()) return r;
    const double dev = std::abs(sim.energy().total() - E0) / E0;
    r.max_rel_dev = std::max(r.max_rel_dev, dev);
    if (i <= tenth) r.max_rel_dev_first = std::max(r.max_rel_dev_first, dev);
    if (i > steps - tenth) r.max_rel_dev_last = std::max(r.max_rel_dev_last, dev);
  }
  r.final_ratio = sim.energy().total() / E0;
  r.finished = true;
  return r;
}

TEST(IntegratorEnergy, VerletKeepsEnergyOfUndampedOscillator) {
  const Oscillator osc;
  // Velocity Verlet exactly conserves the modified energy
  // v^2 + omega^2 x^2 (1 - (omega h)^2 / 4), so the true energy oscillates with a
  // relative amplitude (omega h)^2 / 4 and does not drift: 3.9e-3 at 50 steps per
  // period, 9.9e-4 at 100.
  const int periods = 200;
  for (int spp : {50, 100}) {
    SCOPED_TRACE(std::to_string(spp) + " steps per period");
    const EnergyRun r = run_energy(osc, IntegratorKind::verlet, spp, periods);
    ASSERT_TRUE(r.finished);
    const double wh = 2.0 * std::numbers::pi / spp;
    std::printf(
        "[ energy   ] verlet: %d steps/period, %d periods: max |dE|/E0 = %.3e ((wh)^2/4 = %.3e), "
        "first tenth %.3e, last tenth %.3e, E_end/E0 - 1 = %.3e\n",
        spp, periods, r.max_rel_dev, wh * wh / 4, r.max_rel_dev_first, r.max_rel_dev_last, r.final_ratio - 1.0);
    EXPECT_LT(r.max_rel_dev, 1.05 * wh * wh / 4);
    if (spp == 100) {
      EXPECT_LT(r.max_rel_dev, 1.2e-3);
    }
    // No secular drift: the oscillation at the end is no larger than at the start.
    EXPECT_LT(r.max_rel_dev_last, 1.05 * r.max_rel_dev_first + 1e-9);
  }
}

TEST(IntegratorEnergy, ForestRuthKeepsEnergyBoundedAtFourthOrder) {
  const Oscillator osc;
  // Symplectic and of order 4: the energy error oscillates with an amplitude of
  // order (omega h)^4, without drift, so halving h divides it by about 16.
  const int periods = 200;
  double dev[2];
  for (int k = 0; k < 2; ++k) {
    const int spp = 20 << k;
    SCOPED_TRACE(std::to_string(spp) + " steps per period");
    const EnergyRun r = run_energy(osc, IntegratorKind::forest_ruth, spp, periods);
    ASSERT_TRUE(r.finished);
    std::printf(
        "[ energy   ] forest-ruth: %d steps/period, %d periods: max |dE|/E0 = %.3e, first tenth %.3e, "
        "last tenth %.3e\n",
        spp, periods, r.max_rel_dev, r.max_rel_dev_first, r.max_rel_dev_last);
    EXPECT_LT(r.max_rel_dev_last, 1.05 * r.max_rel_dev_first + 1e-12);
    dev[k] = r.max_rel_dev;
  }
  EXPECT_GT(dev[1], 1e-9);  // a real discretisation error
  EXPECT_NEAR(dev[0] / dev[1], 16.0, 4.0);
}

TEST(IntegratorEnergy, SymplecticEulerKeepsEnergyBounded) {
  const Oscillator osc;
  // Symplectic Euler conserves v^2 + omega^2 x^2 - omega^2 h x v: a bounded relative
  // oscillation of about omega h / 2.
  const int spp = 100, periods = 200;
  const EnergyRun r = run_energy(osc, IntegratorKind::symplectic_euler, spp, periods);
  ASSERT_TRUE(r.finished);
  const double wh = 2.0 * std::numbers::pi / spp;
  std::printf(
      "[ energy   ] symplectic-euler: max |dE|/E0 = %.3e (omega h / 2 = %.3e), first tenth %.3e, "
      "last tenth %.3e, E_end/E0 - 1 = %.3e\n",
      r.max_rel_dev, wh / 2, r.max_rel_dev_first, r.max_rel_dev_last, r.final_ratio - 1.0);
  EXPECT_LT(r.max_rel_dev, wh);
  EXPECT_LT(r.max_rel_dev_last, 1.05 * r.max_rel_dev_first + 1e-9);
}

TEST(IntegratorEnergy, ExplicitEulerGainsEnergy) {
  const Oscillator osc;
  const int spp = 100;
  const double wh = 2.0 * std::numbers::pi / spp;
  {
    // Explicit Euler multiplies v^2 + omega^2 (x - L)^2 by exactly 1 + (omega h)^2
    // every step, so E_N / E_0 = (1 + (omega h)^2)^N: about e^3.95 = 52 over 10 periods,
    // where the amplitude has grown to sqrt(52) A = 0.72 L < L and the spring is still
    // linear.
    const int periods = 10;
    const EnergyRun r = run_energy(osc, IntegratorKind::explicit_euler, spp, periods);
    ASSERT_TRUE(r.finished);
    const double expected = std::pow(1.0 + wh * wh, spp * periods);
    std::printf("[ energy   ] euler: %d steps/period, %d periods: E_end/E0 = %.4f (theory %.4f)\n", spp, periods,
                r.final_ratio, expected);
    EXPECT_NEAR(r.final_ratio, expected, 1e-6 * expected);
  }
  // The same 200-period run as the symplectic methods' tests: the energy grows without
  // bound (e^79 in the linear model; the amplitude soon exceeds L and the spring passes
  // through zero length, so only growth is checked). The escape radius is raised so
  // that the run is not cut short by blow-up detection.
  const int periods = 200;
  const EnergyRun r = run_energy(osc, IntegratorKind::explicit_euler, spp, periods, 1e150);
  ASSERT_TRUE(r.finished);
  std::printf("[ energy   ] euler: %d steps/period, %d periods: E_end/E0 = %.3e\n", spp, periods, r.final_ratio);
  EXPECT_GT(r.final_ratio, 1.5);
  EXPECT_TRUE(std::isfinite(r.final_ratio));
  // ... while the symplectic methods stay within their bounded oscillation.
  const EnergyRun rv = run_energy(osc, IntegratorKind::verlet, spp, periods);
  const EnergyRun rs = run_energy(osc, IntegratorKind::symplectic_euler, spp, periods);
  ASSERT_TRUE(rv.finished && rs.finished);
  EXPECT_LT(std::abs(rv.final_ratio - 1.0), 1.2e-3);
  EXPECT_LT(std::abs(rs.final_ratio - 1.0), wh);
}

// ---------------------------------------------------------------------------------
// Locked particles.

// Particles are followed by id: with the repulsion on, the simulation reorders
// its arrays every 100 steps.
void expect_locked_never_move(Scene scene, IntegratorKind kind, int steps) {
  std::vector<Index> locked;  // ids
  for (Index i = 0; i < scene.particles.size(); ++i)
    if (scene.particles.locked[i]) locked.push_back(scene.particles.id[i]);
  ASSERT_FALSE(locked.empty());
  auto by_id = [](const Particles& p, const std::vector<Vec2>& values) {
    std::vector<Vec2> out(values.size());
    for (Index i = 0; i < p.size(); ++i) out[p.id[i]] = values[i];
    return out;
  };
  const std::vector<Vec2> x0 = by_id(scene.particles, scene.particles.x);
  Simulation sim(std::move(scene), SimulationOptions{kind});
  for (int s = 0; s < steps; ++s) {
    ASSERT_TRUE(sim.step()) << "blow-up at step " << s << ": " << sim.blow_up()->reason;
    const auto& p = sim.scene().particles;
    const std::vector<Vec2> x = by_id(p, p.x), v = by_id(p, p.v);
    for (Index id : locked) {
      ASSERT_EQ(x[id], x0[id]) << "locked particle " << id << " moved at step " << s + 1;
      ASSERT_EQ(v[id], Vec2::Zero()) << "locked particle " << id << " got a velocity";
    }
  }
  // The free particles did move (the test is not vacuous).
  const auto& p = sim.scene().particles;
  const std::vector<Vec2> x = by_id(p, p.x);
  double moved = 0.0;
  for (Index i = 0; i < p.size(); ++i)
    if (!p.locked[i]) moved = std::max(moved, (x[p.id[i]] - x0[p.id[i]]).norm());
  EXPECT_GT(moved, 1e-3);
}

TEST(IntegratorLocked, ChainPresetLockedParticleNeverMoves) {
  for (CollisionMode mode : {CollisionMode::force, CollisionMode::impulse}) {
    for (IntegratorKind kind : kAllIntegrators) {
      SCOPED_TRACE(name_of(kind) + " / " + std::string(to_string(mode)));
      std::optional<Scene> s = make_preset("chain");
      ASSERT_TRUE(s.has_value());
      ASSERT_TRUE(s->particles.locked[0]);
      s->toggles.collisions = mode;
      expect_locked_never_move(std::move(*s), kind, 500);
    }
  }
}

TEST(IntegratorLocked, LockedParticleInsideWallAndPulledStaysPut) {
  // A locked particle inside the floor, pulled by a spring, a drag spring and
  // repulsion: neither the forces, nor the impulse projection may move it.
  for (CollisionMode mode : {CollisionMode::force, CollisionMode::impulse}) {
    for (IntegratorKind kind : kAllIntegrators) {
      SCOPED_TRACE(name_of(kind) + " / " + std::string(to_string(mode)));
      Scene s;
      s.add_box_walls();
      s.toggles.collisions = mode;
      s.toggles.repulsion = true;
      s.particles.add(Vec2(0.0, -1.01), Vec2(3.0, 4.0), 0.1, 0.03, true);  // velocity is ignored for locked
      s.particles.add(Vec2(0.05, -0.9), Vec2(1.0, 0.0), 0.1, 0.03, false);
      s.particles.add(Vec2(-0.05, -0.9), Vec2(-1.0, 0.0), 0.1, 0.03, false);
      s.add_spring(0, 1);
      s.springs.rest[0] *= 0.5;  // stretched: pulls on particle 0
      s.add_spring(0, 2);
      s.drags.particle.push_back(0);
      s.drags.stiffness.push_back(100.0);
      s.drags.damping.push_back(1.0);
      s.drags.path.push_back({Keyframe{0.0, Vec2(0.5, 0.5)}, Keyframe{0.2, Vec2(-0.5, 0.5)}});
      expect_locked_never_move(std::move(s), kind, 300);
    }
  }
}

// ---------------------------------------------------------------------------------
// Impulse-based collisions.

// One particle, the four box walls, impulse mode.
Scene impulse_scene(Vec2 x, Vec2 v, double restitution) {
  Scene s;
  s.add_box_walls();
  s.params.restitution = restitution;
  s.params.viscous_damping = 0.0;
  s.toggles.collisions = CollisionMode::impulse;
  s.particles.add(x, v, 0.1, 0.03, false);
  return s;
}

TEST(IntegratorImpulse, ReflectsNormalVelocityProjectsAndKeepsTangential) {
  for (double e : {0.0, 0.3, 0.75, 1.0}) {
    SCOPED_TRACE("e = " + std::to_string(e));
    const double r = 0.03;
    const Vec2 v_in(0.7, -2.5);
    Scene s = impulse_scene(Vec2(0.2, -1.0 + r - 0.012), v_in, e);
    apply_impulse_collisions(s, Execution{});
    const Vec2 x = s.particles.x[0], v = s.particles.v[0];
    EXPECT_NEAR(v.y(), -e * v_in.y(), 1e-14);
    EXPECT_EQ(v.x(), v_in.x());           // tangential untouched
    EXPECT_NEAR(x.y(), -1.0 + r, 1e-14);  // projected back to touching
    EXPECT_EQ(x.x(), 0.2);                // projection is along the normal only
  }
  // Already separating: projected out, velocity untouched.
  {
    Scene s = impulse_scene(Vec2(0.2, -0.98), Vec2(0.7, 1.5), 0.5);
    apply_impulse_collisions(s, Execution{});
    EXPECT_NEAR(s.particles.x[0].y(), -0.97, 1e-14);
    EXPECT_EQ(s.particles.v[0], Vec2(0.7, 1.5));
  }
  // Not touching: nothing happens.
  {
    Scene s = impulse_scene(Vec2(0.2, -0.9), Vec2(0.7, -1.5), 0.5);
    apply_impulse_collisions(s, Execution{});
    EXPECT_EQ(s.particles.x[0], Vec2(0.2, -0.9));
    EXPECT_EQ(s.particles.v[0], Vec2(0.7, -1.5));
  }
  // A corner: both the floor and the left wall act.
  {
    Scene s = impulse_scene(Vec2(-0.99, -0.99), Vec2(-1.0, -2.0), 1.0);
    apply_impulse_collisions(s, Execution{});
    EXPECT_NEAR(s.particles.x[0].x(), -0.97, 1e-14);
    EXPECT_NEAR(s.particles.x[0].y(), -0.97, 1e-14);
    EXPECT_NEAR(s.particles.v[0].x(), 1.0, 1e-14);
    EXPECT_NEAR(s.particles.v[0].y(), 2.0, 1e-14);
  }
}

TEST(IntegratorImpulse, FallingParticleBouncesWithRestitution) {
  // Gravity, impulse collisions, no damping: a particle dropped from rest at y0 hits
  // the floor y = -1 (it touches at y = -1 + r) and bounces.
  const double r = 0.03, y0 = 0.5, g = 9.81;
  for (IntegratorKind kind : kAllIntegrators) {
    for (double e : {0.5, 1.0}) {
      SCOPED_TRACE(name_of(kind) + ", e = " + std::to_string(e));
      Scene s = impulse_scene(Vec2(0.1, y0), Vec2(0.4, 0.0), e);
      const double h = s.params.time_step;
      Simulation sim(std::move(s), SimulationOptions{kind});
      double v_before = 0.0;
      bool bounced = false;
      double v_after = 0.0;
      for (int i = 0; i < 2000 && !bounced; ++i) {
        v_before = sim.scene().particles.v[0].y();
        ASSERT_TRUE(sim.step());
        const Vec2 x = sim.scene().particles.x[0], v = sim.scene().particles.v[0];
        EXPECT_GE(x.y(), -1.0 + r - 1e-12) << "inside the floor after step " << i + 1;
        EXPECT_NEAR(v.x(), 0.4, 1e-12) << "tangential velocity changed";
        if (v.y() > 0.0) {
          bounced = true;
          v_after = v.y();
          EXPECT_NEAR(x.y(), -1.0 + r, 1e-12) << "not projected back to touching";
        }
      }
      ASSERT_TRUE(bounced);
      // The incoming normal velocity is the pre-step one plus at most one step of gravity.
      const double v_impact = std::sqrt(2.0 * g * (y0 - (-1.0 + r)));
      EXPECT_NEAR(v_before, -v_impact, 0.02 * v_impact);
      EXPECT_GE(v_after, e * (-v_before) - 1e-12);
      EXPECT_LE(v_after, e * (-v_before + g * h) + 1e-12);

      if (e == 1.0) {
        // Bounce height is preserved: the apex after the bounce is back near y0.
        double apex = -1.0;
        for (int i = 0; i < 2000; ++i) {
          ASSERT_TRUE(sim.step());
          apex = std::max(apex, sim.scene().particles.x[0].y());
          if (sim.scene().particles.v[0].y() < 0.0) break;
        }
        std::printf("[ bounce   ] %-17s e = 1: apex %.5f vs drop height %.5f\n", name_of(kind).c_str(), apex, y0);
        EXPECT_NEAR(apex, y0, 0.01 * (y0 + 1.0 - r));
      }
    }
  }
}

// ---------------------------------------------------------------------------------
// Drag spring on a scripted path.

TEST(IntegratorDrag, ParticleFollowsScriptedTarget) {
  const std::vector<Keyframe> path = {Keyframe{0.0, Vec2(0.0, 0.0)}, Keyframe{0.5, Vec2(0.4, 0.2)},
                                      Keyframe{1.0, Vec2(0.4, -0.3)}, Keyframe{1.3, Vec2(-0.2, -0.3)}};
  const double t_end = 4.5;  // held for 3.2 s after the last keyframe
  for (IntegratorKind kind : kAllIntegrators) {
    SCOPED_TRACE(name_of(kind));
    Scene s;
    s.toggles.external = ExternalForce::none;
    s.toggles.collisions = CollisionMode::none;
    s.params.viscous_damping = 0.5;  // damps motion across the drag direction, too
    s.particles.add(Vec2(0.0, 0.0), Vec2::Zero(), 0.1, 0.03, false);
    s.drags.particle.push_back(0);
    s.drags.stiffness.push_back(100.0);
    s.drags.damping.push_back(2.0);
    s.drags.path.push_back(path);
    Simulation sim(std::move(s), SimulationOptions{kind});
    const int steps = static_cast<int>(std::lround(t_end / sim.scene().params.time_step));
    double max_lag = 0.0;
    for (int i = 0; i < steps; ++i) {
      ASSERT_TRUE(sim.step());
      const Vec2 target = drag_target(path, sim.time()).y;
      max_lag = std::max(max_lag, (sim.scene().particles.x[0] - target).norm());
    }
    const Vec2 x = sim.scene().particles.x[0], v = sim.scene().particles.v[0];
    std::printf("[ drag     ] %-17s max lag %.4f, final distance %.2e, final speed %.2e\n", name_of(kind).c_str(),
                max_lag, (x - path.back().y).norm(), v.norm());
    EXPECT_LT(max_lag, 0.1);                      // it follows along the way
    EXPECT_GT(max_lag, 1e-4);                     // ... with a lag: the force did the work
    EXPECT_LT((x - path.back().y).norm(), 1e-3);  // and settles on the last keyframe
    EXPECT_LT(v.norm(), 1e-2);
  }
}

// ---------------------------------------------------------------------------------
// Blow-up detection.

TEST(IntegratorBlowUp, ExplicitEulerOnOctagonWithLargeStepIsDetected) {
  std::optional<Scene> s = make_preset("octagon");
  ASSERT_TRUE(s.has_value());
  s->params.time_step = 0.05;
  Simulation sim(std::move(*s), SimulationOptions{IntegratorKind::explicit_euler});
  ASSERT_TRUE(sim.scene().particles.x.size() > 0);
  std::vector<Vec2> x_prev, v_prev;
  bool ok = true;
  int taken = 0;
  const int limit = 1000;
  for (; taken < limit; ++taken) {
    x_prev = sim.scene().particles.x;
    v_prev = sim.scene().particles.v;
    ok = sim.step();
    if (!ok) break;
  }
  ASSERT_FALSE(ok) << "no blow-up detected in " << limit << " steps";
  ASSERT_TRUE(sim.blow_up().has_value());
  const BlowUp& b = *sim.blow_up();
  std::printf("[ blow-up  ] step %lld, t = %.3f, particle %d: %s\n", static_cast<long long>(b.step), b.time, b.particle,
              b.reason.c_str());
  EXPECT_FALSE(b.reason.empty());
  EXPECT_EQ(b.step, taken + 1);
  EXPECT_NEAR(b.time, (taken + 1) * 0.05, 1e-9);
  EXPECT_GE(b.particle, 0);
  EXPECT_LT(b.particle, sim.scene().particles.size());
  EXPECT_EQ(b.particle_id, sim.scene().particles.id[static_cast<std::size_t>(b.particle)]);
  // Rolled back to the last good state (keep_last_good is the default).
  EXPECT_EQ(sim.steps_taken(), taken);
  EXPECT_NEAR(sim.time(), taken * 0.05, 1e-9);
  for (std::size_t i = 0; i < sim.scene().particles.x.size(); ++i) {
    EXPECT_TRUE(sim.scene().particles.x[i].allFinite()) << i;
    EXPECT_TRUE(sim.scene().particles.v[i].allFinite()) << i;
    EXPECT_EQ(sim.scene().particles.x[i], x_prev[i]) << i;
    EXPECT_EQ(sim.scene().particles.v[i], v_prev[i]) << i;
  }
  // Further steps are refused and change nothing.
  EXPECT_FALSE(sim.step());
  EXPECT_EQ(sim.steps_taken(), taken);
  EXPECT_EQ(sim.scene().particles.x[0], x_prev[0]);
}

TEST(IntegratorBlowUp, StableStepIsNotFlagged) {
  // The same scene at the default step runs without a false alarm.
  std::optional<Scene> s = make_preset("octagon");
  ASSERT_TRUE(s.has_value());
  Simulation sim(std::move(*s), SimulationOptions{IntegratorKind::verlet});
  for (int i = 0; i < 500; ++i) ASSERT_TRUE(sim.step()) << "step " << i << ": " << sim.blow_up()->reason;
  EXPECT_FALSE(sim.blow_up().has_value());
}

// The check names the smallest offending index whatever the split (one range of
// 5000 tested in blocks of 256, or ranges of 16 on two threads) and wherever in a
// block it sits, for each way a particle goes wrong; a gas with none is not flagged.
TEST(IntegratorBlowUp, TheFirstOffendingParticleIsNamed) {
  enum class Wrong { nan_x, inf_x, escaped };
  struct Bad {
    Index i;
    Wrong how;
  };
  struct Case {
    const char* what;
    std::vector<Bad> bad;
    const char* reason;  // of the smallest index
  };
  const std::vector<Case> cases = {
      {"NaN positions, the first at a block's end",
       {{4095, Wrong::nan_x}, {700, Wrong::nan_x}, {255, Wrong::nan_x}},
       "non-finite position"},
      {"an infinite position first in a block", {{3000, Wrong::escaped}, {256, Wrong::inf_x}}, "non-finite position"},
      {"escaped, the last particle", {{4999, Wrong::escaped}}, "escaped"},
      {"escaped before NaN in one block", {{1030, Wrong::nan_x}, {1027, Wrong::escaped}}, "escaped"},
      {"none", {}, nullptr},
  };
  for (const bool parallel : {false, true})
    for (const Case& c : cases) {
      SCOPED_TRACE(std::string(c.what) + (parallel ? ", ranges of 16" : ", one range"));
      SimulationOptions o;
      o.integrator = IntegratorKind::symplectic_euler;
      o.threads = 2;
      o.execution = parallel ? Execution::always_parallel() : Execution{};
      Scene gas = make_gas(5000);
      gas.toggles.repulsion = false;  // nothing but the check matters here
      const double far = 2.0 * gas.params.escape_radius;
      Simulation sim(std::move(gas), o);
      auto& p = sim.mutable_scene().particles;
      for (const Bad& w : c.bad)
        p.x[w.i] = w.how == Wrong::escaped ? Vec2(far, 0.0)
                   : w.how == Wrong::inf_x ? Vec2(0.0, std::numeric_limits<double>::infinity())
                                           : Vec2(std::numeric_limits<double>::quiet_NaN(), 0.0);
      const bool ok = sim.step();
      if (c.bad.empty()) {
        EXPECT_TRUE(ok);
        continue;
      }
      ASSERT_FALSE(ok);
      const BlowUp& b = *sim.blow_up();
      Index first = c.bad.front().i;
      for (const Bad& w : c.bad) first = std::min(first, w.i);
      EXPECT_EQ(b.particle, first) << b.reason;
      EXPECT_EQ(b.reason.rfind(c.reason, 0), 0u) << b.reason;
    }
}

}  // namespace

// ---------------------------------------------------------------------------------
// Velocity Verlet evaluates the position forces once per step (ForcePart).

namespace verlet_split {

using namespace psys;

// A chain with damped springs, damped bends and a drag spring, with gravity and
// the center force off: every mixed kind is in play.
Scene mixed_scene() {
  Scene s = *make_preset("chain");
  s.params.bending_stiffness = 0.05;
  s.params.bending_damping = 0.002;
  for (Index b = 0; b < s.bends.size(); ++b) s.bends.stiffness[b] = 0.05, s.bends.damping[b] = 0.002;
  s.drags.particle.push_back(s.particles.size() - 1);
  s.drags.stiffness.push_back(50.0);
  s.drags.damping.push_back(0.5);
  s.drags.path.push_back({{0.0, s.particles.x.back()}, {1.0, s.particles.x.back() + Vec2(0.3, 0.2)}});
  return s;
}

// The method as docs/physics.md states it, with whole force evaluations:
// x' = x + h v + h^2/2 a(t, x, v), v' = v + h/2 [a(t, x, v) + a(t + h, x', v)].
void reference_verlet(Scene& s, int steps) {
  ForceSystem fs(s, Execution{});
  auto& p = s.particles;
  const double h = s.params.time_step;
  std::vector<Vec2> f0(p.x.size()), f1(p.x.size());
  for (int k = 0; k < steps; ++k) {
    const double t = k * h, t1 = (k + 1) * h;
    fs.forces(ForceState{t, p.x, p.v}, f0);
    for (Index i = 0; i < p.size(); ++i)
      if (!p.locked[i]) p.x[i] += h * p.v[i] + (0.5 * h * h * p.inv_mass[i]) * f0[i];
    // The end's forces at the predicted velocity v + h a.
    std::vector<Vec2> vp = p.v;
    for (Index i = 0; i < p.size(); ++i)
      if (!p.locked[i]) vp[i] += (h * p.inv_mass[i]) * f0[i];
    fs.forces(ForceState{t1, p.x, vp}, f1);
    for (Index i = 0; i < p.size(); ++i)
      if (!p.locked[i]) p.v[i] += (0.5 * h * p.inv_mass[i]) * (f0[i] + f1[i]);
  }
}

double max_difference(const std::vector<Vec2>& a, const std::vector<Vec2>& b) {
  double d = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) d = std::max(d, (a[i] - b[i]).cwiseAbs().maxCoeff());
  return d;
}

SimulationOptions verlet_options() {
  SimulationOptions o;
  o.integrator = IntegratorKind::verlet;
  o.threads = 1;
  o.reorder_every = 0;
  return o;
}

}  // namespace verlet_split

// The position part plus the velocity part is the whole force (to round-off), for
// every kind in play, and the position part does not read v.
TEST(VerletSplit, PositionPlusVelocityPartIsTheWholeForce) {
  using namespace psys;
  for (Scene s : {verlet_split::mixed_scene(), make_gas(500), make_jelly(400)}) {
    SCOPED_TRACE(s.name);
    auto& p = s.particles;
    for (Index i = 0; i < p.size(); ++i) p.v[i] += Vec2(0.01 * std::sin(i), 0.02 * std::cos(3.0 * i));
    ForceSystem fs(s, Execution{});
    std::vector<Vec2> all(p.x.size()), pos(p.x.size()), vel(p.x.size()), pos2(p.x.size());
    fs.forces(ForceState{0.3, p.x, p.v}, all);
    fs.forces(ForceState{0.3, p.x, p.v, ForcePart::position}, pos);
    fs.forces(ForceState{0.3, p.x, p.v, ForcePart::velocity}, vel);
    double scale = 0.0, diff = 0.0, vel_size = 0.0;
    for (std::size_t i = 0; i < all.size(); ++i) {
      scale = std::max(scale, all[i].cwiseAbs().maxCoeff());
      diff = std::max(diff, (all[i] - (pos[i] + vel[i])).cwiseAbs().maxCoeff());
      vel_size = std::max(vel_size, vel[i].cwiseAbs().maxCoeff());
    }
    EXPECT_GT(vel_size, 0.0);  // damping is in play
    EXPECT_LE(diff, 1e-13 * scale);
    const std::vector<Vec2> v2(p.x.size(), Vec2(5.0, -7.0));
    fs.forces(ForceState{0.3, p.x, v2, ForcePart::position}, pos2);
    EXPECT_EQ(pos, pos2);  // bit for bit: the position part never reads v
  }
}

// Simulation's Verlet equals the textbook method with whole evaluations to
// round-off, step by step, on a scene with every mixed kind and on gas.
TEST(VerletSplit, EqualsVerletWithWholeEvaluations) {
  using namespace psys;
  for (Scene s : {verlet_split::mixed_scene(), make_gas(800)}) {
    SCOPED_TRACE(s.name);
    Scene ref = s;
    Simulation sim(s, verlet_split::verlet_options());
    const int steps = 40;
    for (int k = 0; k < steps; ++k) ASSERT_TRUE(sim.step());
    verlet_split::reference_verlet(ref, steps);
    double scale = 0.0;
    for (const Vec2& x : ref.particles.x) scale = std::max(scale, x.cwiseAbs().maxCoeff());
    EXPECT_LE(verlet_split::max_difference(sim.scene().particles.x, ref.particles.x), 1e-11 * scale);
    EXPECT_LE(verlet_split::max_difference(sim.scene().particles.v, ref.particles.v), 1e-9);
    EXPECT_NE(sim.scene().particles.x, s.particles.x);  // it moved
  }
}

// One evaluation of the position forces (planes, the repulsion) per step, after
// the first, and of the velocity forces (damping) twice per step. (The repulsion's
// neighbour list is checked once per evaluation, timed apart.)
TEST(VerletSplit, EvaluatesThePositionForcesOncePerStep) {
  using namespace psys;
  Simulation sim(make_gas(600), verlet_split::verlet_options());
  Profiler prof;
  sim.set_profiler(&prof);
  const int steps = 25;
  for (int k = 0; k < steps; ++k) ASSERT_TRUE(sim.step());
  EXPECT_EQ(prof.calls(Phase::force_plane), steps + 1);
  EXPECT_EQ(prof.calls(Phase::force_repulsion), steps + 1);
  EXPECT_EQ(prof.calls(Phase::neighbour_check), steps + 1);
  EXPECT_EQ(prof.calls(Phase::force_damping), 2 * steps);
}

// Springs read velocities (their damping) and are evaluated whole in the velocity
// part, twice per step like a textbook Verlet; the triangles once. (An element
// kind has two timed pieces per evaluation: its elements, then the gather.)
TEST(VerletSplit, SpringsAreEvaluatedWholeWithTheVelocityForces) {
  using namespace psys;
  Scene jelly = make_jelly(400);
  ASSERT_TRUE(jelly.toggles.area);
  Simulation sim(jelly, verlet_split::verlet_options());
  Profiler prof;
  sim.set_profiler(&prof);
  const int steps = 20;
  for (int k = 0; k < steps; ++k) ASSERT_TRUE(sim.step());
  EXPECT_EQ(prof.calls(Phase::force_area), 2 * (steps + 1));
  EXPECT_EQ(prof.calls(Phase::force_spring), 2 * 2 * steps);
}

// The cache serves only the state it was computed at: positions written between
// steps (as Python's sim.x allows, bypassing mutable_scene) and parameters edited
// through mutable_scene give the step a fresh simulation from that state takes.
TEST(VerletSplit, EditsBetweenStepsAreNotServedFromTheCache) {
  using namespace psys;
  Scene start = make_gas(400);
  // Nothing in gas depends on t, and with no skin the neighbour list is rebuilt at
  // every evaluation (no history): the two runs differ only in what Verlet cached.
  start.params.repulsion_skin = 0.0;
  for (int edit = 0; edit < 2; ++edit) {
    SCOPED_TRACE(edit == 0 ? "positions written directly" : "a parameter through mutable_scene");
    Simulation sim(start, verlet_split::verlet_options());
    for (int k = 0; k < 10; ++k) ASSERT_TRUE(sim.step());
    if (edit == 0)
      const_cast<Scene&>(sim.scene()).particles.x[7] += Vec2(0.01, -0.02);
    else
      sim.mutable_scene().params.repulsion_strength *= 1.5;
    Scene now = sim.scene();
    ASSERT_TRUE(sim.step());
    Simulation fresh(now, verlet_split::verlet_options());
    ASSERT_TRUE(fresh.step());
    EXPECT_EQ(sim.scene().particles.x, fresh.scene().particles.x);
    EXPECT_EQ(sim.scene().particles.v, fresh.scene().particles.v);
  }
}

// The integrators table says what each method is and does: its name reads back,
// its factory makes it, the implicit ones solve, and it evaluates the position
// forces (the repulsion's) as often a step as it says (one more in all for a
// method that keeps the end's evaluation for the next step, Verlet).
TEST(IntegratorTable, EachRowIsWhatItsMethodDoes) {
  using namespace psys;
  ASSERT_EQ(integrators().size(), std::size(kAllIntegrators));
  for (const IntegratorInfo& info : integrators()) {
    SCOPED_TRACE(std::string(info.name));
    EXPECT_EQ(&integrator_info(info.kind), &info);
    EXPECT_EQ(to_string(info.kind), info.name);
    EXPECT_EQ(parse_integrator(info.name), info.kind);
    EXPECT_EQ(order_of_accuracy(info.kind), info.order);
    EXPECT_FALSE(info.title.empty());
    EXPECT_FALSE(info.help.empty());
    EXPECT_EQ(info.help.find('\n'), std::string_view::npos);
    const std::unique_ptr<Integrator> made = make_integrator(info.kind);
    ASSERT_NE(made, nullptr);
    EXPECT_EQ(made->kind(), info.kind);
    EXPECT_EQ(made->last_solve() != nullptr, info.implicit);

    SimulationOptions o = verlet_split::verlet_options();
    o.integrator = info.kind;
    o.implicit.newton_iterations = 1;  // the linearised step alone: no Newton iterations
    Simulation sim(make_gas(600), o);
    Profiler prof;
    sim.set_profiler(&prof);
    const int steps = 10;
    for (int k = 0; k < steps; ++k) ASSERT_TRUE(sim.step());
    EXPECT_GE(prof.calls(Phase::force_repulsion), info.force_evaluations * steps);
    EXPECT_LE(prof.calls(Phase::force_repulsion), info.force_evaluations * steps + 1);
  }
  EXPECT_THROW(integrator_info(IntegratorKind(-1)), std::invalid_argument);
  EXPECT_EQ(to_string(IntegratorKind(99)), "?");
  EXPECT_EQ(make_integrator(IntegratorKind(99)), nullptr);
}
