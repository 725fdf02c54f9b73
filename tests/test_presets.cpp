// The presets: the six course scenes (exact geometry as docs/presets.md states it), and the sized jelly, gas
// and bodies.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "psys/presets.hpp"
#include "psys/simulation.hpp"
#include "test_draws.hpp"

namespace psys {
namespace {

TEST(Presets, TheSixCourseScenesExistAndRunWithEveryIntegrator) {
  int course = 0;
  for (const auto& info : presets()) {
    if (info.sized) continue;
    ++course;
    for (IntegratorKind kind : kAllIntegrators) {
      SCOPED_TRACE(std::string(info.name) + " " + std::string(to_string(kind)));
      auto scene = make_preset(info.name);
      ASSERT_TRUE(scene.has_value());
      EXPECT_EQ(scene->name, info.name);
      EXPECT_EQ(scene->planes.size(), 4);  // the box walls
      Simulation sim(std::move(*scene), {kind});
      for (int k = 0; k < 500; ++k) ASSERT_TRUE(sim.step()) << "step " << k;
      EXPECT_TRUE(std::isfinite(sim.energy().total()));
    }
  }
  EXPECT_EQ(course, 6);
  EXPECT_FALSE(make_preset("nonexistent").has_value());
  EXPECT_THROW(make_preset("octagon", {.n = 100}), std::invalid_argument);
  EXPECT_THROW(make_preset("jelly", {.n = 1}), std::invalid_argument);
}

// Every preset runs at its defaults. Each preset at its
// default size, and each sized one at n = 20000, runs 1 s of simulated time
// (psys run PRESET --duration 1) with the integrator a run told none gets
// (resolve_integrator: the scene's, else the default) without blowing up: the
// energy stays finite and does not grow (the scenes are damped), and the
// particles move. Symplectic Euler blows up the jelly within 22 steps at h =
// 0.001; the jelly recommends implicit Euler.
struct DefaultRun {
  std::string_view preset;
  std::optional<Index> n;
};
std::string default_run_name(const testing::TestParamInfo<DefaultRun>& info) {
  return std::string(info.param.preset) + (info.param.n ? "_n" + std::to_string(*info.param.n) : "");
}
void PrintTo(const DefaultRun& r, std::ostream* os) {  // short ctest names
  *os << r.preset << (r.n ? " --n " + std::to_string(*r.n) : "");
}
std::vector<DefaultRun> default_runs() {
  std::vector<DefaultRun> runs;
  for (const PresetInfo& p : presets()) runs.push_back({p.name, std::nullopt});
  for (const PresetInfo& p : presets())
    if (p.sized) runs.push_back({p.name, Index(20'000)});
  return runs;
}

class PresetAtItsDefaults : public testing::TestWithParam<DefaultRun> {};

TEST_P(PresetAtItsDefaults, RunsOneSecondWithItsIntegratorWithoutBlowingUp) {
  const DefaultRun& run = GetParam();
#ifdef PSYS_SANITIZED
  if (run.n) GTEST_SKIP() << "sanitizer build: the 20000-particle runs are the release suite's";
#endif
  Scene scene = *make_preset(run.preset, {.n = run.n});
  const IntegratorChoice choice = resolve_integrator(std::nullopt, scene);
  if (run.preset == "jelly") {
    EXPECT_EQ(choice.kind, IntegratorKind::implicit_euler);
    EXPECT_EQ(choice.source, IntegratorSource::scene);
  } else {
    EXPECT_EQ(choice.kind, kDefaultIntegrator);
    EXPECT_EQ(choice.source, IntegratorSource::default_integrator);
  }
  const std::vector<Vec2> x0 = scene.particles.x;
  const auto steps = std::llround(1.0 / scene.params.time_step);  // as psys run --duration 1
  SimulationOptions o;
  o.integrator = choice.kind;
  o.keep_last_good = false;  // nothing to roll back to: a blow-up fails the test
  Simulation sim(std::move(scene), o);
  const double E0 = sim.energy().total();
  for (std::int64_t k = 0; k < steps; ++k)
    ASSERT_TRUE(sim.step()) << to_string(choice.kind) << ": " << describe(*sim.blow_up());
  EXPECT_EQ(sim.steps_taken(), steps);
  const double E1 = sim.energy().total();
  ASSERT_TRUE(std::isfinite(E1));
  EXPECT_LE(E1, E0 + 1e-6 * std::max(1.0, std::abs(E0))) << "the energy grew: " << E0 << " -> " << E1;
  // Moved: the particle that moved most went a visible distance (ids: the arrays may be reordered).
  const Particles& p = sim.scene().particles;
  double moved = 0.0;
  for (Index i = 0; i < p.size(); ++i) moved = std::max(moved, (p.x[i] - x0[std::size_t(p.id[i])]).norm());
  EXPECT_GT(moved, 0.01);
}

INSTANTIATE_TEST_SUITE_P(EveryPreset, PresetAtItsDefaults, testing::ValuesIn(default_runs()), default_run_name);

TEST(Presets, JellyLayout) {
  const Scene s = make_jelly(100);
  const Index side = 10;
  ASSERT_EQ(s.particles.size(), side * side);
  EXPECT_EQ(s.springs.size(), 2 * side * (side - 1) + 2 * (side - 1) * (side - 1));
  EXPECT_EQ(s.triangles.size(), 2 * (side - 1) * (side - 1));
  EXPECT_EQ(s.particles.x.front(), Vec2(-0.4, -0.4));
  EXPECT_NEAR((s.particles.x.back() - Vec2(0.4, 0.4)).norm(), 0.0, 1e-12);
  double mass = 0;
  for (double m : s.particles.mass) mass += m;
  EXPECT_NEAR(mass, 1.0, 1e-12);
  for (double a : s.triangles.rest_area) EXPECT_GT(a, 0.0);
  EXPECT_TRUE(s.toggles.area);
  EXPECT_EQ(make_preset("jelly", {.n = 50'000})->particles.size(), 224 * 224);
}

TEST(Presets, JellyFallsAndSettlesOnTheFloorWithTheImplicitStep) {
  // A 10 x 10 jelly under the sanitizers: it falls, bounces and settles as the 20 x 20 one.
  const Index n = psys::test::under_sanitizers<Index>(100, 400);
  Simulation sim(*make_preset("jelly", {.n = n}), {IntegratorKind::implicit_euler});
  const double E0 = sim.energy().total();
  for (int k = 0; k < 1500; ++k) ASSERT_TRUE(sim.step()) << k;
  double lowest = 1e9;
  for (const Vec2& x : sim.scene().particles.x) lowest = std::min(lowest, x.y());
  EXPECT_NEAR(lowest, -1.0 + sim.scene().params.particle_radius, 0.01);  // resting on the floor
  EXPECT_LT(sim.energy().total(), E0);
}

TEST(Presets, CourseDefaults) {
  const Scene s = *make_preset("single");
  EXPECT_EQ(s.params.time_step, 0.001);
  EXPECT_EQ(s.params.particle_radius, 0.03);
  EXPECT_EQ(s.params.particle_mass, 0.1);
  EXPECT_EQ(s.params.viscous_damping, 0.1);
  EXPECT_EQ(s.params.collision_stiffness, 1000);
  EXPECT_EQ(s.params.spring_stiffness, 1000);
  EXPECT_EQ(s.params.spring_damping, 1.0);
  EXPECT_EQ(s.params.area_stiffness, 100000);
  EXPECT_EQ(s.params.center_strength, 20);
  EXPECT_EQ(s.params.gravity, 9.81);
  EXPECT_EQ(s.params.restitution, 1.0);
  EXPECT_EQ(s.particles.x[0], Vec2(-0.5, -0.5));
  EXPECT_EQ(s.particles.v[0], Vec2(14, -2));
  // Walls of the box [-1, 1]^2: every wall's normal points inside.
  for (Index q = 0; q < s.planes.size(); ++q)
    EXPECT_DOUBLE_EQ(s.planes.normal[q].dot(Vec2::Zero()) + s.planes.offset[q], 1.0);
}

TEST(Presets, Geometry) {
  using std::numbers::pi;
  const Scene circle = *make_preset("circle");
  ASSERT_EQ(circle.particles.size(), 100);
  for (int i = 0; i < 100; ++i) {
    const double t = i * pi / 50;
    EXPECT_NEAR((circle.particles.x[i] - 0.9 * Vec2(std::cos(t), std::sin(t))).norm(), 0, 1e-15);
    EXPECT_NEAR((circle.particles.v[i] - Vec2(-std::sin(t), std::cos(t))).norm(), 0, 1e-15);
  }
  EXPECT_EQ(circle.toggles.external, ExternalForce::center);

  const Scene chain = *make_preset("chain");
  ASSERT_EQ(chain.particles.size(), 10);
  EXPECT_EQ(chain.springs.size(), 9);
  EXPECT_TRUE(chain.particles.locked[0]);
  for (int i = 1; i < 10; ++i) EXPECT_FALSE(chain.particles.locked[i]);
  EXPECT_EQ(chain.particles.x[3], Vec2(0.1 * 3, 0.8));

  const Scene tri = *make_preset("triangle");
  ASSERT_EQ(tri.particles.size(), 3);
  EXPECT_EQ(tri.springs.size(), 3);
  EXPECT_EQ(tri.triangles.size(), 1);
  EXPECT_EQ(tri.particles.x[1], Vec2(0, 0.6));

  const Scene oct = *make_preset("octagon");
  ASSERT_EQ(oct.particles.size(), 9);
  EXPECT_EQ(oct.springs.size(), 16);
  EXPECT_EQ(oct.triangles.size(), 8);
  EXPECT_EQ(oct.particles.x[8], Vec2(-0.5, -0.5));
  for (int i = 0; i < 9; ++i) EXPECT_EQ(oct.particles.v[i], Vec2(5, 5));
  for (int i = 0; i < 8; ++i) {
    EXPECT_NEAR((oct.particles.x[i] - oct.particles.x[8]).norm(), 0.2, 1e-15);
    EXPECT_GT(oct.triangles.rest_area[i], 0);  // counter-clockwise
  }
  EXPECT_TRUE(oct.toggles.area);
  EXPECT_EQ(oct.toggles.external, ExternalForce::gravity);
  EXPECT_EQ(oct.toggles.collisions, CollisionMode::force);

  const Scene origin = *make_preset("origin");
  ASSERT_EQ(origin.particles.size(), 1);
  EXPECT_EQ(origin.particles.x[0], Vec2::Zero());
  EXPECT_EQ(origin.particles.v[0], Vec2::Zero());
}

TEST(Presets, OctagonStaysInTheBox) {
  Simulation sim(*make_preset("octagon"), {IntegratorKind::verlet});
  for (int k = 0; k < 5000; ++k) ASSERT_TRUE(sim.step());
  for (const Vec2& x : sim.scene().particles.x) {
    EXPECT_LT(std::abs(x.x()), 1.05);
    EXPECT_LT(std::abs(x.y()), 1.05);
  }
}

}  // namespace
}  // namespace psys

namespace psys {
namespace {

// Nearest-neighbour distances (brute force; small scenes only).
std::vector<double> nearest_neighbour_distances(const std::vector<Vec2>& x) {
  std::vector<double> d(x.size(), std::numeric_limits<double>::infinity());
  for (std::size_t i = 0; i < x.size(); ++i)
    for (std::size_t j = 0; j < x.size(); ++j)
      if (i != j) d[i] = std::min(d[i], (x[i] - x[j]).norm());
  return d;
}

struct Spread {
  double mean, cv, min_over_mean;
};
Spread spread(const std::vector<Vec2>& x) {
  const auto d = nearest_neighbour_distances(x);
  double mean = 0, var = 0;
  for (double v : d) mean += v / double(d.size());
  for (double v : d) var += (v - mean) * (v - mean) / double(d.size());
  return {mean, std::sqrt(var) / mean, *std::min_element(d.begin(), d.end()) / mean};
}

TEST(Presets, GasLayout) {
  for (Index n : {30, 100, 250, 10000}) {
    const Scene s = make_gas(n);
    ASSERT_EQ(s.particles.size(), n);
    EXPECT_TRUE(s.toggles.repulsion);
    EXPECT_EQ(s.toggles.external, ExternalForce::none);
    for (const Vec2& x : s.particles.x) EXPECT_LT(x.lpNorm<Eigen::Infinity>(), 0.95 + 1e-12);
    // About 15 neighbours within R on average (the lattice's density, minus the edges).
    const double R = s.params.repulsion_radius;
    std::int64_t pairs = 0;
    for (Index i = 0; i < n; ++i)
      for (Index j = i + 1; j < n; ++j) pairs += (s.particles.x[i] - s.particles.x[j]).norm() < R;
    const double neighbours = 2.0 * double(pairs) / double(n);
    if (n >= 10000) {
      EXPECT_NEAR(neighbours, 15.0, 2.0) << n;
    }
    EXPECT_GT(neighbours, 5.0) << n;
  }
  // The same numbers everywhere: the jitter is not from the standard distributions.
  EXPECT_EQ(make_gas(100).particles.x, make_gas(100).particles.x);
}

// The report ran the repulsion on 30, 100 and 250 particles and saw them settle
// into an even spread: the jittered start's uneven spacing evens out.
TEST(Presets, GasSettlesIntoAnEvenSpread) {
  for (Index n : {30, 100, 250}) {
    SCOPED_TRACE(n);
    Simulation sim(make_gas(n), {IntegratorKind::symplectic_euler});
    const Spread before = spread(sim.scene().particles.x);
    for (int k = 0; k < 10000; ++k) ASSERT_TRUE(sim.step()) << "step " << k;
    const Spread after = spread(sim.scene().particles.x);
    const EnergyBreakdown e = sim.energy();
    EXPECT_LT(e.kinetic, 1e-3 * e.potential_total());  // at rest
    EXPECT_LT(after.cv, 0.1);                          // even spacing (the start has 0.14-0.21)
    EXPECT_LT(after.cv, 0.5 * before.cv);
    EXPECT_GT(after.min_over_mean, 0.8);       // nobody crowded (the start has 0.7)
    EXPECT_GT(after.mean, 1.2 * before.mean);  // spread out to fill the box
    for (const Vec2& x : sim.scene().particles.x) EXPECT_LT(x.lpNorm<Eigen::Infinity>(), 1.0);
  }
}

TEST(Presets, BodiesLayout) {
  const Scene s = make_bodies(900);
  ASSERT_EQ(s.particles.size(), 900);
  EXPECT_EQ(s.springs.size(), 16 * 100);
  EXPECT_EQ(s.triangles.size(), 8 * 100);
  EXPECT_TRUE(s.toggles.repulsion && s.toggles.area);
  // No body pushes on itself at rest: R is shorter than every spring.
  for (double L : s.springs.rest) EXPECT_GT(L, s.params.repulsion_radius);
  // ... and no two bodies start within reach of each other.
  for (Index i = 0; i < s.particles.size(); ++i)
    for (Index j = i + 1; j < s.particles.size(); ++j)
      if (i / 9 != j / 9) {
        EXPECT_GT((s.particles.x[i] - s.particles.x[j]).norm(), s.params.repulsion_radius);
      }
}

// The bodies fall, collide through the repulsion and pile up on the floor without
// passing through one another or losing their shape.
TEST(Presets, BodiesPileUpWithoutInterpenetrating) {
  // 50 bodies under the sanitizers: they pile up in fewer, larger rows.
  const Scene start = make_bodies(psys::test::under_sanitizers<Index>(450, kDefaultBodiesParticles));
  const double r = (start.particles.x[0] - start.particles.x[8]).norm();
  Simulation sim(Scene(start), {IntegratorKind::symplectic_euler});
  const auto steps = std::int64_t(std::ceil(3.0 / start.params.time_step));
  for (std::int64_t k = 0; k < steps; ++k) ASSERT_TRUE(sim.step()) << "step " << k;
  // Compare by id: the simulation reorders its arrays.
  const auto& p = sim.scene().particles;
  std::vector<Vec2> x(p.x.size());
  for (Index i = 0; i < p.size(); ++i) x[p.id[i]] = p.x[i];
  const Index bodies = p.size() / 9;
  double lowest = 1.0;
  for (Index a = 0; a < bodies; ++a) {
    lowest = std::min(lowest, x[9 * a + 8].y());
    double area = 0;
    for (int k = 0; k < 8; ++k)
      area += 0.5 * (x[9 * a + k].x() * x[9 * a + (k + 1) % 8].y() - x[9 * a + (k + 1) % 8].x() * x[9 * a + k].y());
    EXPECT_NEAR(area, 2.0 * std::sqrt(2.0) * r * r, 0.15 * 2.0 * std::sqrt(2.0) * r * r) << "body " << a;
    for (Index b = a + 1; b < bodies; ++b)
      EXPECT_GT((x[9 * a + 8] - x[9 * b + 8]).norm(), 1.5 * r) << "bodies " << a << " and " << b << " overlap";
  }
  EXPECT_LT(lowest, -1.0 + 1.5 * r);  // they reached the floor
  EXPECT_LT(sim.energy().kinetic, 0.01);
  EXPECT_GT(sim.reorders(), 0);
}

}  // namespace
}  // namespace psys
