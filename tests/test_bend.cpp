// Bending springs (forces/bend.hpp): the kernel against finite differences, by
// hand, through the straight configuration where theta wraps at +-pi, conservation
// of momentum and angular momentum, the system matrix, the chain preset, and
// thread-count independence.
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <vector>
#include "test_draws.hpp"

#include "forces/bend.hpp"
#include "forces/table.hpp"
#include "psys/forces.hpp"
#include "psys/implicit.hpp"
#include "psys/integrator.hpp"
#include "psys/presets.hpp"
#include "psys/scene.hpp"
#include "psys/scene_fields.hpp"
#include "psys/simulation.hpp"

namespace {

using psys::test::uni;

using psys::Index;
using psys::Mat2;
using psys::Vec2;
using X3 = std::array<Vec2, 3>;
constexpr double pi = std::numbers::pi;
const psys::Execution kSerial{4096, std::numeric_limits<std::size_t>::max()};  // every stage serial

// A random triple with arms in [0.1, 1], at angle theta (given) from arm a to arm b.
X3 triple(std::mt19937& g, double theta) {
  const Vec2 j(uni(g, -1, 1), uni(g, -1, 1));
  const double phi = uni(g, -pi, pi), la = uni(g, 0.1, 1.0), lb = uni(g, 0.1, 1.0);
  return {j + la * Vec2(std::cos(phi), std::sin(phi)), j, j + lb * Vec2(std::cos(phi + theta), std::sin(phi + theta))};
}
X3 random_velocities(std::mt19937& g) {
  return {Vec2(uni(g, -2, 2), uni(g, -2, 2)), Vec2(uni(g, -2, 2), uni(g, -2, 2)), Vec2(uni(g, -2, 2), uni(g, -2, 2))};
}

// Central differences of the forces in x (K) or v (D), 6 x 6.
Eigen::Matrix<double, 6, 6> fd_blocks(const X3& x, const X3& v, double kb, double kd, double t0, bool in_v) {
  Eigen::Matrix<double, 6, 6> M;
  const double h = 1e-6;
  for (int c = 0; c < 6; ++c) {
    X3 xp = x, xm = x, vp = v, vm = v;
    (in_v ? vp : xp)[c / 2][c % 2] += h;
    (in_v ? vm : xm)[c / 2][c % 2] -= h;
    const X3 fp = psys::bend::forces(xp, vp, kb, kd, t0), fm = psys::bend::forces(xm, vm, kb, kd, t0);
    for (int r = 0; r < 6; ++r) M(r, c) = (fp[r / 2][r % 2] - fm[r / 2][r % 2]) / (2 * h);
  }
  return M;
}
Eigen::Matrix<double, 6, 6> full(const std::array<Mat2, 9>& B) {
  Eigen::Matrix<double, 6, 6> M;
  for (int p = 0; p < 3; ++p)
    for (int q = 0; q < 3; ++q) M.block<2, 2>(2 * p, 2 * q) = B[3 * p + q];
  return M;
}

// Angles across the whole range, and just either side of the straight line.
std::vector<double> test_angles(std::mt19937& g) {
  std::vector<double> a = {pi - 1e-3, -pi + 1e-3, pi - 0.2, -pi + 0.2, 0.3, -0.3};
  for (int k = 0; k < 30; ++k) a.push_back(uni(g, -pi + 0.01, pi - 0.01));
  return a;
}

TEST(BendKernel, ForcesAreMinusTheEnergyGradient) {
  std::mt19937 g(11);
  for (double theta : test_angles(g)) {
    const X3 x = triple(g, theta);
    // Rest angles near the current one, and the straight +pi (across the wrap).
    for (double t0 : {theta + uni(g, -2.5, 2.5), pi}) {
      t0 = psys::bend::wrap_angle(t0);
      const double kb = uni(g, 0.1, 10.0);
      const X3 f = psys::bend::forces(x, {Vec2::Zero(), Vec2::Zero(), Vec2::Zero()}, kb, 0.0, t0);
      const double h = 1e-6;
      for (int c = 0; c < 6; ++c) {
        X3 xp = x, xm = x;
        xp[c / 2][c % 2] += h;
        xm[c / 2][c % 2] -= h;
        const double dU =
            (psys::bend::energy(xp[0], xp[1], xp[2], kb, t0) - psys::bend::energy(xm[0], xm[1], xm[2], kb, t0)) /
            (2 * h);
        EXPECT_NEAR(f[c / 2][c % 2], -dU, 1e-6 * (1.0 + std::abs(dU))) << "theta " << theta << ", rest " << t0;
      }
    }
  }
}

TEST(BendKernel, JacobiansMatchFiniteDifferences) {
  std::mt19937 g(12);
  double worst = 0.0;
  for (double theta : test_angles(g)) {
    const X3 x = triple(g, theta), v = random_velocities(g);
    const double t0 = psys::bend::wrap_angle(theta + uni(g, -2.5, 2.5));
    const double kb = uni(g, 0.1, 10.0), kd = uni(g, 0.01, 1.0);
    const auto B = psys::bend::blocks(x, v, kb, kd, t0);
    const auto K = full(B.K), D = full(B.D);
    const auto FK = fd_blocks(x, v, kb, kd, t0, false), FD = fd_blocks(x, v, kb, kd, t0, true);
    const double sK = 1.0 + FK.cwiseAbs().maxCoeff(), sD = 1.0 + FD.cwiseAbs().maxCoeff();
    EXPECT_LT((K - FK).cwiseAbs().maxCoeff(), 1e-5 * sK) << "theta " << theta << "\n" << K << "\n" << FK;
    EXPECT_LT((D - FD).cwiseAbs().maxCoeff(), 1e-5 * sD) << "theta " << theta;
    worst = std::max(worst, (K - FK).cwiseAbs().maxCoeff() / sK);
    // Translation invariance: every block row sums to zero.
    for (int p = 0; p < 3; ++p) EXPECT_LT((B.K[3 * p] + B.K[3 * p + 1] + B.K[3 * p + 2]).norm(), 1e-9 * sK);
  }
  RecordProperty("worst_relative_error", std::to_string(worst));
}

TEST(BendKernel, SolverBlocksAreSymmetricNegativeSemidefinite) {
  std::mt19937 g(13);
  for (double theta : test_angles(g)) {
    const X3 x = triple(g, theta), v = random_velocities(g);
    const double t0 = psys::bend::wrap_angle(theta + uni(g, -2.5, 2.5));
    const auto S = psys::bend::blocks(x, v, 3.0, 0.5, t0, psys::JacobianMode::solver);
    for (const auto& B : {full(S.K), full(S.D)}) {
      EXPECT_LT((B - B.transpose()).cwiseAbs().maxCoeff(), 1e-12 * (1.0 + B.cwiseAbs().maxCoeff()));
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> es(B);
      EXPECT_LT(es.eigenvalues().maxCoeff(), 1e-9 * (1.0 + B.cwiseAbs().maxCoeff()));
    }
    // At rest (delta = 0, v = 0) the solver blocks are the exact ones.
    const X3 zero{Vec2::Zero(), Vec2::Zero(), Vec2::Zero()};
    const double here = psys::bend_angle(x[0], x[1], x[2]);
    const auto E0 = psys::bend::blocks(x, zero, 3.0, 0.5, here),
               S0 = psys::bend::blocks(x, zero, 3.0, 0.5, here, psys::JacobianMode::solver);
    EXPECT_LT((full(E0.K) - full(S0.K)).cwiseAbs().maxCoeff(), 1e-9 * (1.0 + full(E0.K).cwiseAbs().maxCoeff()));
  }
}

// A right angle by hand: i = (1, 0), j = 0, k = (0, 1), theta = pi/2; with rest 0
// the bend closes the angle: f_i = (0, k_b pi/2), f_k = (k_b pi/2, 0), f_j = -(f_i + f_k).
TEST(BendKernel, RightAngleByHand) {
  const X3 x = {Vec2(1, 0), Vec2(0, 0), Vec2(0, 1)};
  EXPECT_NEAR(psys::bend_angle(x[0], x[1], x[2]), pi / 2, 1e-15);
  const X3 f = psys::bend::forces(x, {Vec2::Zero(), Vec2::Zero(), Vec2::Zero()}, 2.0, 0.0, 0.0);
  EXPECT_NEAR(f[0].x(), 0.0, 1e-14);
  EXPECT_NEAR(f[0].y(), pi, 1e-14);
  EXPECT_NEAR(f[2].x(), pi, 1e-14);
  EXPECT_NEAR(f[2].y(), 0.0, 1e-14);
  EXPECT_NEAR((f[0] + f[1] + f[2]).norm(), 0.0, 1e-14);
  EXPECT_NEAR(psys::bend::energy(x[0], x[1], x[2], 2.0, 0.0), 0.25 * pi * pi, 1e-14);
  // Damping alone: opening the angle at rate 1 (k moving along -x at unit speed)
  // is resisted by -k_d (dtheta/dt) g.
  const X3 v = {Vec2::Zero(), Vec2::Zero(), Vec2(-1, 0)};
  const X3 fd = psys::bend::forces(x, v, 0.0, 0.5, pi / 2);
  EXPECT_NEAR(fd[2].x(), 0.5, 1e-14);  // g_k = (-1, 0), dtheta/dt = 1
  // A particle on the hinge: no force, no blocks.
  const X3 degenerate = {Vec2(0, 0), Vec2(0, 0), Vec2(0, 1)};
  for (const Vec2& fi : psys::bend::forces(degenerate, v, 2.0, 0.5, 0.0)) EXPECT_EQ(fi, Vec2::Zero());
}

// Near the straight line theta jumps between +pi and -pi, but delta, the energy
// and the forces are continuous across it.
TEST(BendKernel, ContinuousThroughTheStraightLine) {
  const double kb = 1.0;
  auto at = [&](double theta) { return X3{Vec2(-1, 0), Vec2(0, 0), Vec2(std::cos(theta - pi), std::sin(theta - pi))}; };
  const X3 zero{Vec2::Zero(), Vec2::Zero(), Vec2::Zero()};
  for (double e : {1e-3, 1e-6, 1e-9}) {
    const X3 a = at(pi - e), b = at(pi + e);  // angle just below +pi, and just above -pi
    EXPECT_GT(psys::bend_angle(a[0], a[1], a[2]), 0.0);
    EXPECT_LT(psys::bend_angle(b[0], b[1], b[2]), 0.0);
    EXPECT_NEAR(psys::bend::energy(a[0], a[1], a[2], kb, pi), 0.5 * e * e, 1e-12);
    EXPECT_NEAR(psys::bend::energy(b[0], b[1], b[2], kb, pi), 0.5 * e * e, 1e-12);
    const X3 fa = psys::bend::forces(a, zero, kb, 0.0, pi), fb = psys::bend::forces(b, zero, kb, 0.0, pi);
    // Mirror images: the restoring forces on k point opposite ways across the line.
    EXPECT_NEAR(fa[2].y(), -fb[2].y(), 1e-12);
    EXPECT_GT(std::abs(fa[2].y()), 0.5 * e);
  }
  EXPECT_EQ(psys::bend_angle(Vec2(-1, 0), Vec2(0, 0), Vec2(1, 0)), pi);  // straight is +pi, never -pi
}

// Internal forces: no net force and no net torque about the origin.
TEST(BendKernel, ConservesMomentumAndAngularMomentum) {
  std::mt19937 g(14);
  for (double theta : test_angles(g)) {
    const X3 x = triple(g, theta), v = random_velocities(g);
    const X3 f = psys::bend::forces(x, v, 2.0, 0.3, psys::bend::wrap_angle(theta + 1.0));
    const Vec2 F = f[0] + f[1] + f[2];
    double torque = 0.0;
    for (int p = 0; p < 3; ++p) torque += x[p].x() * f[p].y() - x[p].y() * f[p].x();
    const double s = 1.0 + f[0].norm() + f[1].norm() + f[2].norm();
    EXPECT_LT(F.norm(), 1e-12 * s);
    EXPECT_LT(std::abs(torque), 1e-11 * s);
  }
}

// A rope of n particles with bends along it, bent into an arc.
psys::Scene bent_rope(int n, double kb, double kd) {
  psys::Scene s;
  s.name = "rope";
  s.toggles.external = psys::ExternalForce::none;
  s.toggles.collisions = psys::CollisionMode::none;
  s.params.viscous_damping = 0.0;
  for (int i = 0; i < n; ++i) {
    const double a = 0.8 * pi * i / (n - 1);
    s.particles.add(Vec2(0.5 * std::cos(a), 0.5 * std::sin(a)), Vec2(0.01 * std::sin(3.0 * i), 0.0), 0.1, 0.01, false);
  }
  for (Index i = 0; i + 1 < n; ++i) s.add_spring(i, i + 1);
  s.params.bending_stiffness = kb;
  s.params.bending_damping = kd;
  for (Index i = 0; i + 2 < n; ++i) {
    psys::fields::add_element(s, psys::fields::array<psys::Bends>(), i, i + 1, i + 2);
    s.bends.rest_angle.back() = pi;  // straight at rest
  }
  return s;
}

TEST(BendForceSystem, ParallelEqualsSerialBitForBit) {
  const psys::Scene s = bent_rope(60000, 0.05, 0.01);
  psys::ForceSystem serial(s, kSerial), parallel(s, psys::Execution::always_parallel());
  const psys::ForceState st{0.0, s.particles.x, s.particles.v};
  std::vector<Vec2> f1(s.particles.x.size()), f2(s.particles.x.size());
  serial.forces(st, f1);
  parallel.forces(st, f2);
  ASSERT_EQ(f1, f2);
  EXPECT_NE(f1[100], Vec2::Zero());
  psys::JacobianBlocks J1, J2;
  serial.jacobians(st, J1);
  parallel.jacobians(st, J2);
  EXPECT_EQ(J1.of(psys::ForceKind::bend).K, J2.of(psys::ForceKind::bend).K);
  std::vector<Vec2> y1(f1.size()), y2(f1.size());
  serial.apply(J1, psys::ForceSystem::Part::D, s.particles.v, y1);
  parallel.apply(J2, psys::ForceSystem::Part::D, s.particles.v, y2);
  EXPECT_EQ(y1, y2);
  EXPECT_EQ(serial.energy(st).potential, parallel.energy(st).potential);
}

// apply() and the assembled system matrix agree with the dense blocks; the matrix
// pattern gains the bends' couplings when they start to act.
TEST(BendForceSystem, MatrixAndProductsMatchTheDenseBlocks) {
  psys::Scene s = bent_rope(12, 0.0, 0.0);
  psys::ForceSystem fs(s);
  psys::SystemMatrix A(fs);
  const auto version_without = A.pattern_version();
  EXPECT_FALSE(psys::active_forces(s).has(psys::ForceKind::bend));  // all at zero: off
  for (Index b = 0; b < s.bends.size(); ++b) {
    s.bends.stiffness[b] = 0.05;
    s.bends.damping[b] = 0.01;
  }
  ASSERT_TRUE(psys::active_forces(s).has(psys::ForceKind::bend));
  const psys::ForceState st{0.0, s.particles.x, s.particles.v};
  psys::JacobianBlocks J;
  fs.jacobians(st, J, psys::JacobianMode::solver);
  const double h = 0.01;
  A.assemble(kSerial, J, h);
  EXPECT_NE(A.pattern_version(), version_without);
  const Index n = s.particles.size();
  Eigen::MatrixXd M = Eigen::MatrixXd::Zero(2 * n, 2 * n);
  for (Index i = 0; i < n; ++i) M.block<2, 2>(2 * i, 2 * i) = s.particles.mass[i] * Mat2::Identity();
  const Eigen::MatrixXd expected = M - h * J.dense_D(s) - h * h * J.dense_K(s);
  EXPECT_LT((A.to_dense() - expected).cwiseAbs().maxCoeff(), 1e-13 * expected.cwiseAbs().maxCoeff());
  // K v and D v without the matrix.
  Eigen::VectorXd v(2 * n);
  for (Index i = 0; i < n; ++i) v.segment<2>(2 * i) = s.particles.v[i] + Vec2(0.1 * i, -0.2);
  std::vector<Vec2> vv(n), y(n);
  for (Index i = 0; i < n; ++i) vv[i] = v.segment<2>(2 * i);
  for (auto part : {psys::ForceSystem::Part::K, psys::ForceSystem::Part::D}) {
    fs.apply(J, part, vv, y);
    const Eigen::VectorXd ref = (part == psys::ForceSystem::Part::K ? J.dense_K(s) : J.dense_D(s)) * v;
    for (Index i = 0; i < n; ++i) EXPECT_LT((y[i] - ref.segment<2>(2 * i)).norm(), 1e-12 * (1.0 + ref.norm()));
  }
}

// Undamped bending and springs, no gravity: velocity Verlet keeps the energy of a
// swinging rope bounded and close to its start; with bending damping it decays.
TEST(BendDynamics, EnergyIsConservedWithoutDampingAndDecaysWithIt) {
  for (double kd : {0.0, 0.002}) {
    psys::Scene s = bent_rope(20, 0.05, kd);
    for (auto& d : s.springs.damping) d = 0.0;
    psys::SimulationOptions o;
    o.integrator = psys::IntegratorKind::verlet;
    psys::Simulation sim(std::move(s), o);
    const double E0 = sim.energy().total();
    double lo = E0, hi = E0;
    for (int k = 0; k < 3000; ++k) {
      ASSERT_TRUE(sim.step()) << "step " << k;
      const double E = sim.energy().total();
      lo = std::min(lo, E);
      hi = std::max(hi, E);
    }
    EXPECT_GT(sim.energy().potential[int(psys::ForceKind::bend)], 0.0);
    if (kd == 0.0)
      EXPECT_LT(hi - lo, 1e-3 * E0) << "undamped: the energy drifts";
    else
      EXPECT_LT(sim.energy().total(), 0.8 * E0) << "damped: the energy does not decay";
  }
}

// The chain preset carries bends that are off by default (the course scene is the
// same); with a bending stiffness the falling chain bends less: the largest total
// bend sum |delta| over its first second shrinks.
TEST(BendChain, OffByDefaultAndStifferWithStiffness) {
  const psys::Scene chain = *psys::make_preset("chain");
  ASSERT_EQ(chain.bends.size(), 8);
  EXPECT_FALSE(psys::active_forces(chain).has(psys::ForceKind::bend));
  auto largest_total_bend = [&](double kb, psys::IntegratorKind integrator) {
    psys::Scene s = chain;
    for (auto& k : s.bends.stiffness) k = kb;
    psys::SimulationOptions o;
    o.integrator = integrator;
    psys::Simulation sim(std::move(s), o);
    double largest = 0.0;
    for (int k = 0; k < 1000; ++k) {
      EXPECT_TRUE(sim.step());
      const auto& x = sim.scene().particles.x;
      const auto& b = sim.scene().bends;
      double total = 0.0;
      for (Index e = 0; e < b.size(); ++e)
        total += std::abs(
            psys::bend::wrap_angle(psys::bend_angle(x[b.ijk[e][0]], x[b.ijk[e][1]], x[b.ijk[e][2]]) - b.rest_angle[e]));
      largest = std::max(largest, total);
    }
    return largest;
  };
  for (auto integrator : {psys::IntegratorKind::symplectic_euler, psys::IntegratorKind::implicit_euler}) {
    const double rope = largest_total_bend(0.0, integrator);
    EXPECT_GT(rope, 1.0);  // the course chain whips
    EXPECT_LT(largest_total_bend(0.05, integrator), 0.95 * rope);
    EXPECT_LT(largest_total_bend(1.0, integrator), 0.8 * rope);
  }
}

TEST(ForceKinds, TheTableIsInKindOrder) {
  const auto kinds = psys::detail::force_kinds();
  ASSERT_EQ(kinds.size(), std::size_t(psys::kForceKindCount));
  for (int k = 0; k < psys::kForceKindCount; ++k) {
    EXPECT_EQ(int(kinds[std::size_t(k)]->kind), k) << psys::to_string(psys::ForceKind(k));
    if (kinds[std::size_t(k)]->shape == psys::detail::Shape::element) {
      const auto& el = kinds[std::size_t(k)]->element;
      EXPECT_TRUE(el.count && el.corners && el.acts && el.forces && el.blocks);
      EXPECT_TRUE(!el.two_body || el.arity == 2) << "a two-body kind has two particles";
    }
  }
}

}  // namespace
