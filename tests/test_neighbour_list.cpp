// The repulsion's neighbour list (engine/src/forces/neighbour_list.hpp):
//
// NeighbourListOracle: over multi-step runs (gas, bodies, particles that move
//   nearly skin R / 2 a step), the forces over the list equal the all-pairs
//   oracle's at every step, while lists are reused (the test is not vacuous), and
//   a pair that comes within R between rebuilds is felt.
// NeighbourListDeterminism: runs with lists that last are bit-identical on 1 and 2
//   threads and on the serial path.
// NeighbourListRebuild: what rebuilds the list (a displacement of skin R / 2, a
//   reorder, a change of R or of the skin, a topology change, a restore, a write to
//   the positions) and what does not; skin 0 rebuilds at every evaluation.
// NeighbourListCounters: the profiler's neighbour_list phase and the simulation's
//   list summary count the builds.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "forces/neighbour_list.hpp"
#include "forces/repulsion.hpp"
#include "psys/checkpoint.hpp"
#include "psys/grid.hpp"
#include "psys/presets.hpp"
#include "psys/profile.hpp"
#include "psys/simulation.hpp"
#include "test_arena.hpp"
#include "test_draws.hpp"

namespace {

using psys::test::kRepulsion;
using psys::test::same_bits;

using namespace psys;
using test_support::in_arena;

double max_norm(const std::vector<Vec2>& a) {
  double m = 0.0;
  for (const Vec2& v : a) m = std::max(m, v.norm());
  return m;
}
double max_diff(const std::vector<Vec2>& a, const std::vector<Vec2>& b) {
  double m = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) m = std::max(m, (a[i] - b[i]).norm());
  return m;
}

// The repulsion of fs at x against the all-pairs oracle, to round-off.
void expect_oracle_forces(ForceSystem& fs, const std::vector<Vec2>& x, const std::string& what) {
  const Scene& sc = fs.scene();
  const std::vector<Vec2> v(x.size(), Vec2::Zero());
  const ForceState s{0.0, x, v};
  std::vector<Vec2> f(x.size(), Vec2(3.0, 3.0)), ref(x.size(), Vec2::Zero());
  fs.forces(s, f, kRepulsion);
  repulsion::add_forces_all_pairs(sc, s, 0, Index(x.size()), ref.data());
  const double scale = max_norm(ref);  // 0: no pair within R (bodies apart), then f must be 0 too
  EXPECT_LE(max_diff(f, ref), 1e-12 * scale) << what;
}

// Random particles in [-half, half]^2 with the repulsion only, speeds of `speed`.
Scene random_gas(Index n, double half, double R, double speed, std::uint64_t seed) {
  std::mt19937_64 g(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Scene s;
  s.name = "random gas";
  s.params.repulsion_radius = R;
  s.params.repulsion_strength = 1e-3;
  s.params.viscous_damping = 0.0;
  s.toggles.external = ExternalForce::none;
  s.toggles.collisions = CollisionMode::none;
  s.toggles.repulsion = true;
  for (Index i = 0; i < n; ++i) {
    const Vec2 x(half * u(g), half * u(g));
    Vec2 d(u(g), u(g));
    d /= std::max(d.norm(), 1e-3);
    s.particles.add(x, speed * d, 0.1, 0.01, false);
  }
  return s;
}

// Steps `sim` and checks, after every step, a separate force system that follows
// the trajectory against the oracle; returns that system's list builds.
std::int64_t follow(Simulation& sim, int steps, const std::string& what) {
  Scene copy = sim.scene();
  ForceSystem fs(copy, Execution::always_parallel());
  for (int k = 0; k < steps; ++k) {
    EXPECT_TRUE(sim.step()) << what << ": step " << k;
    copy.particles.x = sim.scene().particles.x;  // reorders too: the list checks positions by index
    expect_oracle_forces(fs, copy.particles.x, what + ", after step " + std::to_string(k + 1));
    if (testing::Test::HasFailure()) break;
  }
  return fs.neighbour_list_builds();
}

TEST(NeighbourListOracle, GasEveryStep) {
  // Half the gas under the sanitizers: the oracle costs n^2 a step.
  const Index n = psys::test::under_sanitizers<Index>(1000, 2000);
  Simulation sim(make_gas(n), SimulationOptions{.threads = 2});
  const std::int64_t builds = follow(sim, 150, "gas " + std::to_string(n));
  EXPECT_LT(builds, 40) << "lists are not reused";
  EXPECT_LT(sim.neighbour_lists().builds, 40);
  EXPECT_GE(sim.neighbour_lists().builds, 2);  // the start and the reorder at 100
}

TEST(NeighbourListOracle, BodiesEveryStep) {
  // Half the bodies under the sanitizers: the oracle costs n^2 a step.
  const Index n = psys::test::under_sanitizers<Index>(450, 900);
  Simulation sim(make_bodies(n), SimulationOptions{.threads = 2});
  const std::int64_t builds = follow(sim, 300, "bodies " + std::to_string(n));
  EXPECT_LT(builds, 150) << "lists are not reused";
  EXPECT_GT(builds, 3);
  // Bodies in contact: the pairs within R are not vacuous.
  std::vector<Vec2> f(sim.scene().particles.x.size());
  Scene copy = sim.scene();
  ForceSystem fs(copy);
  fs.forces(ForceState{0.0, copy.particles.x, copy.particles.v}, f, kRepulsion);
  EXPECT_GT(max_norm(f), 0.0);
}

TEST(NeighbourListOracle, FastParticlesEveryStep) {
  // Each particle moves 0.45 skin R / 2 a step: lists last a step or two, pairs
  // cross R between rebuilds. One particle moves more than skin R / 2 in one step.
  const double R = 0.05, h = 1e-3;
  Scene s = random_gas(2000, 1.0, R, 0.45 * 0.5 * Parameters{}.repulsion_skin * R / h, 7);
  s.params.time_step = h;
  s.particles.v[5] = Vec2(1.2 * 0.5 * s.params.repulsion_skin * R / h, 0.0);
  Simulation sim(s, SimulationOptions{.integrator = IntegratorKind::symplectic_euler, .threads = 2});
  const int steps = psys::test::under_sanitizers(30, 60);
  const std::int64_t builds = follow(sim, steps, "fast particles");
  EXPECT_GE(builds, steps);  // particle 5 alone forces a rebuild at every step
  EXPECT_GE(sim.neighbour_lists().builds, steps);
}

TEST(NeighbourListOracle, PairEnteringRBetweenRebuildsIsFelt) {
  // A pair at R + 0.8 skin R closes by 0.9 skin R in one move of 0.45 skin R each:
  // no rebuild, and it is now within R: the list must hold it.
  const double R = 0.1;
  const double skin = Parameters{}.repulsion_skin;
  std::vector<Vec2> x = {Vec2(0.0, 0.0), Vec2(R + 0.8 * skin * R, 0.0), Vec2(1.0, 1.0), Vec2(1.0, 1.0 + 0.5 * R)};
  Scene s = random_gas(0, 1.0, R, 0.0, 1);
  for (const Vec2& p : x) s.particles.add(p, Vec2::Zero(), 0.1, 0.01, false);
  ForceSystem fs(s);
  expect_oracle_forces(fs, x, "at the build");
  EXPECT_EQ(fs.neighbour_list_builds(), 1);
  x[0].x() += 0.45 * skin * R;
  x[1].x() -= 0.45 * skin * R;
  expect_oracle_forces(fs, x, "after the approach");
  EXPECT_EQ(fs.neighbour_list_builds(), 1) << "the list should have been reused";
  std::vector<Vec2> f(x.size());
  const std::vector<Vec2> v(x.size(), Vec2::Zero());
  fs.forces(ForceState{0.0, x, v}, f, kRepulsion);
  EXPECT_LT(f[0].x(), 0.0) << "the pair within R exerts no force";
}

TEST(NeighbourListDeterminism, OneAndTwoThreadsAndSerial) {
  // Half the steps under the sanitizers, past the reorder at 40; a list lasts more
  // than two steps on average either way.
  const int steps = psys::test::under_sanitizers(45, 90);
  for (IntegratorKind k : {IntegratorKind::symplectic_euler, IntegratorKind::verlet, IntegratorKind::implicit_euler}) {
    auto run = [&](int threads, Execution ex) {
      Scene s = make_gas(2000);
      Simulation sim(s, SimulationOptions{.integrator = k, .threads = threads, .execution = ex, .reorder_every = 40});
      for (int i = 0; i < steps; ++i) EXPECT_TRUE(sim.step());
      EXPECT_LT(sim.neighbour_lists().builds, steps / 2);
      return std::pair(sim.scene().particles.x, sim.scene().particles.v);
    };
    const auto one = run(1, Execution::always_parallel());
    const auto two = run(2, Execution::always_parallel());
    const auto serial = run(2, Execution{});
    EXPECT_TRUE(same_bits(one.first, two.first) && same_bits(one.second, two.second)) << to_string(k);
    EXPECT_TRUE(same_bits(one.first, serial.first) && same_bits(one.second, serial.second)) << to_string(k);
  }
}

// --- rebuild triggers -------------------------------------------------------------------

struct Probe {
  Scene scene;
  std::vector<Vec2> x;
  explicit Probe(double R = 0.05) : scene(random_gas(1500, 1.0, R, 0.0, 3)), x(scene.particles.x) {}
  std::int64_t evaluate(ForceSystem& fs) {
    expect_oracle_forces(fs, x, "probe");
    return fs.neighbour_list_builds();
  }
};

TEST(NeighbourListRebuild, DisplacementOfHalfTheSkin) {
  Probe p;
  const double d = 0.5 * p.scene.params.repulsion_skin * p.scene.params.repulsion_radius;
  for (const auto& ex : {Execution{}, Execution::always_parallel()})
    in_arena(2, [&] {
      ForceSystem fs(p.scene, ex);
      p.x = p.scene.particles.x;
      EXPECT_EQ(p.evaluate(fs), 1);
      p.x[700].x() += 0.99 * d;  // just within: kept
      EXPECT_EQ(p.evaluate(fs), 1);
      p.x[700].x() += 0.02 * d;  // beyond: rebuilt
      EXPECT_EQ(p.evaluate(fs), 2);
      p.x[3].y() -= 0.6 * d;  // measured from the new build
      EXPECT_EQ(p.evaluate(fs), 2);
      p.x[3] = Vec2(std::nan(""), 0.0);  // non-finite: rebuilt every time
      std::vector<Vec2> f(p.x.size());
      const std::vector<Vec2> v(p.x.size(), Vec2::Zero());
      fs.forces(ForceState{0.0, p.x, v}, f, kRepulsion);
      fs.forces(ForceState{0.0, p.x, v}, f, kRepulsion);
      EXPECT_EQ(fs.neighbour_list_builds(), 4);
    });
}

TEST(NeighbourListRebuild, RadiusSkinAndParticleCount) {
  Probe p;
  ForceSystem fs(p.scene);
  EXPECT_EQ(p.evaluate(fs), 1);
  EXPECT_EQ(p.evaluate(fs), 1);
  p.scene.params.repulsion_radius *= 1.01;
  EXPECT_EQ(p.evaluate(fs), 2);
  EXPECT_EQ(fs.neighbour_list().radius(), p.scene.params.repulsion_radius);
  p.scene.params.repulsion_skin *= 0.5;
  EXPECT_EQ(p.evaluate(fs), 3);
  EXPECT_EQ(fs.neighbour_list().skin(), p.scene.params.repulsion_skin);
  fs.invalidate_neighbour_list();
  EXPECT_EQ(p.evaluate(fs), 4);
  p.scene.particles.add(Vec2(0.01, 0.02), Vec2::Zero(), 0.1, 0.01, false);
  p.x = p.scene.particles.x;
  fs.rebuild_topology();
  EXPECT_EQ(p.evaluate(fs), 5);
}

TEST(NeighbourListRebuild, SkinZeroRebuildsEveryEvaluation) {
  Probe p;
  p.scene.params.repulsion_skin = 0.0;
  ForceSystem fs(p.scene);
  for (int k = 1; k <= 4; ++k) EXPECT_EQ(p.evaluate(fs), k);
}

TEST(NeighbourListRebuild, DenseSceneWithinTheGuardOnlyWithoutTheSkinGetsNone) {
  // 200000 particles with ~180 candidates each at R (the guard allows ~211 per
  // particle) and ~300 at R (1 + skin): no TooManyPairs, a list without a skin,
  // rebuilt at every evaluation.
  std::mt19937_64 g(5);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const std::size_t n = 200000;
  std::vector<Vec2> x(n);
  for (Vec2& p : x) p = Vec2(u(g), u(g));
  Scene s = random_gas(0, 1.0, std::sqrt(180.0 / (6.25 * double(n))), 0.0, 1);
  for (const Vec2& p : x) s.particles.add(p, Vec2::Zero(), 0.1, 0.01, false);
  ForceSystem fs(s);
  std::vector<Vec2> f(n);
  const std::vector<Vec2> v(n, Vec2::Zero());
  EXPECT_NO_THROW(fs.forces(ForceState{0.0, x, v}, f, kRepulsion));
  EXPECT_EQ(fs.neighbour_list().effective_skin(), 0.0);
  EXPECT_NO_THROW(fs.forces(ForceState{0.0, x, v}, f, kRepulsion));
  EXPECT_EQ(fs.neighbour_list_builds(), 2);
  // With a quarter of the particles the skin fits.
  Scene t = random_gas(0, 1.0, s.params.repulsion_radius, 0.0, 1);
  for (std::size_t i = 0; i < n / 4; ++i) t.particles.add(x[i], Vec2::Zero(), 0.1, 0.01, false);
  ForceSystem ft(t);
  std::vector<Vec2> f4(n / 4);
  const std::vector<Vec2> x4(x.begin(), x.begin() + std::ptrdiff_t(n / 4)), v4(n / 4, Vec2::Zero());
  ft.forces(ForceState{0.0, x4, v4}, f4, kRepulsion);
  EXPECT_EQ(ft.neighbour_list().effective_skin(), t.params.repulsion_skin);
}

TEST(NeighbourListRebuild, ReorderTopologyAndWrites) {
  Simulation sim(make_gas(2000), SimulationOptions{.threads = 2, .reorder_every = 0});
  ASSERT_TRUE(sim.step());
  ASSERT_TRUE(sim.step());
  EXPECT_EQ(sim.neighbour_lists().builds, 1);
  sim.reorder_particles();
  ASSERT_TRUE(sim.step());
  EXPECT_EQ(sim.neighbour_lists().builds, 2) << "a reorder must rebuild the list";
  ASSERT_TRUE(sim.step());
  EXPECT_EQ(sim.neighbour_lists().builds, 2);
  sim.topology_changed();
  ASSERT_TRUE(sim.step());
  EXPECT_EQ(sim.neighbour_lists().builds, 3) << "a topology change must rebuild the list";
  // A write to the positions (the viewer, Python's sim.x) is caught by the check.
  sim.mutable_scene().particles.x[10] += Vec2(0.5, 0.0);
  ASSERT_TRUE(sim.step());
  EXPECT_EQ(sim.neighbour_lists().builds, 4) << "a moved particle must rebuild the list";
  EXPECT_EQ(sim.neighbour_lists().lists, 3);
  EXPECT_EQ(sim.neighbour_lists().min_steps, 1);
  EXPECT_EQ(sim.neighbour_lists().max_steps, 2);
}

TEST(NeighbourListRebuild, RestoreRebuildsTheSameList) {
  const SimulationOptions o{.threads = 2, .reorder_every = 50};
  Simulation straight(make_gas(2000), o);
  for (int i = 0; i < 63; ++i) ASSERT_TRUE(straight.step());
  const SimulationState st = straight.state();
  ASSERT_EQ(st.neighbour_list_x.size(), straight.scene().particles.x.size());
  EXPECT_FALSE(same_bits(st.neighbour_list_x, straight.scene().particles.x))
      << "the build positions are the current ones";
  const std::string bytes = encode_checkpoint(straight, "");
  for (int i = 0; i < 20; ++i) ASSERT_TRUE(straight.step());

  Checkpoint c = decode_checkpoint(bytes, "mem");
  EXPECT_TRUE(same_bits(c.state.neighbour_list_x, st.neighbour_list_x));
  Simulation resumed(std::move(c.scene), o);
  resumed.restore(c.state);
  for (int i = 0; i < 20; ++i) ASSERT_TRUE(resumed.step());
  EXPECT_GE(resumed.neighbour_lists().builds, 1);
  EXPECT_TRUE(same_bits(resumed.scene().particles.x, straight.scene().particles.x));
  EXPECT_TRUE(same_bits(resumed.scene().particles.v, straight.scene().particles.v));

  // Without the build positions, the resumed list is built at the restored state:
  // the forces are right, the sum order (and so the last bits) may differ.
  Checkpoint d = decode_checkpoint(bytes, "mem");
  d.state.neighbour_list_x.clear();
  Simulation fresh(std::move(d.scene), o);
  fresh.restore(d.state);
  ASSERT_TRUE(fresh.step());
  EXPECT_EQ(fresh.neighbour_lists().builds, 1);
}

// --- counters -----------------------------------------------------------------------------

TEST(NeighbourListCounters, ProfilePhaseAndSummary) {
  Profiler prof;
  Simulation sim(make_gas(2000), SimulationOptions{.threads = 2, .reorder_every = 30});
  sim.set_profiler(&prof);
  for (int i = 0; i < 100; ++i) ASSERT_TRUE(sim.step());
  const NeighbourListSummary& l = sim.neighbour_lists();
  EXPECT_EQ(prof.calls(Phase::neighbour_list), l.builds);
  EXPECT_GE(l.builds, 4);  // the start and three reorders
  EXPECT_EQ(l.lists, l.builds - 1);
  EXPECT_LE(l.max_steps, 30);
  EXPECT_GE(l.min_steps, 1);
  EXPECT_LE(l.steps, 100);
  EXPECT_NEAR(l.mean_steps(), double(l.steps) / double(l.lists), 1e-12);
  EXPECT_EQ(to_string(Phase::neighbour_list), "neighbour_list");
  // One pair loop and one check per evaluation, and symplectic Euler evaluates the
  // forces once a step.
  EXPECT_EQ(prof.calls(Phase::force_repulsion), 100);
  EXPECT_EQ(prof.calls(Phase::neighbour_check), 100);
  EXPECT_EQ(to_string(Phase::neighbour_check), "neighbour_check");
}

// Scenes for the cluster tests: a gas, its cut-off wider and narrower than the
// cells, coincident and non-finite positions, and cells enlarged by a far particle.
struct ClusterCase {
  std::vector<Vec2> x;
  double R;
  std::string what;
};
std::vector<ClusterCase> cluster_cases() {
  std::vector<ClusterCase> cases;
  const Scene gas = make_gas(5000);
  cases.push_back({gas.particles.x, gas.params.repulsion_radius, "gas"});
  cases.push_back({gas.particles.x, 3.0 * gas.params.repulsion_radius, "gas, long rows"});
  cases.push_back({gas.particles.x, 0.3 * gas.params.repulsion_radius, "gas, short rows"});
  std::vector<Vec2> x = random_gas(3000, 1.0, 0.1, 0.0, 7).particles.x;
  for (std::size_t i = 0; i < 40; ++i) x[i + 100] = x[i];  // coincident pairs
  x[5] = Vec2(std::numeric_limits<double>::quiet_NaN(), 0.0);
  x[6] = Vec2(std::numeric_limits<double>::infinity(), 1.0);
  x[7] = Vec2(0.5, -std::numeric_limits<double>::infinity());
  cases.push_back({x, 0.1, "random, coincident and non-finite"});
  std::vector<Vec2> far = random_gas(400, 1.0, 0.1, 0.0, 8).particles.x;
  far.push_back(Vec2(1e4, 1e4));
  UniformGrid probe;
  probe.build(Execution{}, far, 0.05 * 1.3);
  EXPECT_EQ(probe.reach(), 1) << "the far particle should have enlarged the cells";
  cases.push_back({far, 0.05, "enlarged cells"});
  cases.push_back({{Vec2(0, 0), Vec2(0.01, 0), Vec2(0.5, 0.5)}, 0.1, "three particles"});
  return cases;
}

// Every pair of finite particles closer than R (1 + skin) at the build is a lane
// of exactly one listed cluster pair, no slot pair is listed twice, and no pair
// farther away is listed.
TEST(NeighbourListClusters, CoverEveryPairWithinReachOnce) {
  constexpr double kSkin = 0.3;
  for (const ClusterCase& c : cluster_cases()) {
    repulsion::NeighbourList list;
    UniformGrid grid;
    list.update(Execution::always_parallel(), c.x, c.R, kSkin, grid);
    const auto order = list.order();
    std::vector<std::pair<Index, Index>> listed;
    for (Index b = 0; b < list.bands(); ++b)
      list.for_each_slot_pair(b, [&](Index k, Index m) {
        ASSERT_GE(order[k], 0) << c.what;
        ASSERT_GE(order[m], 0) << c.what;
        listed.push_back(std::minmax(order[k], order[m]));
      });
    std::sort(listed.begin(), listed.end());
    EXPECT_EQ(std::adjacent_find(listed.begin(), listed.end()), listed.end()) << c.what << ": a pair listed twice";
    const double reach = c.R * (1.0 + kSkin);
    std::int64_t within = 0;
    for (Index i = 0; i < Index(c.x.size()); ++i)
      for (Index j = i + 1; j < Index(c.x.size()); ++j) {
        const Vec2 d = c.x[std::size_t(i)] - c.x[std::size_t(j)];
        if (!(d.squaredNorm() < reach * reach)) continue;  // NaN too
        ++within;
        EXPECT_TRUE(std::binary_search(listed.begin(), listed.end(), std::pair{i, j}))
            << c.what << ": pair " << i << ", " << j << " at " << d.norm() << " not covered";
        if (testing::Test::HasFailure()) return;
      }
    EXPECT_GT(within, 0) << c.what;
    EXPECT_GE(std::int64_t(listed.size()), within) << c.what;
    EXPECT_EQ(std::int64_t(listed.size()), list.pairs()) << c.what;
    EXPECT_EQ(list.lanes(), 16 * list.cluster_pairs()) << c.what;
    // Nothing farther is listed (the build's margin aside), and no cluster pair
    // without a listed lane.
    for (const auto& [i, j] : listed)
      EXPECT_LT((c.x[std::size_t(i)] - c.x[std::size_t(j)]).norm(), reach * (1.0 + 1e-8)) << c.what;
    EXPECT_LE(list.cluster_pairs(), list.pairs()) << c.what;
  }
}

// The portable lane tests (the build's and lanes_within's, which CPUs without
// AVX-512 run) decide as the AVX-512 ones: the same list, pair for pair, and the
// same pairs within R.
TEST(NeighbourListClusters, PortableLaneTestsDecideAsTheAvx512Ones) {
  if (!repulsion::cluster_kernel_avx512()) GTEST_SKIP() << "this CPU has no AVX-512";
  for (const ClusterCase& c : cluster_cases()) {
    auto listed = [&](bool portable) {
      repulsion::NeighbourList list;
      if (portable) list.use_portable_lane_tests();
      UniformGrid grid;
      list.update(Execution{}, c.x, c.R, 0.3, grid);
      std::vector<std::uint16_t> within;
      list.lanes_within(Execution{}, c.R, within);
      std::vector<std::array<Index, 2>> pairs, within_pairs;
      for (Index b = 0; b < list.bands(); ++b) {
        list.for_each_slot_pair(b, [&](Index k, Index m) { pairs.push_back({k, m}); });
        list.for_each_slot_pair(b, within.data(), [&](Index k, Index m) { within_pairs.push_back({k, m}); });
      }
      return std::pair{pairs, within_pairs};
    };
    const auto fast = listed(false), portable = listed(true);
    EXPECT_FALSE(fast.first.empty()) << c.what;
    EXPECT_FALSE(fast.second.empty()) << c.what;
    EXPECT_EQ(fast.first, portable.first) << c.what << ": the build";
    EXPECT_EQ(fast.second, portable.second) << c.what << ": lanes_within";
  }
}

// The force loop's AVX2 and AVX-512 kernels compute the portable one's bits,
// over every case above and over a range of clusters alone.
TEST(NeighbourListClusters, VectorKernelsComputeThePortableBits) {
  const repulsion::ClusterKernel portable = repulsion::cluster_kernel_portable();
  int compared = 0;
  for (const auto& [fast, name] : {std::pair{repulsion::cluster_kernel_avx2(), "AVX2"},
                                   std::pair{repulsion::cluster_kernel_avx512(), "AVX-512"}}) {
    if (!fast) continue;  // this CPU lacks it
    ++compared;
    for (const ClusterCase& c : cluster_cases()) {
      repulsion::NeighbourList list;
      UniformGrid grid;
      list.update(Execution{}, c.x, c.R, 0.3, grid);
      const std::size_t slots = list.order().size();
      auto run = [&](repulsion::ClusterKernel kernel, Index c0, Index c1) {
        list.update(Execution{}, c.x, c.R, 0.3, grid);  // zeroes the forces (and rebuilds, with a non-finite position)
        const repulsion::ClusterView v = list.view();
        kernel(v, c0, c1, 0.7, c.R);
        std::vector<double> f(v.fx, v.fx + slots);
        f.insert(f.end(), v.fy, v.fy + slots);
        return f;
      };
      const Index n = list.clusters();
      const std::vector<double> a = run(portable, 0, n), b = run(fast, 0, n);
      EXPECT_EQ(std::memcmp(a.data(), b.data(), a.size() * sizeof(double)), 0) << name << ", " << c.what;
      EXPECT_TRUE(std::any_of(a.begin(), a.end(), [](double v) { return v != 0.0; })) << c.what;
      EXPECT_TRUE(std::all_of(a.begin(), a.end(), [](double v) { return std::isfinite(v); })) << c.what;
      const std::vector<double> pa = run(portable, n / 3, n / 2), pb = run(fast, n / 3, n / 2);
      EXPECT_EQ(std::memcmp(pa.data(), pb.data(), pa.size() * sizeof(double)), 0)
          << name << ", " << c.what << ", a range";
    }
  }
  if (compared == 0) GTEST_SKIP() << "this CPU has neither AVX2 nor AVX-512";
}

}  // namespace
