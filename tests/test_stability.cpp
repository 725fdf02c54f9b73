// The stability study (stability.hpp): its bisection finds the known limits of an
// undamped spring oscillator, and on the octagon it orders the integrators as the
// report does.
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>

#include "psys/presets.hpp"
#include "psys/stability.hpp"
#include "test_draws.hpp"
#include "test_scenes.hpp"

namespace {

using namespace psys;

// Explicit Euler multiplies the oscillator's energy by exactly 1 + (omega h)^2 per
// step, so with "energy at most (1 + g) E0" over N = round(T / h) steps the limit
// solves N ln(1 + (omega h)^2) = ln(1 + g): found here by bisection on that formula.
double explicit_euler_limit(double omega, double T, double g) {
  auto grows_too_much = [&](double h) {
    return double(std::llround(T / h)) * std::log1p(omega * omega * h * h) > std::log1p(g);
  };
  double lo = 1e-7, hi = 1.0 / omega;
  for (int i = 0; i < 200; ++i) {
    const double mid = std::sqrt(lo * hi);
    (grows_too_much(mid) ? hi : lo) = mid;
  }
  return lo;
}

TEST(Stability, ExplicitEulerLimitOnTheOscillator) {
  const test::Oscillator osc;  // omega = 10 rad/s
  StabilityCriterion c;
  c.duration = 2.0;
  c.max_growth = c.end_growth = 1.0;  // the energy may double
  const StabilityLimit L = find_stability_limit(osc.scene(0.001), IntegratorKind::explicit_euler, 1e-5, 0.1, c, 1.002);
  ASSERT_EQ(L.bracket, StabilityLimit::Bracket::found);
  const double expected = explicit_euler_limit(osc.omega(), c.duration, 1.0);
  std::printf("[ limit    ] explicit Euler: found %.6g s, analytic %.6g s\n", L.stable_h, expected);
  EXPECT_NEAR(L.stable_h / expected, 1.0, 0.01);  // measured 0.2%
}

// Velocity Verlet on x'' = -omega^2 x is stable exactly for omega h < 2; started at
// rest at the turning point, its sampled energy stays at or below E0 while stable
// and grows geometrically beyond (|lambda| > 1), so any growth bound finds 2 / omega.
TEST(Stability, VerletLimitIsTwoOverOmega) {
  const test::Oscillator osc;
  StabilityCriterion c;
  c.duration = 20.0;
  c.max_growth = c.end_growth = 1.0;
  const StabilityLimit L = find_stability_limit(osc.scene(0.001), IntegratorKind::verlet, 1e-3, 1.0, c, 1.002);
  ASSERT_EQ(L.bracket, StabilityLimit::Bracket::found);
  std::printf("[ limit    ] Verlet: found %.6g s, analytic 2/omega = %.6g s\n", L.stable_h, 2.0 / osc.omega());
  EXPECT_NEAR(L.stable_h * osc.omega() / 2.0, 1.0, 0.01);  // measured 0.1%
  // Far inside the limit the energy oscillates by (omega h)^2 / 4 at most, below E0.
  const StabilityRun inside = run_for_stability(osc.scene(0.001), IntegratorKind::verlet, 0.05, c);
  EXPECT_TRUE(inside.stable) << inside.why;
  EXPECT_LE(inside.E_max, inside.E0 * (1 + 1e-12));
}

TEST(Stability, BracketsAtTheEndsOfTheRange) {
  const test::Oscillator osc;
  StabilityCriterion c;
  c.duration = 2.0;
  c.max_growth = c.end_growth = 1.0;
  // Implicit Euler is stable at any step: the limit lies above the range.
  const StabilityLimit top = find_stability_limit(osc.scene(0.001), IntegratorKind::implicit_euler, 1e-3, 0.5, c);
  EXPECT_EQ(top.bracket, StabilityLimit::Bracket::stable_at_top);
  EXPECT_EQ(top.stable_h, 0.5);
  EXPECT_EQ(top.runs, 1);
  // Explicit Euler above its limit everywhere in the range.
  const StabilityLimit bottom = find_stability_limit(osc.scene(0.001), IntegratorKind::explicit_euler, 0.01, 0.1, c);
  EXPECT_EQ(bottom.bracket, StabilityLimit::Bracket::unstable_at_bottom);
  EXPECT_EQ(bottom.unstable_h, 0.01);
  EXPECT_FALSE(bottom.at_unstable.why.empty());
}

TEST(Stability, EnergyIsRecordedEveryStep) {
  const test::Oscillator osc;
  StabilityCriterion c;
  c.duration = 0.5;
  const StabilityRun r = run_for_stability(osc.scene(0.001), IntegratorKind::verlet, 0.01, c, {}, true);
  ASSERT_EQ(r.energy.size(), 50u);
  EXPECT_NEAR(r.energy.back().first, 0.5, 1e-12);
  // Verlet's sampled energy on the oscillator started at rest: E0 (1 - (omega h)^2 / 4) <= E <= E0.
  for (const auto& [t, E] : r.energy) {
    EXPECT_LE(E, r.E0 * (1 + 1e-12)) << t;
    EXPECT_GE(E, r.E0 * (1 - 0.25 * 0.01 - 1e-12)) << t;  // omega h = 0.1
  }
}

TEST(Stability, BadRangesAreRefused) {
  const test::Oscillator osc;
  const StabilityCriterion c;
  const Scene s = osc.scene(0.001);
  EXPECT_THROW(find_stability_limit(s, IntegratorKind::verlet, 0.0, 0.1, c), std::invalid_argument);
  EXPECT_THROW(find_stability_limit(s, IntegratorKind::verlet, 0.1, 0.01, c), std::invalid_argument);
  EXPECT_THROW(find_stability_limit(s, IntegratorKind::verlet, 0.01, 0.1, c, 1.0), std::invalid_argument);
  EXPECT_THROW(run_for_stability(s, IntegratorKind::verlet, 0.0, c), std::invalid_argument);
}

// The report's ordering on its octagon (gravity, force collisions, area forces):
// explicit Euler worst, then midpoint, Verlet best of the explicit methods, and
// implicit Euler stable at steps many times larger.
TEST(Stability, OctagonOrdersTheIntegratorsAsTheReport) {
  const Scene octagon = *make_preset("octagon");
  const StabilityCriterion c;  // the defaults: the command's and the README's table
  // The search's first stable run lasts 2 s at its lowest step: 200000 steps at
  // 1e-5 s. Under the sanitizers it starts at 1e-4 s, still 6x below the smallest
  // limit (explicit Euler's, 6e-4 s).
  const double lo = psys::test::under_sanitizers(1e-4, 1e-5);
  auto limit = [&](IntegratorKind k) {
    const StabilityLimit L = find_stability_limit(octagon, k, lo, 1.0, c, 1.01);
    EXPECT_NE(L.bracket, StabilityLimit::Bracket::unstable_at_bottom) << to_string(k);
    return L.stable_h;
  };
  const double euler = limit(IntegratorKind::explicit_euler), midpoint = limit(IntegratorKind::midpoint),
               verlet = limit(IntegratorKind::verlet), implicit = limit(IntegratorKind::implicit_euler);
  std::printf("[ octagon  ] largest stable dt: euler %.3g, midpoint %.3g, verlet %.3g, implicit-euler %.3g\n", euler,
              midpoint, verlet, implicit);
  EXPECT_LT(euler, midpoint);
  EXPECT_LT(midpoint, verlet);
  EXPECT_GT(implicit, 10.0 * verlet);
}

}  // namespace
