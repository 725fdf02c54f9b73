// The algebraic multigrid preconditioner (engine/src/implicit/amg.hpp) and the
// automatic choice of preconditioner: the W-cycle is symmetric positive definite,
// its smoother bound holds and is tight,
// AMG-PCG solves the real implicit systems (locked particles, drag springs,
// repulsion pairs) to a direct solver's answer, its iteration count does not grow
// with the body's size, it is bit-identical for any thread count, and `auto`
// picks block-Jacobi where that is cheap and AMG where it is not.
#include <gtest/gtest.h>
#include <oneapi/tbb/task_arena.h>

#include <Eigen/Eigenvalues>
#include <Eigen/SparseCholesky>
#include <cmath>
#include <cstring>
#include <random>
#include <string>

#include "implicit/amg.hpp"
#include "psys/forces.hpp"
#include "psys/implicit.hpp"
#include "psys/presets.hpp"
#include "psys/profile.hpp"
#include "psys/simulation.hpp"
#include "test_arena.hpp"
#include "test_draws.hpp"

namespace psys {
namespace {

// The implicit step's system at the scene's state: A = M - h D - h^2 K, b = h (f + h K v).
struct System {
  std::string name;
  Scene scene;
  double h = 0.01;
  std::unique_ptr<ForceSystem> fs;
  std::unique_ptr<SystemMatrix> A;
  JacobianBlocks J;
  std::vector<Vec2> b;
};

std::unique_ptr<System> assemble(std::string name, Scene scene, double h, const Execution& ex = {}) {
  auto s = std::make_unique<System>();
  s->name = std::move(name);
  s->scene = std::move(scene);
  s->h = h;
  s->fs = std::make_unique<ForceSystem>(s->scene, ex);
  const auto& p = s->scene.particles;
  const ForceState st{0.0, p.x, p.v};
  s->fs->jacobians(st, s->J, JacobianMode::solver);
  std::vector<Vec2> f(p.x.size()), Kv(p.x.size());
  s->fs->forces(st, f);
  s->fs->apply(s->J, ForceSystem::Part::K, p.v, Kv);
  s->b.resize(p.x.size());
  for (std::size_t i = 0; i < f.size(); ++i) s->b[i] = p.locked[i] ? Vec2::Zero() : Vec2(h * (f[i] + h * Kv[i]));
  s->A = std::make_unique<SystemMatrix>(*s->fs);
  s->A->assemble(ex, s->J, h);
  return s;
}

void lock(Scene& s, Index i) {
  s.particles.locked[std::size_t(i)] = 1;
  s.particles.inv_mass[std::size_t(i)] = 0.0;
  s.particles.v[std::size_t(i)] = Vec2::Zero();
}

// A jelly, spinning and randomly deformed, its bottom row locked, with a drag spring.
Scene deformed_jelly(Index n, unsigned seed) {
  Scene s = make_jelly(n);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  const double a = 0.8 / (std::sqrt(double(s.particles.size())) - 1.0);
  for (std::size_t i = 0; i < s.particles.x.size(); ++i) {
    s.particles.x[i] += 0.2 * a * Vec2(U(rng), U(rng));
    s.particles.v[i] = 2.0 * Vec2(-s.particles.x[i].y(), s.particles.x[i].x()) + 0.1 * Vec2(U(rng), U(rng));
  }
  const Index side = Index(std::lround(std::sqrt(double(s.particles.size()))));
  for (Index i = 0; i < side; ++i) lock(s, i);
  const Index corner = s.particles.size() - 1;
  s.drags.particle.push_back(corner);
  s.drags.stiffness.push_back(50.0);
  s.drags.damping.push_back(0.1);
  s.drags.path.push_back({Keyframe{0.0, s.particles.x[std::size_t(corner)]}, Keyframe{0.1, Vec2(0.8, 0.8)}});
  return s;
}

// The gas preset's first state: many repulsion pairs (the second matrix), no springs.
Scene dense_gas(Index n) {
  Scene s = make_gas(n);
  s.params.repulsion_strength *= 50.0;  // pairs that matter against the mass
  return s;
}

// A jelly whose particles also repel their grid neighbours: springs and pairs together.
Scene repelling_jelly(Index n) {
  Scene s = make_jelly(n);
  const double a = 0.8 / (std::sqrt(double(s.particles.size())) - 1.0);
  s.toggles.repulsion = true;
  s.params.repulsion_radius = 1.2 * a;
  s.params.repulsion_strength = 1e-3;
  lock(s, 0);
  return s;
}

std::vector<std::unique_ptr<System>> systems() {
  std::vector<std::unique_ptr<System>> out;
  out.push_back(assemble("jelly-locked-drag", deformed_jelly(1600, 1), 0.01));
  out.push_back(assemble("gas-pairs", dense_gas(1500), 0.01));
  out.push_back(assemble("jelly-pairs", repelling_jelly(900), 0.02));
  return out;
}

std::vector<Vec2> random_vector(const SystemMatrix& A, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> N(0.0, 1.0);
  std::vector<Vec2> v(std::size_t(A.rows()));
  for (Index i = 0; i < A.rows(); ++i) v[std::size_t(i)] = A.locked(i) ? Vec2::Zero() : Vec2(N(rng), N(rng));
  return v;
}

double dot(const std::vector<Vec2>& a, const std::vector<Vec2>& b) {
  double s = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) s += a[i].dot(b[i]);
  return s;
}

Eigen::VectorXd flatten(const std::vector<Vec2>& v) {
  Eigen::VectorXd r(2 * Eigen::Index(v.size()));
  for (std::size_t i = 0; i < v.size(); ++i) r.segment<2>(2 * Eigen::Index(i)) = v[i];
  return r;
}

bool bit_identical(const std::vector<Vec2>& a, const std::vector<Vec2>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(Vec2)) == 0;
}

TEST(Amg, HierarchyCoarsensEverySystem) {
  for (const auto& s : systems()) {
    SCOPED_TRACE(s->name);
    detail::Amg amg;
    amg.update(Execution{}, *s->A, nullptr);
    std::printf("[ amg      ] %-18s levels:", s->name.c_str());
    for (int l = 0; l < amg.levels(); ++l) std::printf(" %d", amg.rows(l));
    std::printf("  operator complexity %.3f\n", amg.operator_complexity());
    EXPECT_GE(amg.levels(), 2);
    EXPECT_LE(amg.rows(amg.levels() - 1), detail::Amg::kCoarseRows);
    for (int l = 1; l < amg.levels(); ++l) EXPECT_LT(amg.rows(l), amg.rows(l - 1) / 3);
    EXPECT_LT(amg.operator_complexity(), 2.0);
  }
}

TEST(Amg, CycleIsSymmetricPositiveDefinite) {
  for (const auto& s : systems()) {
    SCOPED_TRACE(s->name);
    if (s->name == "gas-pairs") {
      ASSERT_GT(s->A->pairs().blocks(), 10 * s->A->rows());
    }
    if (s->name == "jelly-pairs") {
      ASSERT_GT(s->A->pairs().blocks(), s->A->rows());
    }
    detail::Amg amg;
    amg.update(Execution{}, *s->A, nullptr);
    const std::size_t n = std::size_t(s->A->rows());
    std::vector<Vec2> Bx(n), By(n);
    for (unsigned k = 0; k < 10; ++k) {
      const std::vector<Vec2> x = random_vector(*s->A, 2 * k + 1), y = random_vector(*s->A, 2 * k + 2);
      amg.apply(Execution{}, x, Bx);
      amg.apply(Execution{}, y, By);
      const double xBy = dot(x, By), yBx = dot(y, Bx);
      const double scale = std::sqrt(dot(x, x) * dot(By, By));
      EXPECT_LE(std::abs(xBy - yBx), 1e-12 * scale) << "x.By = " << xBy << ", y.Bx = " << yBx;
      EXPECT_GT(dot(x, Bx), 0.0);
      for (std::size_t i = 0; i < n; ++i)
        if (s->A->locked(Index(i))) {
          EXPECT_EQ(Bx[i], Vec2::Zero());
        }
    }
    // Positive definite on the smoothest vectors too: the rigid translations.
    for (int c = 0; c < 2; ++c) {
      std::vector<Vec2> t(n, Vec2::Zero());
      for (std::size_t i = 0; i < n; ++i)
        if (!s->A->locked(Index(i))) t[i][c] = 1.0;
      amg.apply(Execution{}, t, Bx);
      EXPECT_GT(dot(t, Bx), 0.0);
    }
  }
}

// The smoother's bound must hold (below it, the smoother can lose positive
// definiteness) and should be tight: the finest level's bound against the top
// eigenvalue of D^-1 A from a dense generalized eigensolve, on small systems of
// each kind (locked particles and a drag spring, a gas's pairs, a jelly with pairs,
// a compressed jelly in contact with the floor).
TEST(Amg, SmootherBoundHoldsAndIsTight) {
  // The eigensolve costs n^3: about half the particles under the sanitizers.
  const Index jelly = psys::test::under_sanitizers<Index>(196, 400);
  Scene landing = make_jelly(jelly);
  for (auto& x : landing.particles.x) x.y() = -0.9 + 0.6 * (x.y() + 0.9);  // squashed onto the floor
  std::vector<std::unique_ptr<System>> all;
  all.push_back(assemble("jelly-locked-drag", deformed_jelly(jelly, 3), 0.01));
  all.push_back(assemble("gas-pairs", dense_gas(psys::test::under_sanitizers<Index>(150, 300)), 0.01));
  all.push_back(assemble("jelly-pairs", repelling_jelly(psys::test::under_sanitizers<Index>(121, 225)), 0.02));
  all.push_back(assemble("jelly-squashed", landing, 0.05));
  for (const auto& s : all) {
    SCOPED_TRACE(s->name);
    const SystemMatrix& A = *s->A;
    std::vector<Eigen::Index> dof(std::size_t(A.rows()), -1);
    Eigen::Index free = 0;
    for (Index i = 0; i < A.rows(); ++i)
      if (!A.locked(i)) dof[std::size_t(i)] = free++;
    Eigen::MatrixXd dense = Eigen::MatrixXd::Zero(2 * free, 2 * free), D = dense;
    for (const BlockCsr* M : {&A.fixed(), &A.pairs()}) {
      if (M->row_start.empty()) continue;
      for (Index i = 0; i < A.rows(); ++i)
        for (Index k = M->row_start[i]; k < M->row_start[i + 1]; ++k) {
          const Eigen::Index r = dof[std::size_t(i)], c = dof[std::size_t(M->col[k])];
          if (r < 0 || c < 0) continue;
          dense.block<2, 2>(2 * r, 2 * c) += M->val[k];
        }
    }
    for (Eigen::Index r = 0; r < free; ++r) D.block<2, 2>(2 * r, 2 * r) = dense.block<2, 2>(2 * r, 2 * r);
    const Eigen::GeneralizedSelfAdjointEigenSolver<Eigen::MatrixXd> eig(dense, D, Eigen::EigenvaluesOnly);
    ASSERT_EQ(eig.info(), Eigen::Success);
    const double top = eig.eigenvalues().maxCoeff();
    detail::Amg amg;
    amg.update(Execution{}, A, nullptr);
    const double bound = amg.smoother_bound(0);
    std::printf("[ amg      ] %-18s top of D^-1 A %.4f, smoother bound %.4f\n", s->name.c_str(), top, bound);
    EXPECT_GE(bound, top * (1.0 + 1e-12));
    EXPECT_LE(bound, 1.5 * top);
  }
}

TEST(Amg, PcgMatchesSparseLdlt) {
  const double tol = 1e-10;
  for (const auto& s : systems()) {
    SCOPED_TRACE(s->name);
    const Eigen::SparseMatrix<double> As = s->A->to_dense().sparseView();
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(As);
    ASSERT_EQ(ldlt.info(), Eigen::Success);
    const Eigen::VectorXd b = flatten(s->b), xref = ldlt.solve(b);
    ASSERT_GT(b.norm(), 0.0);
    auto solver = make_linear_solver(Preconditioner::amg);
    std::vector<Vec2> x(s->b.size(), Vec2::Zero());
    const CgStats st = solver->solve(Execution{}, *s->A, s->b, x, tol, 1000, nullptr);
    std::printf("[ amg pcg  ] %-18s %d iterations, relative residual %.2e\n", s->name.c_str(), st.iterations,
                st.relative_residual);
    EXPECT_TRUE(st.converged);
    EXPECT_EQ(st.preconditioner, Preconditioner::amg);
    EXPECT_LE((As * flatten(x) - b).norm(), 100.0 * tol * b.norm());
    EXPECT_LE((flatten(x) - xref).norm(), 1e-6 * xref.norm());
    for (std::size_t i = 0; i < x.size(); ++i)
      if (s->A->locked(Index(i))) {
        EXPECT_EQ(x[i], Vec2::Zero());
      }
  }
}

// Iterations from x = 0 with a random right-hand side (every mode excited).
int iterations(const SystemMatrix& A, Preconditioner pc, const Execution& ex) {
  auto solver = make_linear_solver(pc);
  const std::vector<Vec2> b = random_vector(A, 7);
  std::vector<Vec2> x(b.size(), Vec2::Zero());
  const CgStats st = solver->solve(ex, A, b, x, 1e-6, 5000, nullptr);
  EXPECT_TRUE(st.converged) << to_string(pc);
  return st.iterations;
}

TEST(Amg, IterationsDoNotGrowWithTheBodysSize) {
  // jelly at h = 0.01: h^2 k / m grows with n (m = 1/n), so block-Jacobi's
  // condition number grows with the size, and the body spans more particles.
  // Under the sanitizers the same 16-fold growth from a smaller start, split as
  // finely as the parallel paths allow (the results do not depend on the split).
  int amg_small = 0, bj_small = 0;
  const std::vector<Index> sizes = psys::test::under_sanitizers<std::vector<Index>>({256, 4096}, {1024, 16384, 65536});
  const Execution ex = psys::test::under_sanitizers(Execution::always_parallel(), Execution{});
  for (Index n : sizes) {
    const auto s = assemble("jelly", make_jelly(n), 0.01, ex);
    const int amg = iterations(*s->A, Preconditioner::amg, ex);
    const int bj = iterations(*s->A, Preconditioner::block_jacobi, ex);
    std::printf("[ amg mesh ] jelly %6d, h = 0.01: AMG %3d iterations, block-Jacobi %4d\n", n, amg, bj);
    if (n == sizes.front()) {
      amg_small = amg;
      bj_small = bj;
      continue;
    }
    EXPECT_LE(double(amg), 1.5 * double(amg_small)) << "n = " << n;
    // The problem does get harder: block-Jacobi needs far more iterations.
    EXPECT_GT(double(bj), 2.0 * double(bj_small)) << "n = " << n;
  }
}

TEST(Amg, BitIdenticalForAnyThreadCount) {
  // Large enough for the default execution's parallel paths (a 128 x 128 jelly, at
  // serial_below, under the sanitizers), and always_parallel.
  const Index n = psys::test::under_sanitizers<Index>(Execution{}.serial_below, 20000);
  for (const Execution& ex : {Execution{}, Execution::always_parallel()}) {
    std::vector<Vec2> x1, x2;
    for (int threads : {1, 2}) {
      tbb::task_arena arena(threads);
      arena.execute([&] {
        if (threads == 2) test_support::all_threads_running();
        const auto s = assemble("jelly", deformed_jelly(n, 3), 0.01, ex);
        auto solver = make_linear_solver(Preconditioner::amg);
        std::vector<Vec2> x(s->b.size(), Vec2::Zero());
        const CgStats st = solver->solve(ex, *s->A, s->b, x, 1e-8, 1000, nullptr);
        EXPECT_TRUE(st.converged);
        (threads == 1 ? x1 : x2) = x;
      });
    }
    EXPECT_TRUE(bit_identical(x1, x2));
  }
}

struct SimRun {
  std::vector<Vec2> x, v;
  SolverSummary solver;
  std::int64_t steps = 0;
  Preconditioner last = Preconditioner::none;
};

SimRun run_sim(const Scene& scene, Preconditioner pc, int steps, int threads = 0, Execution ex = {}, int newton = 1) {
  SimulationOptions o;
  o.integrator = IntegratorKind::implicit_euler;
  o.implicit.preconditioner = pc;
  o.implicit.newton_iterations = newton;
  o.threads = threads;
  o.execution = ex;
  Simulation sim(scene, o);
  for (int k = 0; k < steps && sim.step(); ++k) {
  }
  EXPECT_FALSE(sim.blow_up().has_value()) << (sim.blow_up() ? sim.blow_up()->reason : "");
  return SimRun{sim.scene().particles.x, sim.scene().particles.v, sim.solver_summary(), sim.steps_taken(),
                sim.last_solve() ? sim.last_solve()->preconditioner : Preconditioner::none};
}

TEST(Amg, SimulationsBitIdenticalOnOneAndTwoThreads) {
  Scene s = repelling_jelly(2500);
  const int steps = psys::test::under_sanitizers(3, 5);
  s.params.time_step = 0.005;
  for (std::size_t i = 0; i < s.particles.v.size(); ++i)
    if (!s.particles.locked[i]) s.particles.v[i] = 3.0 * Vec2(-s.particles.x[i].y(), s.particles.x[i].x());
  for (int newton : {1, 2}) {
    SCOPED_TRACE("newton " + std::to_string(newton));
    const SimRun a = run_sim(s, Preconditioner::amg, steps, 1, Execution::always_parallel(), newton);
    const SimRun b = run_sim(s, Preconditioner::amg, steps, 2, Execution::always_parallel(), newton);
    const SimRun c = run_sim(s, Preconditioner::amg, steps, 2, Execution{}, newton);
    ASSERT_EQ(a.steps, steps);
    for (const SimRun* o : {&b, &c}) {
      EXPECT_TRUE(bit_identical(a.x, o->x));
      EXPECT_TRUE(bit_identical(a.v, o->v));
      EXPECT_EQ(a.solver.cg_iterations, o->solver.cg_iterations);
    }
    EXPECT_FALSE(bit_identical(a.x, s.particles.x));
  }
}

TEST(Amg, NewtonDragLockedAndRepulsionScenesRun) {
  struct Case {
    std::string name;
    Scene scene;
    int newton;
  };
  std::vector<Case> cases;
  cases.push_back({"jelly, locked row, drag spring, newton 3",
                   deformed_jelly(psys::test::under_sanitizers<Index>(900, 1600), 5), 3});
  cases.push_back({"gas with repulsion", dense_gas(3000), 1});
  cases.push_back({"jelly with repulsion", repelling_jelly(900), 2});
  for (Case& c : cases) {
    SCOPED_TRACE(c.name);
    c.scene.params.time_step = 0.01;
    const SimRun r = run_sim(c.scene, Preconditioner::amg, 10, 0, Execution{}, c.newton);
    EXPECT_EQ(r.steps, 10);
    EXPECT_EQ(r.solver.unconverged_steps, 0);
    EXPECT_EQ(r.last, Preconditioner::amg);
    EXPECT_GE(r.solver.newton_iterations, 10);
    for (std::size_t i = 0; i < r.x.size(); ++i)
      if (c.scene.particles.locked[i]) {
        EXPECT_EQ(r.x[i], c.scene.particles.x[i]);
      }
    // The same steps with block-Jacobi reach the same state to the solver's tolerance.
    const SimRun bj = run_sim(c.scene, Preconditioner::block_jacobi, 10, 0, Execution{}, c.newton);
    double diff = 0.0, size = 0.0;
    for (std::size_t i = 0; i < r.x.size(); ++i) {
      diff = std::max(diff, (r.v[i] - bj.v[i]).norm());
      size = std::max(size, bj.v[i].norm());
    }
    EXPECT_LE(diff, 1e-3 * size);
  }
}

TEST(AutoPreconditioner, BlockJacobiWhereCheapAmgWhereNot) {
  {
    Scene s = make_jelly(1024);
    s.params.time_step = 0.001;  // block-Jacobi converges in a few iterations
    const SimRun r = run_sim(s, Preconditioner::automatic, 10);
    EXPECT_EQ(r.last, Preconditioner::block_jacobi);
    EXPECT_LT(r.solver.max_cg_iterations, 100);
  }
  {
    Scene s = make_jelly(psys::test::under_sanitizers<Index>(4096, 16384));
    s.params.time_step = 0.01;  // block-Jacobi needs hundreds
    const SimRun a = run_sim(s, Preconditioner::automatic, 5);
    EXPECT_EQ(a.last, Preconditioner::amg);
    EXPECT_EQ(a.solver.unconverged_steps, 0);
    const SimRun bj = run_sim(s, Preconditioner::block_jacobi, 5);
    EXPECT_LT(a.solver.cg_iterations, bj.solver.cg_iterations / 5);
  }
}

// With repulsion pairs AMG sets its hierarchy up at every solve (a new pattern), so
// a gas that block-Jacobi solves in about 60 iterations stays on block-Jacobi: an
// AMG solve there costs about twice as much (it went to AMG while the model left
// the set-up out).
TEST(AutoPreconditioner, CountsAmgSetUpWhereThePatternChangesEverySolve) {
  Scene s = make_gas(20000);  // above serial_below: the default execution's parallel paths
  s.params.time_step = 0.1;
  const int steps = psys::test::under_sanitizers(3, 6);
  const SimRun a = run_sim(s, Preconditioner::automatic, steps);
  const SimRun bj = run_sim(s, Preconditioner::block_jacobi, steps);
  // The regime: each solve dearer than AMG's iterations, cheaper than its set-up.
  EXPECT_GT(bj.solver.cg_iterations, steps * 40);
  EXPECT_EQ(a.last, Preconditioner::block_jacobi);
  EXPECT_EQ(a.solver.cg_iterations, bj.solver.cg_iterations);  // never left it
}

// A 4096 jelly at h = 0.01 (block-Jacobi needs hundreds of iterations), implicit
// Euler with the default (auto) preconditioner.
Scene stiff_jelly() {
  Scene s = make_jelly(4096);
  s.params.time_step = 0.01;
  return s;
}
const SimulationOptions kImplicit{IntegratorKind::implicit_euler};

TEST(AutoPreconditioner, GoesBackToBlockJacobiWhenTheSystemBecomesEasy) {
  // A stiff step first (AMG), then tiny ones (block-Jacobi needs a handful of
  // iterations): auto probes block-Jacobi and keeps it.
  Simulation sim(stiff_jelly(), kImplicit);
  ASSERT_TRUE(sim.step());
  EXPECT_EQ(sim.last_solve()->preconditioner, Preconditioner::amg);
  sim.mutable_scene().params.time_step = 1e-5;
  int amg_solves = 0;
  for (int k = 0; k < 4 * kAutoProbeEvery + 20; ++k) {
    ASSERT_TRUE(sim.step());
    amg_solves += sim.last_solve()->preconditioner == Preconditioner::amg;
  }
  EXPECT_EQ(sim.last_solve()->preconditioner, Preconditioner::block_jacobi);
  EXPECT_LE(amg_solves, 4 * kAutoProbeEvery);
}

TEST(AutoPreconditioner, ResumedRunKeepsTheChoiceBitForBit) {
  const SimulationOptions& o = kImplicit;
  Simulation straight(stiff_jelly(), o);
  std::optional<SimulationState> mid;
  Scene mid_scene;  // what a checkpoint holds besides the state
  for (int k = 0; k < 6; ++k) {
    ASSERT_TRUE(straight.step());
    if (k == 2) {
      mid = straight.state();
      mid_scene = straight.scene();
    }
  }
  ASSERT_EQ(straight.last_solve()->preconditioner, Preconditioner::amg);
  ASSERT_EQ(mid->integrator.scalars.size(), 6u);  // history, h; AMG chosen, the averages, since the probe
  EXPECT_EQ(mid->integrator.scalars[2], 1.0) << "auto had switched to AMG by step 3";
  Simulation resumed(mid_scene, o);
  resumed.restore(*mid);
  for (int k = 3; k < 6; ++k) ASSERT_TRUE(resumed.step());
  EXPECT_TRUE(bit_identical(straight.scene().particles.x, resumed.scene().particles.x));
  EXPECT_TRUE(bit_identical(straight.scene().particles.v, resumed.scene().particles.v));
  EXPECT_EQ(straight.solver_summary().cg_iterations, resumed.solver_summary().cg_iterations);
  // A state that is not auto's is refused.
  SimulationState bad = *mid;
  bad.integrator.scalars[2] = 0.5;
  Simulation other(mid_scene, o);
  EXPECT_THROW(other.restore(bad), std::invalid_argument);
  bad = *mid;
  bad.integrator.scalars[3] = -2.0;
  EXPECT_THROW(other.restore(bad), std::invalid_argument);
  bad = *mid;
  bad.integrator.scalars[5] = 2.5;
  EXPECT_THROW(other.restore(bad), std::invalid_argument);
  bad = *mid;
  bad.integrator.scalars.pop_back();
  EXPECT_THROW(other.restore(bad), std::invalid_argument);
}

TEST(AmgProfile, SetupRefreshAndCyclesAreTimed) {
  Scene s = make_jelly(4096);
  s.params.time_step = 0.01;
  SimulationOptions o;
  o.integrator = IntegratorKind::implicit_euler;
  o.implicit.preconditioner = Preconditioner::amg;
  Simulation sim(s, o);
  Profiler prof;
  sim.set_profiler(&prof);
  for (int k = 0; k < 3; ++k) ASSERT_TRUE(sim.step());
  EXPECT_EQ(prof.calls(Phase::amg_setup), 1);  // the pattern does not change
  EXPECT_EQ(prof.calls(Phase::amg_refresh), 3);
  EXPECT_EQ(prof.calls(Phase::amg_cycle), sim.solver_summary().cg_iterations);  // one per iteration
  EXPECT_GT(prof.seconds(Phase::amg_cycle), 0.0);
}

}  // namespace
}  // namespace psys
