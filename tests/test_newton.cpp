// The converged implicit step (newton auto): Newton iterations with a line search
// on the step's incremental potential. What it promises, tested:
//  - with spring (and bend) damping off it solves backward Euler's equations,
//    M (v' - v0) = h f(x0 + h v', v'), to its tolerance, and equals a dense
//    Newton solve of them where the linearised step does not;
//  - on scenes with no driving the total energy never rises across a step;
//  - bit-identical for any thread count;
//  - its counts reach the solver summary, and an unconverged step is reported
//    (and stops the run with require_convergence).
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "psys/forces.hpp"
#include "psys/integrator.hpp"
#include "psys/presets.hpp"
#include "psys/scene.hpp"
#include "psys/simulation.hpp"
#include "test_draws.hpp"

namespace psys {
namespace {

Scene without_element_damping(Scene s) {
  for (double& d : s.springs.damping) d = 0.0;
  for (double& d : s.bends.damping) d = 0.0;
  return s;
}

// Backward Euler's residual G(v') = M (v' - v0) - h f(x0 + h v', v') over the free
// particles, with the true forces (the engine's kernels, damping included).
Eigen::VectorXd residual(const Scene& s, ForceSystem& fs, const std::vector<Vec2>& x0, const std::vector<Vec2>& v0,
                         const std::vector<Vec2>& v1, double t1, double h) {
  const std::size_t n = x0.size();
  std::vector<Vec2> x1(n), f(n);
  for (std::size_t i = 0; i < n; ++i) x1[i] = s.particles.locked[i] ? x0[i] : Vec2(x0[i] + h * v1[i]);
  fs.forces(ForceState{t1, x1, v1}, f);
  Eigen::VectorXd g = Eigen::VectorXd::Zero(Eigen::Index(2 * n));
  for (std::size_t i = 0; i < n; ++i)
    if (!s.particles.locked[i]) g.segment<2>(Eigen::Index(2 * i)) = s.particles.mass[i] * (v1[i] - v0[i]) - h * f[i];
  return g;
}

// The acceleration residual and scale of the criterion (ImplicitSettings::
// newton_tolerance), computed here from the definitions.
struct Criterion {
  double residual, scale;
};
Criterion criterion(const Scene& s, const Eigen::VectorXd& g, const std::vector<Vec2>& v0, const std::vector<Vec2>& v1,
                    double h) {
  double mass = 0, r2 = 0, a2 = 0;
  for (std::size_t i = 0; i < v0.size(); ++i) {
    if (s.particles.locked[i]) continue;
    const double m = s.particles.mass[i];
    mass += m;
    r2 += g.segment<2>(Eigen::Index(2 * i)).squaredNorm() / m;
    a2 += m * (v1[i] - v0[i]).squaredNorm();
  }
  const double gravity = s.toggles.external == ExternalForce::gravity ? s.params.gravity : 0.0;
  return {std::sqrt(r2 / mass) / h, std::sqrt(a2 / mass) / h + gravity};
}

// A dense Newton solve of G(v') = 0 with the exact Jacobians, from v0, to round-off.
std::vector<Vec2> dense_backward_euler(const Scene& s, const std::vector<Vec2>& x0, const std::vector<Vec2>& v0,
                                       double t1, double h) {
  ForceSystem fs(s);
  const std::size_t n = x0.size();
  std::vector<Vec2> v = v0, x(n);
  for (int it = 0; it < 60; ++it) {
    const Eigen::VectorXd g = residual(s, fs, x0, v0, v, t1, h);
    if (g.norm() < 1e-13) break;
    for (std::size_t i = 0; i < n; ++i) x[i] = s.particles.locked[i] ? x0[i] : Vec2(x0[i] + h * v[i]);
    JacobianBlocks J;
    fs.jacobians(ForceState{t1, x, v}, J, JacobianMode::exact);
    Eigen::MatrixXd A = -h * h * J.dense_K(s) - h * J.dense_D(s);
    for (std::size_t i = 0; i < n; ++i) {
      const Eigen::Index r = Eigen::Index(2 * i);
      if (s.particles.locked[i]) {
        A.row(r).setZero(), A.row(r + 1).setZero(), A.col(r).setZero(), A.col(r + 1).setZero();
        A(r, r) = A(r + 1, r + 1) = 1.0;
      } else {
        A(r, r) += s.particles.mass[i], A(r + 1, r + 1) += s.particles.mass[i];
      }
    }
    const Eigen::VectorXd d = A.partialPivLu().solve(-g);
    // Halve the step while it does not reduce |G| (the plane contacts' kinks).
    double a = 1.0;
    std::vector<Vec2> trial(n);
    for (int k = 0; k < 30; ++k, a *= 0.5) {
      for (std::size_t i = 0; i < n; ++i) trial[i] = v[i] + a * Vec2(d.segment<2>(Eigen::Index(2 * i)));
      if (residual(s, fs, x0, v0, trial, t1, h).norm() < g.norm()) break;
    }
    v = trial;
  }
  EXPECT_LT(residual(s, fs, x0, v0, v, t1, h).norm(), 1e-9) << "the dense reference did not converge";
  return v;
}

SimulationOptions implicit_options(int newton, double tolerance, int threads, Execution ex) {
  SimulationOptions o{IntegratorKind::implicit_euler};
  o.implicit.newton_iterations = newton;
  o.implicit.newton_tolerance = tolerance;
  o.threads = threads;
  o.execution = ex;
  return o;
}
Simulation implicit(const Scene& s, int newton, double tolerance = kDefaultNewtonTolerance, int threads = 1,
                    Execution ex = {}) {
  return Simulation(s, implicit_options(newton, tolerance, threads, ex));
}

struct SceneCase {
  std::string name;
  Scene scene;
};

std::vector<SceneCase> undamped_cases(double h) {
  std::vector<SceneCase> cases;
  for (const char* p : {"octagon", "chain", "triangle"}) {
    Scene s = without_element_damping(*make_preset(p));
    s.params.time_step = h;
    cases.push_back({p, s});
  }
  Scene j = without_element_damping(make_jelly(64));
  j.params.time_step = h;
  for (std::size_t i = 0; i < j.particles.v.size(); ++i)
    j.particles.v[i] = Vec2(2.0, -3.0) + 4.0 * Vec2(-j.particles.x[i].y(), j.particles.x[i].x());
  cases.push_back({"spinning jelly 64", j});
  return cases;
}

// Converged, the step solves backward Euler's equations: to its tolerance at the
// default, and to a dense solve's answer at a tight one, step after step through
// the contacts; the linearised step is far from both.
TEST(NewtonStep, SolvesBackwardEulerLikeADenseSolve) {
  const double h = 0.05;
  for (const SceneCase& c : undamped_cases(h)) {
    SCOPED_TRACE(c.name);
    Simulation def = implicit(c.scene, kNewtonAuto);
    Simulation tight = implicit(c.scene, kNewtonAuto, 1e-9);
    double worst_default = 0, worst_tight = 0, worst_linearised = 0;
    for (int step = 0; step < 12; ++step) {
      // From the tight run's state: the reference, the tight step and one linearised step.
      const Scene from = tight.scene();
      const double t0 = tight.time();
      const std::vector<Vec2> ref = dense_backward_euler(from, from.particles.x, from.particles.v, t0 + h, h);
      Simulation lin = implicit(from, 1);
      ASSERT_TRUE(lin.step());
      ASSERT_TRUE(tight.step());
      for (std::size_t i = 0; i < ref.size(); ++i) {
        worst_tight = std::max(worst_tight, (tight.scene().particles.v[i] - ref[i]).norm());
        worst_linearised = std::max(worst_linearised, (lin.scene().particles.v[i] - ref[i]).norm());
      }
      // The default tolerance: the residual criterion holds, computed from the definitions.
      const std::vector<Vec2> x0 = def.scene().particles.x, v0 = def.scene().particles.v;
      ASSERT_TRUE(def.step());
      ForceSystem fs(def.scene());
      const Eigen::VectorXd g = residual(def.scene(), fs, x0, v0, def.scene().particles.v, def.time(), h);
      const Criterion k = criterion(def.scene(), g, v0, def.scene().particles.v, h);
      EXPECT_LE(k.residual, kDefaultNewtonTolerance * k.scale) << "step " << step;
      worst_default = std::max(worst_default, k.residual / k.scale);
      EXPECT_TRUE(def.last_solve()->newton_converged);
    }
    std::printf(
        "[ newton   ] %s, h = %.2f: |v - v_dense| tight %.2e, linearised %.2e m/s; default residual %.2e "
        "of its scale\n",
        c.name.c_str(), h, worst_tight, worst_linearised, worst_default);
    EXPECT_LT(worst_tight, 1e-5);
    // What the test tells apart (the triangle's steps are nearly linear: both agree).
    if (c.name != "triangle") {
      EXPECT_GT(worst_linearised, 100.0 * worst_tight);
    }
    EXPECT_EQ(def.solver_summary().newton_unconverged_steps, 0);
  }
}

// Backward Euler solved to convergence dissipates: on scenes with no drag springs
// and no impulses the total energy does not rise across any step, at the large
// steps the implicit method is picked for, with every damping on.
TEST(NewtonStep, TotalEnergyNeverRisesWithoutDriving) {
  struct Case {
    std::string name;
    Scene scene;
  };
  std::vector<Case> cases;
  for (double h : {0.05, 0.13}) {
    Scene o = *make_preset("octagon");
    o.params.time_step = h;
    cases.push_back({"octagon h=" + std::to_string(h), o});
  }
  for (double h : {0.05, 0.1}) {
    Scene j = make_jelly(400);
    j.params.time_step = h;
    cases.push_back({"jelly 400 h=" + std::to_string(h), j});
  }
  Scene chain = *make_preset("chain");
  chain.params.time_step = 0.2;
  cases.push_back({"chain h=0.2", chain});
  Scene gas = *make_preset("gas", PresetOptions{300});
  gas.params.time_step = 0.05;
  cases.push_back({"gas 300 h=0.05", gas});
  for (Case& c : cases) {
    SCOPED_TRACE(c.name);
    ASSERT_TRUE(c.scene.drags.particle.empty());
    Simulation sim = implicit(c.scene, kNewtonAuto);
    double E = sim.energy().total(), worst = -1e300;
    const double E0 = E;
    const int steps = int(std::lround(2.0 / c.scene.params.time_step));
    for (int k = 0; k < steps; ++k) {
      ASSERT_TRUE(sim.step());
      const double E1 = sim.energy().total();
      // Round-off of the energy's sums, and the line search's allowance for it.
      EXPECT_LE(E1, E + 1e-9 * (1.0 + std::abs(E))) << "step " << k;
      worst = std::max(worst, E1 - E);
      E = E1;
    }
    std::printf("[ newton   ] %s: E0 %.4f J -> %.4f J, largest rise across a step %.3e J, %.2f solves a step\n",
                c.name.c_str(), E0, E, worst, sim.solver_summary().mean_linear_solves());
    EXPECT_EQ(sim.solver_summary().newton_unconverged_steps, 0);
  }
  // Control: the linearised step gains energy on the landing jelly at h = 0.1.
  Scene j = make_jelly(400);
  j.params.time_step = 0.1;
  Simulation lin = implicit(j, 1);
  double E = lin.energy().total(), rise = 0;
  for (int k = 0; k < 20; ++k) {
    ASSERT_TRUE(lin.step());
    rise = std::max(rise, lin.energy().total() - E);
    E = lin.energy().total();
  }
  EXPECT_GT(rise, 1.0);
}

// The iterations, line search and inexact solves are deterministic: bit-identical
// on 1 and 2 threads and on the parallel and serial paths, with drag springs,
// repulsion pairs and contacts.
TEST(NewtonStep, BitIdenticalAcrossThreads) {
  // The jelly reaches the floor in its last steps. Under the sanitizers it starts
  // 0.3 lower and reaches it in 4 steps instead of 8.
  const double drop = psys::test::under_sanitizers(0.3, 0.0);
  const int steps = psys::test::under_sanitizers(4, 8);
  Scene s = make_jelly(2500);
  for (Vec2& x : s.particles.x) x.y() -= drop;
  s.params.time_step = 0.02;
  s.toggles.repulsion = true;
  s.params.repulsion_radius = 1.2 * 0.8 / 49.0;
  s.params.repulsion_strength = 1e-3;
  for (std::size_t i = 0; i < s.particles.v.size(); ++i)
    s.particles.v[i] = Vec2(0.0, -4.0) + 3.0 * Vec2(-s.particles.x[i].y(), s.particles.x[i].x());
  s.drags.particle.push_back(2499);
  s.drags.stiffness.push_back(50.0);
  s.drags.damping.push_back(0.1);
  s.drags.path.push_back({Keyframe{0.0, s.particles.x[2499]}, Keyframe{0.2, Vec2(0.8, 0.8)}});
  std::vector<std::unique_ptr<Simulation>> runs;
  for (auto [threads, ex] : {std::pair{1, Execution::always_parallel()}, std::pair{2, Execution::always_parallel()},
                             std::pair{2, Execution{}}})
    runs.push_back(
        std::make_unique<Simulation>(s, implicit_options(kNewtonAuto, kDefaultNewtonTolerance, threads, ex)));
  for (auto& r : runs)
    for (int k = 0; k < steps; ++k) ASSERT_TRUE(r->step());
  EXPECT_GT(runs[0]->solver_summary().newton_iterations, runs[0]->solver_summary().steps);  // Newton iterated
  EXPECT_GT(runs[0]->solver_summary().line_search_evaluations, 0);
  for (std::size_t k = 1; k < runs.size(); ++k) {
    SCOPED_TRACE("run " + std::to_string(k));
    const auto& a = runs[0]->scene().particles;
    const auto& b = runs[k]->scene().particles;
    EXPECT_EQ(std::memcmp(a.x.data(), b.x.data(), a.x.size() * sizeof(Vec2)), 0);
    EXPECT_EQ(std::memcmp(a.v.data(), b.v.data(), a.v.size() * sizeof(Vec2)), 0);
    EXPECT_EQ(runs[0]->solver_summary().cg_iterations, runs[k]->solver_summary().cg_iterations);
    EXPECT_EQ(runs[0]->solver_summary().line_search_evaluations, runs[k]->solver_summary().line_search_evaluations);
  }
}

// A Newton budget too small for the tolerance is reported per step, and stops
// the run with require_convergence; --newton 1 is the linearised step, one solve.
TEST(NewtonStep, CountsAndUnconvergedStepsAreReported) {
  Scene s = make_jelly(400);
  s.params.time_step = 0.1;
  for (std::size_t i = 0; i < s.particles.v.size(); ++i)
    s.particles.v[i] = 10.0 * Vec2(-s.particles.x[i].y(), s.particles.x[i].x());
  {
    Simulation one = implicit(s, 1);
    ASSERT_TRUE(one.step());
    EXPECT_EQ(one.solver_summary().newton_iterations, 1);
    EXPECT_EQ(one.solver_summary().line_search_evaluations, 0);
    EXPECT_EQ(one.solver_summary().newton_unconverged_steps, 0);
  }
  Simulation two = implicit(s, 2, 1e-9);
  ASSERT_TRUE(two.step());
  EXPECT_EQ(two.solver_summary().newton_iterations, 2);
  EXPECT_EQ(two.solver_summary().max_linear_solves, 2);
  EXPECT_EQ(two.solver_summary().newton_unconverged_steps, 1);
  EXPECT_FALSE(two.last_solve()->newton_converged);
  EXPECT_GT(two.last_solve()->newton_residual, 0.0);

  SimulationOptions o{IntegratorKind::implicit_euler};
  o.implicit.newton_iterations = 2;
  o.implicit.newton_tolerance = 1e-9;
  o.require_convergence = true;
  Simulation strict(s, o);
  EXPECT_FALSE(strict.step());
  ASSERT_TRUE(strict.blow_up().has_value());
  EXPECT_NE(strict.blow_up()->reason.find("Newton did not converge"), std::string::npos) << strict.blow_up()->reason;
}

}  // namespace
}  // namespace psys
