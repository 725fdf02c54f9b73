// Implicit Euler: the solver Jacobians (PSD projections), the matrix-free products,
// the assembled system matrix, PCG against a direct sparse solver, stability against
// Verlet, locked particles, determinism, Newton iterations, convergence reporting and
// the order of accuracy.
#include <gtest/gtest.h>

#include "test_scenes.hpp"

#include <Eigen/Eigenvalues>
#include <Eigen/SparseCholesky>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <map>
#include <numbers>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "psys/block_csr.hpp"
#include "psys/execution.hpp"
#include "psys/forces.hpp"
#include "psys/implicit.hpp"
#include "psys/integrator.hpp"
#include "psys/presets.hpp"
#include "psys/scene.hpp"
#include "psys/simulation.hpp"
#include "psys/stability.hpp"
#include "test_draws.hpp"

namespace {

using namespace psys;

// ---------------------------------------------------------------------------------
// Helpers.

// Triangle t's nine blocks, (a, b) at 3 a + b.
std::array<Mat2, 9> triangle_blocks(const JacobianBlocks& J, std::size_t t) {
  std::array<Mat2, 9> B;
  for (std::size_t k = 0; k < 9; ++k) B[k] = J.of(ForceKind::area).K[9 * t + k];
  return B;
}

Eigen::VectorXd flatten(const std::vector<Vec2>& v) {
  Eigen::VectorXd r(2 * Eigen::Index(v.size()));
  for (std::size_t i = 0; i < v.size(); ++i) r.segment<2>(2 * Eigen::Index(i)) = v[i];
  return r;
}

std::vector<Vec2> unflatten(const Eigen::VectorXd& r) {
  std::vector<Vec2> v(std::size_t(r.size() / 2));
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = r.segment<2>(2 * Eigen::Index(i));
  return v;
}

// Largest absolute entry, at least 1e-300 (a scale for relative tolerances).
double scale_of(const Eigen::MatrixXd& A) { return std::max(A.cwiseAbs().maxCoeff(), 1e-300); }

// A random scene with every force kind that has a Jacobian: particles scattered over
// (and slightly beyond) the box so that some touch the walls, springs with rest
// lengths 0.5..1.5 times their current length (stretched and compressed), triangles
// whose rest area is a random multiple of the current one, some with the opposite
// sign (inverted), repulsion with a cut-off large enough that many pairs interact,
// drag springs on scripted paths (evaluated mid-path, where the target moves), and a
// few locked particles.
struct RandomScene {
  Scene scene;
  std::vector<Vec2> x, v;
  double t = 0.25;
};

RandomScene random_scene(unsigned seed, bool center_force) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  auto uni = [&](double a, double b) { return a + (b - a) * U(rng); };
  RandomScene r;
  Scene& s = r.scene;
  s.name = "random";
  s.add_box_walls();
  s.toggles.external = center_force ? ExternalForce::center : ExternalForce::gravity;
  s.toggles.collisions = CollisionMode::force;
  s.toggles.area = true;
  s.toggles.repulsion = true;
  s.params.repulsion_radius = 0.6;
  s.params.repulsion_strength = 2.0;
  s.params.viscous_damping = 0.3;
  const Index n = 14;
  for (Index i = 0; i < n; ++i) {
    const Vec2 x(uni(-1.02, 1.02), uni(-1.02, 1.02));
    const Vec2 v(uni(-2.0, 2.0), uni(-2.0, 2.0));
    s.particles.add(x, v, uni(0.05, 0.2), uni(0.02, 0.08), i % 5 == 3);
  }
  std::uniform_int_distribution<Index> pick(0, n - 1);
  for (int k = 0; k < 24; ++k) {
    Index i = pick(rng), j = pick(rng);
    while (j == i) j = pick(rng);
    s.add_spring(i, j);
    s.springs.rest.back() *= uni(0.5, 1.5);
    s.springs.stiffness.back() = uni(100.0, 2000.0);
    s.springs.damping.back() = uni(0.1, 3.0);
  }
  for (int k = 0; k < 10; ++k) {
    Index a = pick(rng), b = pick(rng), c = pick(rng);
    while (b == a) b = pick(rng);
    while (c == a || c == b) c = pick(rng);
    s.add_triangle(a, b, c);
    // A rest area of either sign: where it is opposite to the current one, the
    // triangle is inverted.
    s.triangles.rest_area.back() *= (k % 3 == 0 ? -1.0 : 1.0) * uni(0.3, 1.7);
    s.triangles.stiffness.back() = uni(1e3, 1e5);
  }
  for (int k = 0; k < 3; ++k) {
    s.drags.particle.push_back(pick(rng));
    s.drags.stiffness.push_back(uni(100.0, 1000.0));
    s.drags.damping.push_back(uni(0.5, 2.0));
    s.drags.path.push_back({Keyframe{0.0, Vec2(uni(-1, 1), uni(-1, 1))}, Keyframe{0.5, Vec2(uni(-1, 1), uni(-1, 1))}});
  }
  r.x = s.particles.x;
  r.v = s.particles.v;
  return r;
}

// Checks that the element matrix K is symmetric and that -K is positive
// semi-definite (eigenvalues of K <= round-off). Returns the largest eigenvalue of
// the symmetric part (for counting the exact-mode violations).
double max_eigenvalue_of_symmetric_part(const Eigen::MatrixXd& K) {
  const Eigen::MatrixXd S = 0.5 * (K + K.transpose());
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(S, Eigen::EigenvaluesOnly);
  return es.eigenvalues().maxCoeff();
}

void expect_symmetric_nsd(const Eigen::MatrixXd& K, const std::string& what) {
  const double sc = scale_of(K);
  EXPECT_LE((K - K.transpose()).cwiseAbs().maxCoeff(), 1e-14 * sc) << what << " is not symmetric:\n" << K;
  const double lmax = max_eigenvalue_of_symmetric_part(K);
  EXPECT_LE(lmax, 1e-12 * sc) << what << ": -K has the negative eigenvalue " << -lmax << ":\n" << K;
}

// The full matrix of a two-particle element [[B, -B], [-B, B]].
Eigen::MatrixXd two_particle(const Mat2& B) {
  Eigen::MatrixXd F(4, 4);
  F << B, -B, -B, B;
  return F;
}

Eigen::MatrixXd triangle_full(const std::array<Mat2, 9>& K) {
  Eigen::MatrixXd F(6, 6);
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) F.block<2, 2>(2 * a, 2 * b) = K[std::size_t(3 * a + b)];
  return F;
}

void expect_mat_near(const Mat2& a, const Mat2& b, double tol, const std::string& what) {
  EXPECT_LE((a - b).cwiseAbs().maxCoeff(), tol) << what << ":\n" << a << "\nvs\n" << b;
}

// M - h D - h^2 K from the dense per-force Jacobians, with the constraint filter.
Eigen::MatrixXd reference_system(const Scene& scene, const JacobianBlocks& J, double h) {
  const Index n = scene.particles.size();
  Eigen::MatrixXd A = -h * J.dense_D(scene) - h * h * J.dense_K(scene);
  for (Index i = 0; i < n; ++i) A.block<2, 2>(2 * i, 2 * i) += scene.particles.mass[std::size_t(i)] * Mat2::Identity();
  for (Index i = 0; i < n; ++i)
    if (scene.particles.locked[std::size_t(i)]) {
      A.middleRows(2 * i, 2).setZero();
      A.middleCols(2 * i, 2).setZero();
      A.block<2, 2>(2 * i, 2 * i).setIdentity();
    }
  return A;
}

// ---------------------------------------------------------------------------------
// 1. Solver Jacobians: symmetric, -K and -D PSD per element; equal to the exact
// blocks where the projected terms vanish.

TEST(ImplicitSolverJacobians, ElementBlocksAreSymmetricNegativeSemiDefinite) {
  int compressed = 0, exact_spring_violations = 0, exact_triangle_violations = 0, inverted = 0;
  int exact_pair_violations = 0, pairs = 0, contacts = 0;
  for (unsigned seed = 1; seed <= 20; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    const RandomScene rs = random_scene(seed, seed % 2 == 0);
    const Scene& sc = rs.scene;
    ForceSystem fs(sc);
    const ForceState st{rs.t, rs.x, rs.v};
    JacobianBlocks S, E;
    fs.jacobians(st, S, JacobianMode::solver);
    fs.jacobians(st, E, JacobianMode::exact);
    ASSERT_EQ(S.of(psys::ForceKind::spring).K.size(), std::size_t(sc.springs.size()));
    ASSERT_EQ((S.of(psys::ForceKind::area).K.size() / 9), std::size_t(sc.triangles.size()));
    ASSERT_EQ(S.of(psys::ForceKind::drag).K.size(), std::size_t(sc.drags.size()));
    ASSERT_EQ(S.pair_ij, E.pair_ij);

    for (std::size_t i = 0; i < S.particle_K.size(); ++i) {
      expect_symmetric_nsd(S.particle_K[i], "particle K " + std::to_string(i));
      expect_symmetric_nsd(S.particle_D[i], "particle D " + std::to_string(i));
      // The per-particle kinds are not projected at all.
      EXPECT_EQ(S.particle_K[i], E.particle_K[i]);
      EXPECT_EQ(S.particle_D[i], E.particle_D[i]);
      if (S.particle_K[i] != Mat2::Zero() && sc.toggles.external != ExternalForce::center) ++contacts;
    }
    for (std::size_t s = 0; s < S.of(psys::ForceKind::spring).K.size(); ++s) {
      const std::string w = "spring " + std::to_string(s);
      expect_symmetric_nsd(two_particle(S.of(psys::ForceKind::spring).K[s]), w + " K");
      expect_symmetric_nsd(two_particle(S.of(psys::ForceKind::spring).D[s]), w + " D");
      const auto [i, j] = sc.springs.ij[s];
      if ((rs.x[std::size_t(i)] - rs.x[std::size_t(j)]).norm() < sc.springs.rest[s]) ++compressed;
      if (max_eigenvalue_of_symmetric_part(two_particle(E.of(psys::ForceKind::spring).K[s])) >
          1e-9 * E.of(psys::ForceKind::spring).K[s].norm())
        ++exact_spring_violations;
    }
    for (std::size_t t = 0; t < (S.of(psys::ForceKind::area).K.size() / 9); ++t) {
      expect_symmetric_nsd(triangle_full(triangle_blocks(S, t)), "triangle " + std::to_string(t));
      const auto& c = sc.triangles.ijk[t];
      const double A = signed_area(rs.x[std::size_t(c[0])], rs.x[std::size_t(c[1])], rs.x[std::size_t(c[2])]);
      if (A * sc.triangles.rest_area[t] < 0.0) ++inverted;
      const Eigen::MatrixXd Ef = triangle_full(triangle_blocks(E, t));
      if (max_eigenvalue_of_symmetric_part(Ef) > 1e-9 * scale_of(Ef)) ++exact_triangle_violations;
    }
    for (std::size_t p = 0; p < S.pair_K.size(); ++p) {
      expect_symmetric_nsd(two_particle(S.pair_K[p]), "pair " + std::to_string(p));
      if (max_eigenvalue_of_symmetric_part(two_particle(E.pair_K[p])) > 1e-9 * E.pair_K[p].norm())
        ++exact_pair_violations;
      ++pairs;
    }
    for (std::size_t d = 0; d < S.of(psys::ForceKind::drag).K.size(); ++d) {
      expect_symmetric_nsd(S.of(psys::ForceKind::drag).K[d], "drag K " + std::to_string(d));
      expect_symmetric_nsd(S.of(psys::ForceKind::drag).D[d], "drag D " + std::to_string(d));
    }
    // The assembled solver Jacobians are then negative semi-definite as a whole.
    const Eigen::MatrixXd K = S.dense_K(sc), D = S.dense_D(sc);
    expect_symmetric_nsd(K, "dense solver K");
    expect_symmetric_nsd(D, "dense solver D");
  }
  std::printf(
      "[ solverJ  ] 20 scenes: %d compressed springs, %d inverted triangles, %d pairs, %d wall contacts; exact -K "
      "not PSD: %d springs, %d triangles, %d pairs\n",
      compressed, inverted, pairs, contacts, exact_spring_violations, exact_triangle_violations, exact_pair_violations);
  // The configurations do exercise the projections: the exact blocks fail there.
  EXPECT_GT(compressed, 20);
  EXPECT_GT(inverted, 10);
  EXPECT_GT(pairs, 100);
  EXPECT_GT(contacts, 5);
  EXPECT_GT(exact_spring_violations, 20);
  EXPECT_GT(exact_triangle_violations, 20);
  EXPECT_EQ(exact_pair_violations, pairs);  // phi/r (I - n n^T) is always positive inside R
}

TEST(ImplicitSolverJacobians, EqualExactBlocksWhereProjectedTermsVanish) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  for (int trial = 0; trial < 50; ++trial) {
    SCOPED_TRACE("trial " + std::to_string(trial));
    Scene s;
    s.toggles.external = ExternalForce::none;
    s.toggles.collisions = CollisionMode::none;
    s.toggles.area = true;
    const Vec2 common(U(rng), U(rng));  // all particles move together: zero relative velocity
    for (int i = 0; i < 5; ++i) s.particles.add(Vec2(U(rng), U(rng)), common, 0.1, 0.03, false);
    s.add_spring(0, 1);  // at rest length
    s.add_spring(1, 2);
    s.springs.rest.back() *= 0.5 + 0.4 * (U(rng) + 1.0) / 2.0;  // stretched: (1 - L/l) > 0, no clamp
    s.add_triangle(0, 1, 2);                                    // at rest area
    s.add_triangle(2, 3, 4);                                    // deformed (a control below)
    s.triangles.rest_area.back() *= 0.7;
    s.triangles.stiffness.back() = 1e4;
    // A drag spring (L = 0: never clamped) whose target moves with the particle.
    s.drags.particle.push_back(3);
    s.drags.stiffness.push_back(500.0);
    s.drags.damping.push_back(2.0);
    const Vec2 y0 = s.particles.x[3] + Vec2(0.1 * U(rng), 0.1 * U(rng));
    s.drags.path.push_back({Keyframe{0.0, y0}, Keyframe{1.0, y0 + common}});

    ForceSystem fs(s);
    const ForceState st{0.5, s.particles.x, s.particles.v};
    JacobianBlocks S, E;
    fs.jacobians(st, S, JacobianMode::solver);
    fs.jacobians(st, E, JacobianMode::exact);
    for (std::size_t k = 0; k < 2; ++k) {
      const double sc = E.of(psys::ForceKind::spring).K[k].cwiseAbs().maxCoeff();
      expect_mat_near(S.of(psys::ForceKind::spring).K[k], E.of(psys::ForceKind::spring).K[k], 1e-13 * sc,
                      "spring K " + std::to_string(k));
      expect_mat_near(S.of(psys::ForceKind::spring).D[k], E.of(psys::ForceKind::spring).D[k], 1e-13 * sc,
                      "spring D " + std::to_string(k));
    }
    for (int b = 0; b < 9; ++b) {
      const double sc = E.of(psys::ForceKind::area).K[9 * (0) + (std::size_t(b))].cwiseAbs().maxCoeff() + 1e-300;
      expect_mat_near(S.of(psys::ForceKind::area).K[9 * (0) + (std::size_t(b))],
                      E.of(psys::ForceKind::area).K[9 * (0) + (std::size_t(b))], 1e-13 * sc,
                      "triangle at rest block " + std::to_string(b));
    }
    expect_mat_near(S.of(psys::ForceKind::drag).K[0], E.of(psys::ForceKind::drag).K[0],
                    1e-13 * E.of(psys::ForceKind::drag).K[0].cwiseAbs().maxCoeff(), "drag K");
    expect_mat_near(S.of(psys::ForceKind::drag).D[0], E.of(psys::ForceKind::drag).D[0],
                    1e-13 * E.of(psys::ForceKind::drag).D[0].cwiseAbs().maxCoeff(), "drag D");

    // Control: off its rest area the triangle's blocks do differ, by exactly the
    // dropped -k_A (A - A0) H term.
    const auto& c = s.triangles.ijk[1];
    const double e = signed_area(s.particles.x[std::size_t(c[0])], s.particles.x[std::size_t(c[1])],
                                 s.particles.x[std::size_t(c[2])]) -
                     s.triangles.rest_area[1];
    const Eigen::MatrixXd dK = triangle_full(triangle_blocks(E, 1)) - triangle_full(triangle_blocks(S, 1));
    EXPECT_GT(dK.norm(), 0.0);
    Mat2 H01;
    H01 << 0.0, 0.5, -0.5, 0.0;
    expect_mat_near(dK.block<2, 2>(0, 2), -1e4 * e * H01, 1e-9 * std::abs(1e4 * e), "dropped H_01 term");
    expect_mat_near(dK.block<2, 2>(2, 0), -1e4 * e * H01.transpose(), 1e-9 * std::abs(1e4 * e), "dropped H_10 term");
    expect_mat_near(dK.block<2, 2>(0, 0), Mat2::Zero(), 1e-9 * std::abs(1e4 * e), "H_00 = 0");
  }
  // A compressed spring: the solver drops the negative (1 - L/l) P part.
  Scene s;
  s.particles.add(Vec2(0, 0), Vec2::Zero(), 0.1, 0.03, false);
  s.particles.add(Vec2(0.3, 0.4), Vec2::Zero(), 0.1, 0.03, false);
  s.add_spring(0, 1);
  s.springs.rest[0] = 1.0;  // l = 0.5
  ForceSystem fs(s);
  JacobianBlocks S, E;
  fs.jacobians(ForceState{0, s.particles.x, s.particles.v}, S, JacobianMode::solver);
  fs.jacobians(ForceState{0, s.particles.x, s.particles.v}, E, JacobianMode::exact);
  const Vec2 u(0.6, 0.8);
  const Mat2 uu = u * u.transpose();
  expect_mat_near(S.of(psys::ForceKind::spring).K[0], -1000.0 * uu, 1e-12, "compressed spring solver K");
  expect_mat_near(E.of(psys::ForceKind::spring).K[0], -1000.0 * (uu + (1.0 - 1.0 / 0.5) * (Mat2::Identity() - uu)),
                  1e-12, "compressed spring exact K");
}

// ---------------------------------------------------------------------------------
// 2. ForceSystem::apply equals the dense product.

TEST(ImplicitApply, MatchesDenseJacobianTimesVector) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> N(0.0, 1.0);
  for (unsigned seed = 100; seed < 110; ++seed) {
    const RandomScene rs = random_scene(seed, seed % 2 == 1);
    for (JacobianMode mode : {JacobianMode::solver, JacobianMode::exact})
      for (Execution ex : {Execution{}, Execution::always_parallel()}) {
        SCOPED_TRACE("seed " + std::to_string(seed) + (mode == JacobianMode::solver ? " solver" : " exact") +
                     (ex.serial_below == 0 ? " parallel" : " serial"));
        ForceSystem fs(rs.scene, ex);
        JacobianBlocks J;
        fs.jacobians(ForceState{rs.t, rs.x, rs.v}, J, mode);
        ASSERT_FALSE(J.pair_K.empty());
        ASSERT_FALSE(J.of(psys::ForceKind::drag).K.empty());
        ASSERT_FALSE(J.of(psys::ForceKind::area).K.empty());
        std::vector<Vec2> v(rs.x.size()), y(rs.x.size(), Vec2::Constant(std::nan("")));
        for (Vec2& vi : v) vi = Vec2(N(rng), N(rng));
        const Eigen::VectorXd vv = flatten(v);
        for (ForceSystem::Part part : {ForceSystem::Part::K, ForceSystem::Part::D}) {
          const Eigen::MatrixXd A = part == ForceSystem::Part::K ? J.dense_K(rs.scene) : J.dense_D(rs.scene);
          fs.apply(J, part, v, y);
          const Eigen::VectorXd ref = A * vv;
          const double err = (flatten(y) - ref).cwiseAbs().maxCoeff();
          EXPECT_LE(err, 1e-12 * scale_of(A) * vv.cwiseAbs().maxCoeff())
              << (part == ForceSystem::Part::K ? "K" : "D") << " v";
          EXPECT_GT(ref.norm(), 0.0);
        }
      }
  }
}

// ---------------------------------------------------------------------------------
// 3. SystemMatrix: assembly, the filter, multiply, fixed pattern.

TEST(ImplicitSystemMatrix, AssembledMatrixEqualsDenseReference) {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> N(0.0, 1.0);
  for (unsigned seed = 200; seed < 210; ++seed) {
    for (double h : {1e-3, 0.02}) {
      SCOPED_TRACE("seed " + std::to_string(seed) + " h " + std::to_string(h));
      const RandomScene rs = random_scene(seed, seed % 2 == 0);
      const Scene& sc = rs.scene;
      ForceSystem fs(sc);
      JacobianBlocks J;
      fs.jacobians(ForceState{rs.t, rs.x, rs.v}, J, JacobianMode::solver);
      ASSERT_FALSE(J.pair_ij.empty());
      SystemMatrix A(fs);
      A.assemble(Execution{}, J, h);
      const Eigen::MatrixXd ref = reference_system(sc, J, h);
      const Eigen::MatrixXd got = A.to_dense();
      const double sc_ = scale_of(ref);
      EXPECT_LE((got - ref).cwiseAbs().maxCoeff(), 1e-13 * sc_);
      // Pairs live in the second matrix, one block per pair and side.
      EXPECT_EQ(A.pairs().blocks(), Index(2 * J.pair_ij.size()));
      EXPECT_EQ(A.pairs().row_start, J.pair_start);
      // SPD (the whole point of the solver blocks).
      EXPECT_LE((got - got.transpose()).cwiseAbs().maxCoeff(), 1e-14 * sc_);
      Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(got, Eigen::EigenvaluesOnly);
      EXPECT_GT(es.eigenvalues().minCoeff(), 0.0);

      // The same with the parallel row gather.
      SystemMatrix B(fs);
      B.assemble(Execution::always_parallel(), J, h);
      EXPECT_EQ(B.to_dense(), got);

      // multiply == dense product for x = 0 at locked particles.
      std::vector<Vec2> x(rs.x.size()), y(rs.x.size());
      for (std::size_t i = 0; i < x.size(); ++i) x[i] = sc.particles.locked[i] ? Vec2::Zero() : Vec2(N(rng), N(rng));
      A.multiply(Execution{}, x, y);
      const Eigen::VectorXd yref = ref * flatten(x);
      EXPECT_LE((flatten(y) - yref).cwiseAbs().maxCoeff(), 1e-12 * sc_ * flatten(x).cwiseAbs().maxCoeff());
      std::vector<Vec2> y2(x.size());
      const double xy = A.multiply_rows(x, y2, 0, A.rows());
      EXPECT_NEAR(xy, flatten(x).dot(yref), 1e-12 * std::abs(flatten(x).dot(yref)));
      B.multiply(Execution::always_parallel(), x, y2);
      EXPECT_EQ(flatten(y2), flatten(y));
      int locked = 0;
      for (std::size_t i = 0; i < x.size(); ++i)
        if (sc.particles.locked[i]) {
          ++locked;
          EXPECT_EQ(y[i], Vec2::Zero());
        }
      EXPECT_GT(locked, 0);
    }
  }
}

TEST(ImplicitSystemMatrix, FixedPatternStaysWhilePairsChange) {
  const RandomScene rs = random_scene(300, false);
  const Scene& sc = rs.scene;
  ForceSystem fs(sc);
  SystemMatrix A(fs);
  const std::vector<Index> row_start0 = A.fixed().row_start, col0 = A.fixed().col;
  JacobianBlocks J1, J2;
  fs.jacobians(ForceState{rs.t, rs.x, rs.v}, J1, JacobianMode::solver);
  A.assemble(Execution{}, J1, 0.01);
  EXPECT_EQ(A.fixed().row_start, row_start0);
  EXPECT_EQ(A.fixed().col, col0);
  const std::vector<Index> pair_cols1 = A.pairs().col;
  const std::vector<Index> pair_start1 = A.pairs().row_start;
  EXPECT_LE((A.to_dense() - reference_system(sc, J1, 0.01)).cwiseAbs().maxCoeff(), 1e-13 * scale_of(A.to_dense()));

  // Pull everything towards the centre: many more pairs, the same elements.
  std::vector<Vec2> x2 = rs.x;
  for (Vec2& x : x2) x *= 0.6;
  fs.jacobians(ForceState{rs.t, x2, rs.v}, J2, JacobianMode::solver);
  ASSERT_GT(J2.pair_ij.size(), J1.pair_ij.size());
  A.assemble(Execution{}, J2, 0.01);
  EXPECT_EQ(A.fixed().row_start, row_start0);
  EXPECT_EQ(A.fixed().col, col0);
  EXPECT_NE(A.pairs().row_start, pair_start1);
  EXPECT_NE(A.pairs().col, pair_cols1);
  EXPECT_EQ(A.pairs().blocks(), Index(2 * J2.pair_ij.size()));
  EXPECT_LE((A.to_dense() - reference_system(sc, J2, 0.01)).cwiseAbs().maxCoeff(), 1e-13 * scale_of(A.to_dense()));
  // And back: the pairs shrink again.
  A.assemble(Execution{}, J1, 0.01);
  EXPECT_EQ(A.fixed().col, col0);
  EXPECT_EQ(A.pairs().col, pair_cols1);
  EXPECT_LE((A.to_dense() - reference_system(sc, J1, 0.01)).cwiseAbs().maxCoeff(), 1e-13 * scale_of(A.to_dense()));
}

// ---------------------------------------------------------------------------------
// 4. PCG against a sparse direct solver.

struct LinearSystem {
  std::string name;
  Scene scene;
  double h = 0.01;
  std::vector<Vec2> x, v;
};

// The real system of one implicit step at (x, v): A = M - h D - h^2 K, b = h (f + h K v).
struct Assembled {
  std::unique_ptr<ForceSystem> fs;
  std::unique_ptr<SystemMatrix> A;
  JacobianBlocks J;
  std::vector<Vec2> b;
};

Assembled assemble_system(const LinearSystem& ls) {
  Assembled r;
  r.fs = std::make_unique<ForceSystem>(ls.scene);
  const ForceState st{0.0, ls.x, ls.v};
  r.fs->jacobians(st, r.J, JacobianMode::solver);
  std::vector<Vec2> f(ls.x.size()), Kv(ls.x.size());
  r.fs->forces(st, f);
  r.fs->apply(r.J, ForceSystem::Part::K, ls.v, Kv);
  r.b.resize(ls.x.size());
  for (std::size_t i = 0; i < f.size(); ++i)
    r.b[i] = ls.scene.particles.locked[i] ? Vec2::Zero() : Vec2(ls.h * (f[i] + ls.h * Kv[i]));
  r.A = std::make_unique<SystemMatrix>(*r.fs);
  r.A->assemble(Execution{}, r.J, ls.h);
  return r;
}

std::vector<LinearSystem> test_systems() {
  std::vector<LinearSystem> out;
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  {
    // The jelly, spinning and randomly deformed (compressed and stretched springs).
    LinearSystem ls{"jelly64", make_jelly(64), 0.02, {}, {}};
    ls.x = ls.scene.particles.x;
    ls.v = ls.scene.particles.v;
    for (std::size_t i = 0; i < ls.x.size(); ++i) {
      ls.x[i] += 0.03 * Vec2(U(rng), U(rng));
      ls.v[i] = 5.0 * Vec2(-ls.x[i].y(), ls.x[i].x()) + Vec2(U(rng), U(rng));
    }
    out.push_back(std::move(ls));
  }
  {
    // The octagon with particle 2 locked, deformed.
    Scene s = *make_preset("octagon");
    s.particles.locked[2] = 1;
    s.particles.inv_mass[2] = 0.0;
    s.particles.v[2] = Vec2::Zero();
    LinearSystem ls{"octagon-locked", std::move(s), 0.01, {}, {}};
    ls.x = ls.scene.particles.x;
    ls.v = ls.scene.particles.v;
    for (std::size_t i = 0; i < ls.x.size(); ++i) {
      ls.x[i] += 0.05 * Vec2(U(rng), U(rng));
      if (!ls.scene.particles.locked[i]) ls.v[i] += Vec2(U(rng), U(rng));
    }
    out.push_back(std::move(ls));
  }
  {
    // A cluster with repulsion (many pairs), a few springs, a wall contact.
    Scene s;
    s.add_box_walls();
    s.toggles.repulsion = true;
    s.params.repulsion_radius = 0.25;
    s.params.repulsion_strength = 5.0;
    for (int i = 0; i < 40; ++i)
      s.particles.add(Vec2(0.3 * U(rng), -0.75 + 0.3 * U(rng)), Vec2(U(rng), U(rng)), 0.1, 0.03, false);
    for (Index i = 0; i + 1 < 40; i += 3) s.add_spring(i, i + 1);
    LinearSystem ls{"repulsion40", std::move(s), 0.02, {}, {}};
    ls.x = ls.scene.particles.x;
    ls.v = ls.scene.particles.v;
    out.push_back(std::move(ls));
  }
  return out;
}

TEST(ImplicitPcg, MatchesSparseLdltWithEveryPreconditioner) {
  const double tol = 1e-10;
  for (const LinearSystem& ls : test_systems()) {
    SCOPED_TRACE(ls.name);
    Assembled as = assemble_system(ls);
    if (ls.name == "repulsion40") {
      ASSERT_GT(as.J.pair_ij.size(), 50u);
      ASSERT_GT(as.A->pairs().blocks(), 0);
    }
    const Eigen::MatrixXd Ad = as.A->to_dense();
    const Eigen::VectorXd b = flatten(as.b);
    ASSERT_GT(b.norm(), 0.0);
    const Eigen::SparseMatrix<double> As = Ad.sparseView();
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(As);
    ASSERT_EQ(ldlt.info(), Eigen::Success);
    const Eigen::VectorXd xref = ldlt.solve(b);
    ASSERT_EQ(ldlt.info(), Eigen::Success);
    EXPECT_LE((Ad * xref - b).norm(), 1e-12 * b.norm());
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(Ad, Eigen::EigenvaluesOnly);
    ASSERT_GT(es.eigenvalues().minCoeff(), 0.0);
    const double cond = es.eigenvalues().maxCoeff() / es.eigenvalues().minCoeff();

    if (ls.name == "jelly64") {
      // No pairs and no locked particles: the fixed matrix alone is the system,
      // and its Eigen form factorises to the same solution.
      ASSERT_EQ(as.A->pairs().blocks(), 0);
      const Eigen::SparseMatrix<double> Af = as.A->fixed().to_eigen();
      Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> l2(Af);
      ASSERT_EQ(l2.info(), Eigen::Success);
      EXPECT_LE((l2.solve(b) - xref).norm(), 1e-12 * xref.norm());
    }

    for (Preconditioner pc : {Preconditioner::none, Preconditioner::jacobi, Preconditioner::block_jacobi}) {
      SCOPED_TRACE(std::string(to_string(pc)));
      ConjugateGradient cg;
      std::vector<Vec2> x(as.b.size(), Vec2::Zero());
      const CgStats st = cg.solve(Execution{}, *as.A, pc, as.b, x, tol, 10000);
      const Eigen::VectorXd xs = flatten(x);
      const double rel_err = (xs - xref).norm() / xref.norm();
      const double true_res = (Ad * xs - b).norm() / b.norm();
      std::printf("[ pcg      ] %-15s %-12s n=%3d cond=%9.3e iterations %4d  rel.res %.2e (true %.2e)  rel.err %.2e\n",
                  ls.name.c_str(), std::string(to_string(pc)).c_str(), int(b.size()), cond, st.iterations,
                  st.relative_residual, true_res, rel_err);
      EXPECT_TRUE(st.converged);
      EXPECT_GT(st.iterations, 0);
      EXPECT_LE(st.relative_residual, tol);
      // The recursive residual tracks the true one.
      EXPECT_LE(true_res, 100.0 * tol);
      // |e|/|x| <= cond |r|/|b|.
      EXPECT_LE(rel_err, 100.0 * tol * cond);
      EXPECT_LE(rel_err, 1e-7);
      for (std::size_t i = 0; i < x.size(); ++i)
        if (ls.scene.particles.locked[i]) {
          EXPECT_EQ(x[i], Vec2::Zero());
        }
    }
  }
}

TEST(ImplicitPcg, ZeroRhsWarmStartAndIterationCap) {
  std::vector<LinearSystem> systems = test_systems();
  for (const LinearSystem& ls : systems) {
    SCOPED_TRACE(ls.name);
    Assembled as = assemble_system(ls);
    const Eigen::MatrixXd Ad = as.A->to_dense();
    for (Preconditioner pc : {Preconditioner::none, Preconditioner::jacobi, Preconditioner::block_jacobi}) {
      SCOPED_TRACE(std::string(to_string(pc)));
      ConjugateGradient cg;
      // Zero right-hand side (even with a non-zero guess): x = 0, no iterations.
      std::vector<Vec2> zero(as.b.size(), Vec2::Zero()), x(as.b.size(), Vec2(1.0, -2.0));
      CgStats st = cg.solve(Execution{}, *as.A, pc, zero, x, 1e-10, 1000);
      EXPECT_EQ(st.iterations, 0);
      EXPECT_TRUE(st.converged);
      for (const Vec2& xi : x) EXPECT_EQ(xi, Vec2::Zero());

      // Warm start with the exact solution: nothing to do.
      Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(Eigen::SparseMatrix<double>(Ad.sparseView()));
      ASSERT_EQ(ldlt.info(), Eigen::Success);
      x = unflatten(ldlt.solve(flatten(as.b)));
      const std::vector<Vec2> x_exact = x;
      st = cg.solve(Execution{}, *as.A, pc, as.b, x, 1e-9, 1000);
      EXPECT_EQ(st.iterations, 0);
      EXPECT_TRUE(st.converged);
      EXPECT_LE(st.relative_residual, 1e-9);
      EXPECT_EQ(flatten(x), flatten(x_exact));  // untouched
    }
  }
  // The iteration cap on a hard system (the spinning jelly at a large step, no
  // preconditioner): one iteration cannot reach 1e-10, and the report says so with
  // the residual it did reach.
  LinearSystem hard = systems[0];
  hard.h = 0.05;
  Assembled as = assemble_system(hard);
  const Eigen::MatrixXd Ad = as.A->to_dense();
  for (Preconditioner pc : {Preconditioner::none, Preconditioner::block_jacobi}) {
    SCOPED_TRACE(std::string(to_string(pc)));
    ConjugateGradient cg;
    std::vector<Vec2> x(as.b.size(), Vec2::Zero());
    const CgStats st = cg.solve(Execution{}, *as.A, pc, as.b, x, 1e-10, 1);
    const double true_res = (Ad * flatten(x) - flatten(as.b)).norm() / flatten(as.b).norm();
    std::printf("[ pcg cap  ] jelly64 h=0.05 %-12s 1 iteration: converged=%d rel.res %.3e (true %.3e)\n",
                std::string(to_string(pc)).c_str(), int(st.converged), st.relative_residual, true_res);
    EXPECT_FALSE(st.converged);
    EXPECT_EQ(st.iterations, 1);
    EXPECT_GT(st.relative_residual, 1e-10);
    EXPECT_LT(st.relative_residual, 1.0);  // one step of CG does reduce the residual
    EXPECT_NEAR(st.relative_residual, true_res, 1e-8 * true_res);
  }
}

// ---------------------------------------------------------------------------------
// 5. Stability: implicit Euler at 20x the largest stable Verlet step on the octagon.

// "Stable" is psys/stability.hpp's criterion with its defaults: no blow-up over
// 2 s, the final energy not above E0 + 1% |E0| (the scene is damped, so a stable
// run loses far more than that) and no transient above E0 + 50% |E0|.
// The linearised implicit step's transient bound at 20x the Verlet limit (see the test).
constexpr double kLinearisedMaxFactor = 2.0;

StabilityRun run_octagon(IntegratorKind kind, double h, const ImplicitSettings& implicit = {}) {
  SimulationOptions o;
  o.implicit = implicit;
  StabilityCriterion wide;  // judged by the test itself: only the energies are wanted
  wide.max_growth = wide.end_growth = 1e300;
  return run_for_stability(*make_preset("octagon"), kind, h, wide, o);
}

TEST(ImplicitStability, OctagonStableAtTwentyTimesTheLargestStableVerletStep) {
  // The octagon preset's own defaults: gravity, force collisions, area forces.
  const Scene probe = *make_preset("octagon");
  ASSERT_EQ(probe.toggles.external, ExternalForce::gravity);
  ASSERT_EQ(probe.toggles.collisions, CollisionMode::force);
  ASSERT_TRUE(probe.toggles.area);

  const StabilityCriterion c;
  const StabilityLimit L = find_stability_limit(probe, IntegratorKind::verlet, 1e-4, 0.1, c, 1.005);
  ASSERT_EQ(L.bracket, StabilityLimit::Bracket::found);
  const double lo = L.stable_h;
  const StabilityRun& v = L.at_stable;
  ASSERT_GT(v.E0, 0.0);
  std::printf("[ stable   ] largest stable Verlet dt = %.5f s (unstable at %.5f: %s): E0 = %.4f J, E_end = %.4f J\n",
              lo, L.unstable_h, L.at_unstable.why.c_str(), v.E0, v.E_end);
  // A loose sanity range around the report's figures (stable at 0.002, problems at 0.004).
  EXPECT_GT(lo, 5e-4);
  EXPECT_LT(lo, 0.02);

  // At 20x, the linearised step (one solve) stays bounded and ends far below E0, but
  // is not monotone: when the octagon hits a wall at these steps (0.64 m per step)
  // the single linearisation at the start of the step overshoots into the springs,
  // triangles and wall for a step or two (seen: E_max = 1.97 E0 at step 4, then back
  // below E0). Its documented bound is therefore E_max <= 2 E0 (kLinearisedMaxFactor);
  // with Newton iterations (the fully implicit step) energy never exceeds E0.
  // At 10x the linearised step is monotone too.
  const double h_impl = 20.0 * lo;
  for (int newton : {1, 3}) {
    ImplicitSettings is;
    is.newton_iterations = newton;
    const StabilityRun im = run_octagon(IntegratorKind::implicit_euler, h_impl, is);
    std::printf(
        "[ stable   ] implicit Euler (newton %d) dt = %.5f s (20x): finished=%d after %lld steps, E0 = %.4f J, E_end = "
        "%.4f J, E_max = %.4f J\n",
        newton, h_impl, int(im.finished), static_cast<long long>(im.steps), im.E0, im.E_end, im.E_max);
    SCOPED_TRACE("newton " + std::to_string(newton));
    EXPECT_TRUE(im.finished) << "implicit Euler blew up at dt = " << h_impl << ": " << im.why;
    EXPECT_LE(im.E_end, im.E0 + c.end_growth * std::abs(im.E0));
    EXPECT_LE(im.E_max, (newton == 1 ? kLinearisedMaxFactor : 1.0 + c.end_growth) * im.E0);
  }
  const StabilityRun ten = run_octagon(IntegratorKind::implicit_euler, 10.0 * lo);
  std::printf("[ stable   ] implicit Euler (newton 1) dt = %.5f s (10x): E_end = %.4f J, E_max = %.4f J\n", 10.0 * lo,
              ten.E_end, ten.E_max);
  EXPECT_TRUE(ten.finished);
  EXPECT_LE(ten.E_max, (1.0 + c.end_growth) * ten.E0);
}

// ---------------------------------------------------------------------------------
// 6. Locked particles never move.

void expect_locked_never_move_implicit(Scene scene, int newton, int steps) {
  std::vector<std::size_t> locked;
  for (std::size_t i = 0; i < scene.particles.locked.size(); ++i)
    if (scene.particles.locked[i]) locked.push_back(i);
  ASSERT_FALSE(locked.empty());
  const std::vector<Vec2> x0 = scene.particles.x;
  SimulationOptions o;
  o.integrator = IntegratorKind::implicit_euler;
  o.implicit.newton_iterations = newton;
  Simulation sim(std::move(scene), o);
  for (int s = 0; s < steps; ++s) {
    ASSERT_TRUE(sim.step()) << "blow-up at step " << s << ": " << sim.blow_up()->reason;
    for (std::size_t i : locked) {
      ASSERT_EQ(sim.scene().particles.x[i], x0[i]) << "locked particle " << i << " moved at step " << s + 1;
      ASSERT_EQ(sim.scene().particles.v[i], Vec2::Zero()) << "locked particle " << i << " got a velocity";
    }
  }
  double moved = 0.0;
  for (std::size_t i = 0; i < x0.size(); ++i)
    if (!sim.scene().particles.locked[i]) moved = std::max(moved, (sim.scene().particles.x[i] - x0[i]).norm());
  EXPECT_GT(moved, 1e-2);
  if (newton > 1) {
    EXPECT_GT(sim.solver_summary().newton_iterations, sim.solver_summary().steps);
  }
}

TEST(ImplicitLocked, ChainAndJellyCornerNeverMove) {
  for (int newton : {1, 3}) {
    SCOPED_TRACE("newton " + std::to_string(newton));
    {
      Scene s = *make_preset("chain");
      ASSERT_TRUE(s.particles.locked[0]);
      s.params.time_step = 0.01;
      expect_locked_never_move_implicit(std::move(s), newton, 100);
    }
    {
      Scene s = make_jelly(64);
      s.particles.locked[56] = 1;  // top-left corner
      s.particles.inv_mass[56] = 0.0;
      s.params.time_step = 0.01;
      expect_locked_never_move_implicit(std::move(s), newton, 100);
    }
  }
}

// ---------------------------------------------------------------------------------
// 7. Determinism of the implicit step.

struct ImplicitRun {
  std::vector<Vec2> x, v;
  std::vector<std::int64_t> cg_per_step, newton_per_step;
  double worst_residual = 0;
  std::int64_t steps = 0;
};

ImplicitRun run_implicit(const Scene& scene, int threads, Execution ex, int steps, int newton) {
  SimulationOptions o;
  o.integrator = IntegratorKind::implicit_euler;
  o.threads = threads;
  o.execution = ex;
  o.implicit.newton_iterations = newton;
  Simulation sim(scene, o);
  EXPECT_EQ(sim.threads(), threads);
  ImplicitRun r;
  std::int64_t cg = 0, nw = 0;
  for (int i = 0; i < steps; ++i) {
    if (!sim.step()) break;
    r.cg_per_step.push_back(sim.solver_summary().cg_iterations - cg);
    r.newton_per_step.push_back(sim.solver_summary().newton_iterations - nw);
    cg = sim.solver_summary().cg_iterations;
    nw = sim.solver_summary().newton_iterations;
  }
  r.x = sim.scene().particles.x;
  r.v = sim.scene().particles.v;
  r.worst_residual = sim.solver_summary().worst_residual;
  r.steps = sim.steps_taken();
  return r;
}

bool bit_identical(const std::vector<Vec2>& a, const std::vector<Vec2>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(Vec2)) == 0;
}

TEST(ImplicitDeterminism, BitIdenticalAcrossThreadsAndExecution) {
  Scene s = make_jelly(2500);
  const double a = 0.8 / 49.0;
  s.toggles.repulsion = true;
  s.params.repulsion_radius = 1.2 * a;  // grid neighbours (at a) interact, diagonals (1.41 a) do not
  s.params.repulsion_strength = 1e-3;
  s.params.time_step = 0.005;
  // Some initial motion so that springs deform, and a drag spring on a corner.
  for (std::size_t i = 0; i < s.particles.v.size(); ++i) {
    const Vec2& x = s.particles.x[i];
    s.particles.v[i] = 3.0 * Vec2(-x.y(), x.x()) + 0.2 * Vec2(std::sin(7.0 * double(i)), std::cos(3.0 * double(i)));
  }
  const Index corner = 2499;
  s.drags.particle.push_back(corner);
  s.drags.stiffness.push_back(50.0);
  s.drags.damping.push_back(0.1);
  s.drags.path.push_back({Keyframe{0.0, s.particles.x[std::size_t(corner)]}, Keyframe{0.1, Vec2(0.8, 0.8)}});
  ASSERT_LT(s.particles.x.size(), Execution{}.serial_below);  // default execution is the serial path
  {
    ForceSystem fs(s);
    JacobianBlocks J;
    fs.jacobians(ForceState{0.0, s.particles.x, s.particles.v}, J, JacobianMode::solver);
    ASSERT_GT(J.pair_ij.size(), 4000u) << "no repulsion pairs";
  }
  for (int newton : {1, 2}) {
    SCOPED_TRACE("newton " + std::to_string(newton));
    const int steps = psys::test::under_sanitizers(3, 5);
    const ImplicitRun p1 = run_implicit(s, 1, Execution::always_parallel(), steps, newton);
    const ImplicitRun p2 = run_implicit(s, 2, Execution::always_parallel(), steps, newton);
    const ImplicitRun d2 = run_implicit(s, 2, Execution{}, steps, newton);
    ASSERT_EQ(p1.steps, steps);
    std::string its;
    for (auto c : p1.cg_per_step) {
      its += ' ';
      its += std::to_string(c);
    }
    std::printf("[ determ   ] jelly 2500, newton %d: CG iterations per step:%s\n", newton, its.c_str());
    for (const ImplicitRun* o : {&p2, &d2}) {
      const std::string what = o == &p2 ? "threads 1 vs 2 (always_parallel)" : "always_parallel vs default";
      SCOPED_TRACE(what);
      EXPECT_EQ(o->steps, p1.steps);
      EXPECT_TRUE(bit_identical(p1.x, o->x)) << "positions differ";
      EXPECT_TRUE(bit_identical(p1.v, o->v)) << "velocities differ";
      EXPECT_EQ(p1.cg_per_step, o->cg_per_step);
      EXPECT_EQ(p1.newton_per_step, o->newton_per_step);
      EXPECT_EQ(std::memcmp(&p1.worst_residual, &o->worst_residual, sizeof(double)), 0);
    }
    EXPECT_FALSE(bit_identical(p1.x, s.particles.x)) << "nothing moved";
    for (auto c : p1.cg_per_step) EXPECT_GT(c, 0);
  }
}

// ---------------------------------------------------------------------------------
// 8. Newton iterations reduce the residual of the fully implicit step.

// |M dv - h f(x0 + h v', v')| over the free particles, from the states before and
// after one step.
double implicit_residual(const Scene& scene, const std::vector<Vec2>& x0, const std::vector<Vec2>& v0,
                         const std::vector<Vec2>& x1, const std::vector<Vec2>& v1, double t, double h) {
  ForceSystem fs(scene);
  std::vector<Vec2> f(x1.size());
  fs.forces(ForceState{t + h, x1, v1}, f);
  double r2 = 0.0;
  for (std::size_t i = 0; i < x1.size(); ++i) {
    if (scene.particles.locked[i]) continue;
    // The step's own relation between x and v.
    EXPECT_LE((x1[i] - (x0[i] + h * v1[i])).norm(), 1e-12 * (1.0 + x1[i].norm()));
    r2 += (scene.particles.mass[i] * (v1[i] - v0[i]) - h * f[i]).squaredNorm();
  }
  return std::sqrt(r2);
}

TEST(ImplicitNewton, MoreIterationsReduceTheImplicitResidual) {
  // A stiff, strongly nonlinear step: the jelly spinning fast at a large step (a
  // rotation of 0.5 rad per step stretches every linearised spring).
  Scene s = make_jelly(64);
  const double h = 0.05;
  s.params.time_step = h;
  s.params.cg_tolerance = 1e-12;
  for (std::size_t i = 0; i < s.particles.v.size(); ++i) {
    const Vec2& x = s.particles.x[i];
    s.particles.v[i] = 10.0 * Vec2(-x.y(), x.x());
  }
  const std::vector<Vec2> x0 = s.particles.x, v0 = s.particles.v;
  double res[2] = {0, 0};
  std::int64_t newton_done[2] = {0, 0};
  const int iters[2] = {1, 4};
  for (int k = 0; k < 2; ++k) {
    SimulationOptions o;
    o.integrator = IntegratorKind::implicit_euler;
    o.implicit.newton_iterations = iters[k];
    o.implicit.newton_tolerance = 1e-14;
    Simulation sim(s, o);
    ASSERT_TRUE(sim.step());
    res[k] = implicit_residual(s, x0, v0, sim.scene().particles.x, sim.scene().particles.v, 0.0, h);
    newton_done[k] = sim.solver_summary().newton_iterations;
    EXPECT_EQ(sim.solver_summary().unconverged_steps, 0);
  }
  // The scale: |h f0|.
  double hf0 = 0.0;
  {
    ForceSystem fs(s);
    std::vector<Vec2> f(x0.size());
    fs.forces(ForceState{0.0, x0, v0}, f);
    for (const Vec2& fi : f) hf0 += (h * fi).squaredNorm();
    hf0 = std::sqrt(hf0);
  }
  std::printf(
      "[ newton   ] jelly64 h=%.3f spin 10 rad/s: |g| = %.3e (1 iteration), %.3e (4: %lld solves); |h f0| = %.3e\n", h,
      res[0], res[1], static_cast<long long>(newton_done[1]), hf0);
  EXPECT_EQ(newton_done[0], 1);
  EXPECT_GT(newton_done[1], 1);
  EXPECT_LE(newton_done[1], 4);
  EXPECT_GT(res[0], 1e-6 * hf0);  // the linearised step really is off the implicit solution
  EXPECT_LT(res[1], res[0]);
  EXPECT_LT(res[1], 1e-2 * res[0]);  // measured: about 1e-8
}

// ---------------------------------------------------------------------------------
// 9. Convergence reporting.

Scene spinning_jelly(double h, double cg_max_iterations) {
  Scene s = make_jelly(64);
  s.params.time_step = h;
  s.params.cg_max_iterations = cg_max_iterations;
  for (std::size_t i = 0; i < s.particles.v.size(); ++i) {
    const Vec2& x = s.particles.x[i];
    s.particles.v[i] = 5.0 * Vec2(-x.y(), x.x()) + Vec2(0.3 * std::sin(double(i)), 0.0);
  }
  return s;
}

TEST(ImplicitConvergence, IterationCapIsReportedAndCanStopTheRun) {
  {
    SimulationOptions o;
    o.integrator = IntegratorKind::implicit_euler;
    o.implicit.newton_iterations = 1;  // one solve a step: the cap bounds the step's iterations
    Simulation sim(spinning_jelly(0.01, 2), o);
    for (int i = 0; i < 5; ++i) ASSERT_TRUE(sim.step()) << "unconverged steps are counted, not fatal, by default";
    const SolverSummary& ss = sim.solver_summary();
    std::printf("[ converge ] cg_max_iterations = 2: %lld/%lld steps unconverged, worst residual %.3e, max its %d\n",
                static_cast<long long>(ss.unconverged_steps), static_cast<long long>(ss.steps), ss.worst_residual,
                ss.max_cg_iterations);
    EXPECT_EQ(ss.steps, 5);
    EXPECT_GT(ss.unconverged_steps, 0);
    EXPECT_GT(ss.worst_residual, sim.scene().params.cg_tolerance);
    EXPECT_LE(ss.max_cg_iterations, 2);
  }
  {
    // Control: the default cap converges.
    SimulationOptions o;
    o.integrator = IntegratorKind::implicit_euler;
    Simulation sim(spinning_jelly(0.01, 1000), o);
    for (int i = 0; i < 5; ++i) ASSERT_TRUE(sim.step());
    EXPECT_EQ(sim.solver_summary().unconverged_steps, 0);
    EXPECT_LE(sim.solver_summary().worst_residual, sim.scene().params.cg_tolerance);
  }
  {
    SimulationOptions o;
    o.integrator = IntegratorKind::implicit_euler;
    o.require_convergence = true;
    const Scene s = spinning_jelly(0.01, 2);
    Simulation sim(s, o);
    const bool ok = sim.step();
    EXPECT_FALSE(ok);
    ASSERT_TRUE(sim.blow_up().has_value());
    std::printf("[ converge ] require_convergence: %s\n", sim.blow_up()->reason.c_str());
    EXPECT_NE(sim.blow_up()->reason.find("CG"), std::string::npos) << sim.blow_up()->reason;
    EXPECT_EQ(sim.blow_up()->step, 1);
    // Rolled back, and further steps refused.
    EXPECT_EQ(sim.steps_taken(), 0);
    EXPECT_TRUE(bit_identical(sim.scene().particles.x, s.particles.x));
    EXPECT_FALSE(sim.step());
  }
}

// A solve that ends with a non-finite residual (here a NaN mass, which no
// scene file can give, poisons the matrix) stops the run as a divergence,
// whatever require_convergence says, and the message names it.
TEST(ImplicitEuler, ADivergedSolveIsABlowUp) {
  Scene s = spinning_jelly(0.01, 1000);
  s.particles.mass[5] = std::numeric_limits<double>::quiet_NaN();
  SimulationOptions o;
  o.integrator = IntegratorKind::implicit_euler;
  Simulation sim(s, o);
  EXPECT_FALSE(sim.step()) << "a NaN system was solved as if it were fine";
  ASSERT_TRUE(sim.blow_up().has_value());
  EXPECT_NE(sim.blow_up()->reason.find("CG diverged"), std::string::npos) << sim.blow_up()->reason;
  EXPECT_NE(describe(*sim.blow_up()).find("blow-up at step 1"), std::string::npos) << describe(*sim.blow_up());
  EXPECT_EQ(sim.steps_taken(), 0);
}

// ---------------------------------------------------------------------------------
// 10. Order of accuracy and energy on the undamped oscillator (as in
// test_integrators.cpp): particle 0 locked at the origin, particle 1 at (L + A, 0).

using test::Oscillator;

TEST(ImplicitOrder, FirstOrderAndDissipativeOnTheOscillator) {
  const Oscillator osc;
  const double T = (6.0 * std::numbers::pi + 0.25 * std::numbers::pi) / osc.omega();
  const int n0 = 2000;
  double err[3];
  for (int r = 0; r < 3; ++r) {
    const int steps = n0 << r;
    const double h = T / steps;
    SimulationOptions o{IntegratorKind::implicit_euler};
    o.implicit.newton_iterations = 1;  // the linearised step, solved to cg_tolerance
    Simulation sim(osc.scene(h), o);
    const double E0 = sim.energy().total();
    ASSERT_NEAR(E0, 0.5 * osc.k * osc.A * osc.A, 1e-12);
    double E_prev = E0;
    bool gained = false;
    for (int i = 0; i < steps; ++i) {
      ASSERT_TRUE(sim.step());
      const double E = sim.energy().total();
      if (E > E_prev * (1.0 + 1e-12)) gained = true;
      E_prev = E;
    }
    const double E_end = sim.energy().total();
    // Backward Euler on the linear oscillator multiplies the energy by exactly
    // 1 / (1 + (omega h)^2) per step.
    const double wh = osc.omega() * h;
    const double theory = E0 * std::pow(1.0 + wh * wh, -double(steps));
    const Vec2 x = sim.scene().particles.x[1], v = sim.scene().particles.v[1];
    EXPECT_EQ(x.y(), 0.0);
    EXPECT_EQ(v.y(), 0.0);
    err[r] = std::hypot(x.x() - osc.x_exact(sim.time()), (v.x() - osc.v_exact(sim.time())) / osc.omega());
    std::printf("[ order    ] implicit-euler h=%.3e: error %.4e, E_end/E0 = %.6f (theory %.6f)\n", h, err[r],
                E_end / E0, theory / E0);
    EXPECT_FALSE(gained) << "energy increased during a step";
    EXPECT_LT(E_end, E0);
    EXPECT_NEAR(E_end, theory, 1e-6 * E0);
  }
  const double r12 = err[0] / err[1], r24 = err[1] / err[2];
  std::printf("[ order    ] implicit-euler ratios %.4f %.4f\n", r12, r24);
  EXPECT_GT(err[2], 1e-9);
  EXPECT_GE(r12, 1.7);
  EXPECT_LE(r12, 2.3);
  EXPECT_GE(r24, 1.7);
  EXPECT_LE(r24, 2.3);
}

}  // namespace

namespace psys {
namespace {

// Penalty contacts are linearised at the predicted position x0 + h v0: a fast
// particle that reaches the floor during a large step is stopped in that step
// instead of sinking deep into it (linearised at x0, where it does not touch yet,
// the matrix would have no contact stiffness: here it would end 0.13 m deep).
TEST(ImplicitContacts, FastParticleDoesNotSinkIntoTheFloorAtLargeSteps) {
  Scene s;
  s.add_box_walls();
  s.params.time_step = 0.05;
  s.particles.add(Vec2(0.0, -0.9), Vec2(0.0, -4.0), 0.1, 0.03, false);
  Simulation sim(std::move(s), {IntegratorKind::implicit_euler});
  double deepest = 0.0;  // most negative n.x + c' - r over the run
  for (int k = 0; k < 40; ++k) {
    ASSERT_TRUE(sim.step());
    deepest = std::min(deepest, sim.scene().particles.x[0].y() + 1.0 - 0.03);
  }
  std::printf("[ contact  ] deepest penetration at h = 0.05: %.4f m\n", -deepest);
  EXPECT_GT(deepest, -0.03);  // the centre never crosses the floor line
  EXPECT_GT(sim.scene().particles.x[0].y(), -1.0);
}

}  // namespace
}  // namespace psys

namespace psys {
namespace {

// The warm start changes only where CG starts: every mode reaches the tolerance,
// the states agree to it, and the better guesses take fewer iterations on a falling,
// landing jelly.
TEST(ImplicitWarmStart, ExtrapolationTakesFewerIterationsAndReachesTheSameState) {
  using Warm = ImplicitSettings::WarmStart;
  std::map<Warm, double> mean;
  std::map<Warm, std::vector<Vec2>> x;
  for (Warm w : {Warm::none, Warm::previous, Warm::extrapolated}) {
    SimulationOptions o{IntegratorKind::implicit_euler};
    o.implicit.warm_start = w;
    o.implicit.newton_iterations = 1;  // the linearised step: states agree to cg_tolerance
    // A 20 x 20 jelly under the sanitizers: it falls and lands as the 30 x 30 one does.
    Scene s = make_jelly(psys::test::under_sanitizers<Index>(400, 900));
    s.params.cg_tolerance = 1e-9;
    Simulation sim(std::move(s), o);
    for (int k = 0; k < 400; ++k) ASSERT_TRUE(sim.step());  // falls and lands at ~0.35 s
    EXPECT_EQ(sim.solver_summary().unconverged_steps, 0);
    mean[w] = sim.solver_summary().mean_cg_iterations();
    x[w] = sim.scene().particles.x;
  }
  std::printf("[ warm     ] mean CG iterations: none %.1f, previous %.1f, extrapolated %.1f\n", mean[Warm::none],
              mean[Warm::previous], mean[Warm::extrapolated]);
  EXPECT_LT(mean[Warm::previous], mean[Warm::none]);
  EXPECT_LT(mean[Warm::extrapolated], 0.9 * mean[Warm::previous]);
  for (std::size_t i = 0; i < x[Warm::none].size(); ++i) {
    EXPECT_NEAR((x[Warm::previous][i] - x[Warm::none][i]).norm(), 0.0, 1e-6);
    EXPECT_NEAR((x[Warm::extrapolated][i] - x[Warm::none][i]).norm(), 0.0, 1e-6);
  }
}

}  // namespace
}  // namespace psys
