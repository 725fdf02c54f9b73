// Determinism: results must be bit-identical whatever the thread count and whether
// stages run serially or split into parallel tasks.
#include <gtest/gtest.h>
#include <oneapi/tbb/task_arena.h>

#include <sched.h>
#include <cmath>

#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "psys/collisions.hpp"
#include "psys/execution.hpp"
#include "psys/forces.hpp"
#include "psys/integrator.hpp"
#include "psys/presets.hpp"
#include "psys/scene.hpp"
#include "psys/simulation.hpp"
#include "test_arena.hpp"
#include "test_draws.hpp"
#include "test_scenes.hpp"

namespace {

using namespace psys;

using test::make_grid;

constexpr int kNx = 60, kNy = 40;  // 2400 particles, ~7000 springs, ~4600 triangles
constexpr int kSteps = 8;

// Index of the first particle whose bits differ, or -1.
long first_difference(const std::vector<Vec2>& a, const std::vector<Vec2>& b) {
  if (a.size() != b.size()) return 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (std::memcmp(a[i].data(), b[i].data(), sizeof(double) * 2) != 0) return static_cast<long>(i);
  return -1;
}

void expect_bit_identical(const std::vector<Vec2>& a, const std::vector<Vec2>& b, const std::string& what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  const long d = first_difference(a, b);
  EXPECT_EQ(d, -1) << what << " differ first at particle " << d << ": (" << a[std::size_t(d < 0 ? 0 : d)].x() << ", "
                   << a[std::size_t(d < 0 ? 0 : d)].y() << ") vs (" << b[std::size_t(d < 0 ? 0 : d)].x() << ", "
                   << b[std::size_t(d < 0 ? 0 : d)].y() << ")";
  EXPECT_EQ(std::memcmp(a.data(), b.data(), a.size() * sizeof(Vec2)), 0) << what;
}

struct RunResult {
  std::vector<Vec2> x, v;
  EnergyBreakdown energy;
  std::int64_t steps = 0;
};

RunResult run(const Scene& scene, IntegratorKind kind, int threads, Execution exec, int steps) {
  SimulationOptions o;
  o.integrator = kind;
  o.threads = threads;
  o.execution = exec;
  Simulation sim(scene, o);
  EXPECT_EQ(sim.threads(), threads);
  for (int i = 0; i < steps; ++i)
    if (!sim.step()) break;
  RunResult r;
  r.x = sim.scene().particles.x;
  r.v = sim.scene().particles.v;
  r.energy = sim.energy();
  r.steps = sim.steps_taken();
  return r;
}

void expect_same_run(const RunResult& a, const RunResult& b, const std::string& what) {
  EXPECT_EQ(a.steps, b.steps) << what;
  expect_bit_identical(a.x, b.x, what + ": positions");
  expect_bit_identical(a.v, b.v, what + ": velocities");
  EXPECT_EQ(std::memcmp(&a.energy.kinetic, &b.energy.kinetic, sizeof(double)), 0) << what << ": kinetic energy";
  for (int k = 0; k < kForceKindCount; ++k)
    EXPECT_EQ(std::memcmp(&a.energy.potential[k], &b.energy.potential[k], sizeof(double)), 0)
        << what << ": potential " << to_string(kAllForceKinds[k]);
}

void check_threads_and_paths(const Scene& scene, const std::string& label) {
  for (IntegratorKind kind : kAllIntegrators) {
    const std::string name = label + " / " + std::string(to_string(kind));
    const RunResult par1 = run(scene, kind, 1, Execution::always_parallel(), kSteps);
    const RunResult par2 = run(scene, kind, 2, Execution::always_parallel(), kSteps);
    const RunResult serial = run(scene, kind, 2, Execution{}, kSteps);
    // The run did something and stayed valid, so the comparison is not vacuous.
    ASSERT_EQ(par1.steps, kSteps) << name << ": blew up";
    expect_bit_identical(par1.x, par2.x, name + " threads 1 vs 2 (always_parallel)");
    expect_same_run(par1, par2, name + " threads 1 vs 2 (always_parallel)");
    expect_same_run(par1, serial, name + " always_parallel vs default (serial) execution");
    EXPECT_NE(first_difference(par1.x, scene.particles.x), -1) << name << ": nothing moved";
  }
}

TEST(DeterminismSimulation, BitIdenticalAcrossThreadsAndExecutionForceCollisions) {
  const Scene scene = make_grid(kNx, kNy, CollisionMode::force);
  ASSERT_LT(scene.particles.x.size(), Execution{}.serial_below);  // the default path is the serial one
  check_threads_and_paths(scene, "force collisions");
}

TEST(DeterminismSimulation, BitIdenticalAcrossThreadsAndExecutionImpulseCollisions) {
  // Impulse collisions run as a separate parallel stage after the integrator.
  const Scene scene = make_grid(kNx, kNy / 2, CollisionMode::impulse);
  check_threads_and_paths(scene, "impulse collisions");
}

// ForceSystem directly, in task arenas of 1 and 2 threads.
struct Evaluation {
  std::vector<Vec2> f, f_springs;
  EnergyBreakdown energy;
  JacobianBlocks jac;
};

Evaluation evaluate_in_arena(const Scene& scene, int threads, Execution exec, const std::vector<Vec2>& x,
                             const std::vector<Vec2>& v, double t) {
  tbb::task_arena arena(threads);
  Evaluation e;
  e.f.resize(x.size());
  e.f_springs.resize(x.size());
  arena.execute([&] {
    test_support::all_threads_running();  // else the "2-thread" run may be a 1-thread one
    ForceSystem fs(scene, exec);
    const ForceState s{t, x, v};
    fs.forces(s, e.f);
    fs.forces(s, e.f_springs, ForceMask::only(ForceKind::spring).with(ForceKind::area));
    e.energy = fs.energy(s);
    fs.jacobians(s, e.jac);
  });
  return e;
}

template <class T>
void expect_blocks_identical(const std::vector<T>& a, const std::vector<T>& b, const char* what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  if (a.empty()) return;
  EXPECT_EQ(std::memcmp(a.data(), b.data(), a.size() * sizeof(T)), 0) << what;
}

TEST(DeterminismForceSystem, ForcesAndEnergyBitIdenticalInArenasOfOneAndTwo) {
  const Scene scene = make_grid(kNx, kNy, CollisionMode::force);
  // Evaluate at a perturbed state, so that springs are stretched, triangles deformed
  // and several particles are inside the walls.
  std::vector<Vec2> x = scene.particles.x, v = scene.particles.v;
  for (std::size_t i = 0; i < x.size(); ++i) {
    const double k = double(i) * 0.731;
    x[i] += Vec2(0.003 * std::sin(k), 0.003 * std::cos(1.3 * k));
  }
  const double t = 0.05;  // mid-way along the drag path
  const Evaluation a = evaluate_in_arena(scene, 1, Execution::always_parallel(), x, v, t);
  const Evaluation b = evaluate_in_arena(scene, 2, Execution::always_parallel(), x, v, t);
  const Evaluation c = evaluate_in_arena(scene, 2, Execution{}, x, v, t);

  // Not vacuous: every active kind contributed.
  for (ForceKind k : {ForceKind::gravity, ForceKind::plane, ForceKind::spring, ForceKind::drag, ForceKind::area,
                      ForceKind::repulsion})
    EXPECT_NE(a.energy.potential[static_cast<std::size_t>(k)], 0.0) << to_string(k) << " energy is zero";
  EXPECT_GT(a.energy.kinetic, 0.0);
  EXPECT_FALSE(a.jac.pair_ij.empty());

  for (const Evaluation* other : {&b, &c}) {
    const std::string what = other == &b ? "arena 1 vs 2 (always_parallel)" : "always_parallel vs default";
    SCOPED_TRACE(what);
    expect_bit_identical(a.f, other->f, "forces");
    expect_bit_identical(a.f_springs, other->f_springs, "spring + area forces");
    EXPECT_EQ(std::memcmp(&a.energy.kinetic, &other->energy.kinetic, sizeof(double)), 0) << "kinetic";
    for (int k = 0; k < kForceKindCount; ++k)
      EXPECT_EQ(std::memcmp(&a.energy.potential[k], &other->energy.potential[k], sizeof(double)), 0)
          << "potential " << to_string(kAllForceKinds[k]);
    const double ta = a.energy.total(), tb = other->energy.total();
    EXPECT_EQ(std::memcmp(&ta, &tb, sizeof(double)), 0) << "total energy";
    expect_blocks_identical(a.jac.particle_K, other->jac.particle_K, "particle_K");
    expect_blocks_identical(a.jac.particle_D, other->jac.particle_D, "particle_D");
    expect_blocks_identical(a.jac.of(psys::ForceKind::spring).K, other->jac.of(psys::ForceKind::spring).K, "spring_K");
    expect_blocks_identical(a.jac.of(psys::ForceKind::spring).D, other->jac.of(psys::ForceKind::spring).D, "spring_D");
    expect_blocks_identical(a.jac.of(psys::ForceKind::area).K, other->jac.of(psys::ForceKind::area).K, "triangle_K");
    expect_blocks_identical(a.jac.of(psys::ForceKind::drag).K, other->jac.of(psys::ForceKind::drag).K, "drag_K");
    expect_blocks_identical(a.jac.pair_ij, other->jac.pair_ij, "pair_ij");
    expect_blocks_identical(a.jac.pair_K, other->jac.pair_K, "pair_K");
  }
}

TEST(DeterminismImpulse, ApplyImpulseCollisionsBitIdenticalInArenasOfOneAndTwo) {
  Scene base = make_grid(kNx, kNy, CollisionMode::impulse);
  // Push many particles into the walls, moving outwards.
  for (std::size_t i = 0; i < base.particles.x.size(); ++i) {
    const double k = double(i) * 0.917;
    base.particles.x[i] = Vec2(1.05 * std::sin(k), 1.05 * std::cos(1.7 * k));
    base.particles.v[i] = Vec2(std::cos(k), std::sin(2.1 * k));
  }
  base.params.restitution = 0.6;
  Scene a = base, b = base, c = base;
  {
    tbb::task_arena arena(1);
    arena.execute([&] { apply_impulse_collisions(a, Execution::always_parallel()); });
  }
  {
    tbb::task_arena arena(2);
    arena.execute([&] {
      test_support::all_threads_running();
      apply_impulse_collisions(b, Execution::always_parallel());
    });
  }
  apply_impulse_collisions(c, Execution{});
  EXPECT_NE(first_difference(a.particles.x, base.particles.x), -1) << "no particle was projected";
  expect_bit_identical(a.particles.x, b.particles.x, "positions, arena 1 vs 2");
  expect_bit_identical(a.particles.v, b.particles.v, "velocities, arena 1 vs 2");
  expect_bit_identical(a.particles.x, c.particles.x, "positions, parallel vs serial");
  expect_bit_identical(a.particles.v, c.particles.v, "velocities, parallel vs serial");
}

}  // namespace

namespace psys {
namespace {

// Pinning threads to CPUs changes where they run, never what they compute.
TEST(DeterminismPinning, PinnedThreadsGiveTheSameResult) {
  std::vector<std::vector<Vec2>> x;
  for (bool pin : {false, true}) {
    SimulationOptions o{IntegratorKind::implicit_euler};
    o.threads = 2;
    o.pin_threads = pin;
    o.execution = Execution::always_parallel();
    Simulation sim(make_jelly(400), o);
    for (int k = 0; k < 20; ++k) ASSERT_TRUE(sim.step());
    x.push_back(sim.scene().particles.x);
  }
  EXPECT_EQ(x[0], x[1]);
  // The calling thread is not left pinned after the arena's work.
  cpu_set_t mask;
  ASSERT_EQ(sched_getaffinity(0, sizeof mask, &mask), 0);
  EXPECT_EQ(CPU_COUNT(&mask), int(std::thread::hardware_concurrency()));
}

}  // namespace
}  // namespace psys

namespace psys {
namespace {

// Periodic reordering of the particle arrays (SimulationOptions::reorder_every).
struct ById {
  std::vector<Vec2> x, v;
  std::vector<Index> index_of_id;
  std::int64_t reorders = 0;
};

ById run_by_id(const Scene& scene, IntegratorKind kind, int reorder_every, int threads, Execution exec, int steps) {
  SimulationOptions o;
  o.integrator = kind;
  o.threads = threads;
  o.execution = exec;
  o.reorder_every = reorder_every;
  Simulation sim(scene, o);
  for (int k = 0; k < steps; ++k) EXPECT_TRUE(sim.step()) << "step " << k;
  const auto& p = sim.scene().particles;
  ById r;
  r.x.resize(p.x.size());
  r.v.resize(p.x.size());
  r.index_of_id.assign(p.x.size(), -1);
  for (Index i = 0; i < p.size(); ++i) {
    r.x[p.id[i]] = p.x[i];
    r.v[p.id[i]] = p.v[i];
    r.index_of_id[p.id[i]] = i;
  }
  r.reorders = sim.reorders();
  return r;
}

double max_difference(const std::vector<Vec2>& a, const std::vector<Vec2>& b) {
  double d = 0;
  for (std::size_t i = 0; i < a.size(); ++i) d = std::max(d, (a[i] - b[i]).lpNorm<Eigen::Infinity>());
  return d;
}

TEST(Reorder, PermuteParticlesRenumbersTheTopologyAndKeepsIds) {
  Scene s = make_bodies(90);
  s.drags.particle.push_back(3);
  s.drags.stiffness.push_back(1.0);
  s.drags.damping.push_back(0.0);
  s.drags.path.push_back({{0.0, Vec2(0, 0)}});
  const Scene before = s;
  std::vector<Index> new_to_old(s.particles.x.size());
  for (std::size_t k = 0; k < new_to_old.size(); ++k) new_to_old[k] = Index((k * 37 + 11) % new_to_old.size());
  permute_particles(s, new_to_old);
  for (std::size_t k = 0; k < new_to_old.size(); ++k) {
    EXPECT_EQ(s.particles.x[k], before.particles.x[new_to_old[k]]);
    EXPECT_EQ(s.particles.id[k], before.particles.id[new_to_old[k]]);
    EXPECT_EQ(s.particles.mass[k], before.particles.mass[new_to_old[k]]);
  }
  // Every element joins the same particles (by id) as before, in the same order.
  for (Index e = 0; e < s.springs.size(); ++e)
    for (int c = 0; c < 2; ++c)
      EXPECT_EQ(s.particles.id[s.springs.ij[e][c]], before.particles.id[before.springs.ij[e][c]]);
  for (Index e = 0; e < s.triangles.size(); ++e)
    for (int c = 0; c < 3; ++c)
      EXPECT_EQ(s.particles.id[s.triangles.ijk[e][c]], before.particles.id[before.triangles.ijk[e][c]]);
  EXPECT_EQ(s.particles.id[s.drags.particle[0]], 3);
  std::vector<Index> bad(new_to_old.begin(), new_to_old.end() - 1);
  EXPECT_THROW(permute_particles(s, bad), std::invalid_argument);
}

// Reordering changes the order of sums only: the same run by id to round-off,
// explicit and implicit (whose warm start follows the particles).
TEST(Reorder, ResultsMatchAnUnreorderedRunById) {
  const Scene scene = make_bodies(900);
  const int steps = psys::test::under_sanitizers(150, 300);  // 21 reorders under the sanitizers
  for (IntegratorKind kind :
       {IntegratorKind::symplectic_euler, IntegratorKind::verlet, IntegratorKind::implicit_euler}) {
    SCOPED_TRACE(std::string(to_string(kind)));
    const ById plain = run_by_id(scene, kind, 0, 2, Execution{}, steps);
    const ById reordered = run_by_id(scene, kind, 7, 2, Execution{}, steps);
    EXPECT_EQ(plain.reorders, 0);
    EXPECT_EQ(reordered.reorders, steps / 7);
    EXPECT_LT(max_difference(plain.x, reordered.x), 1e-9);
    EXPECT_LT(max_difference(plain.v, reordered.v), 1e-7);
    EXPECT_GT(max_difference(plain.x, scene.particles.x), 1e-3);  // they moved: the comparison means something
    // The arrays really were permuted.
    Index moved = 0;
    for (std::size_t id = 0; id < reordered.index_of_id.size(); ++id) moved += reordered.index_of_id[id] != Index(id);
    EXPECT_GT(moved, 100);
  }
}

TEST(Reorder, BitIdenticalInArenasOfOneAndTwoAndSerial) {
  const Scene scene = make_bodies(900);
  for (IntegratorKind kind : {IntegratorKind::symplectic_euler, IntegratorKind::implicit_euler}) {
    SCOPED_TRACE(std::string(to_string(kind)));
    const ById one = run_by_id(scene, kind, 5, 1, Execution::always_parallel(), 60);
    const ById two = run_by_id(scene, kind, 5, 2, Execution::always_parallel(), 60);
    const ById serial = run_by_id(scene, kind, 5, 2, Execution{}, 60);  // 900 particles: the serial path
    for (const ById* o : {&two, &serial}) {
      EXPECT_EQ(one.index_of_id, o->index_of_id);
      expect_bit_identical(one.x, o->x, "positions");
      expect_bit_identical(one.v, o->v, "velocities");
    }
  }
}

}  // namespace
}  // namespace psys
