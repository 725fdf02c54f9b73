// Finite-difference checks of the per-kind force kernels (engine/src/forces/*.hpp).
//
// Every Jacobian block a kernel returns is compared with central differences of the
// kernel's own force, and every conservative force with minus the central-difference
// gradient of its energy: a finite-difference test is the final judge of every
// Jacobian (docs/testing.md).
//
// Step and tolerance. Central differences with a step of kRelStep = 1e-6 times the
// configuration's own length scale (spring length, pair distance, triangle size) have
// a truncation error of about (h/l)^2 ~ 1e-12 and a round-off error of about
// eps / 1e-6 ~ 1e-10, both relative to the block. kTol = 1e-5, relative to
// max(1, max |block entry|), is far above both, and far below what a wrong sign or a
// factor of 2 in any term produces: the KernelFdTolerance tests build such wrong
// blocks from the real ones and check that they are rejected by a wide margin.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <random>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

#include "forces/area.hpp"
#include "forces/center.hpp"
#include "forces/damping.hpp"
#include "forces/drag.hpp"
#include "forces/gravity.hpp"
#include "forces/plane.hpp"
#include "forces/repulsion.hpp"
#include "forces/spring.hpp"
#include "test_draws.hpp"

namespace {

using psys::test::box_vec;
using psys::test::kTol;
using psys::test::log_uni;
using psys::test::uni;
using psys::test::unit_vec;

using Eigen::MatrixXd;
using Eigen::VectorXd;
using psys::Index;
using psys::Mat2;
using psys::Vec2;

constexpr double kRelStep = 1e-6;

// --- finite differences -------------------------------------------------------------

// Central-difference Jacobian of f: R^m -> R^k at x with step h. x and f(x) are
// Eigen vectors, dynamic (VectorXd) or fixed (Vec2), and the result is shaped to
// match (MatrixXd, Mat2).
template <class F, class V>
auto fd_jacobian(F&& f, const V& x, double h) {
  using Out = std::decay_t<decltype(f(x))>;
  using Jac = Eigen::Matrix<double, Out::RowsAtCompileTime, V::RowsAtCompileTime>;
  Jac J = Jac::Zero(f(x).size(), x.size());
  for (Eigen::Index c = 0; c < x.size(); ++c) {
    V xp = x, xm = x;
    xp[c] += h;
    xm[c] -= h;
    J.col(c) = (f(xp) - f(xm)) / (2.0 * h);
  }
  return J;
}

// Central-difference gradient of a scalar u: R^m -> R at x with step h, shaped as x.
template <class U, class V>
V fd_gradient(U&& u, const V& x, double h) {
  V g = V::Zero(x.size());
  for (Eigen::Index c = 0; c < x.size(); ++c) {
    V xp = x, xm = x;
    xp[c] += h;
    xm[c] -= h;
    g[c] = (u(xp) - u(xm)) / (2.0 * h);
  }
  return g;
}

// max |analytic - fd| / max(1, max |analytic|).
double rel_err(const MatrixXd& analytic, const MatrixXd& fd) {
  const double scale = std::max(1.0, analytic.cwiseAbs().maxCoeff());
  return (analytic - fd).cwiseAbs().maxCoeff() / scale;
}

::testing::AssertionResult Matches(const MatrixXd& analytic, const MatrixXd& fd, double tol = kTol) {
  const double e = rel_err(analytic, fd);
  if (e <= tol) return ::testing::AssertionSuccess();
  std::ostringstream os;
  os.precision(12);
  os << "relative error " << e << " > " << tol << "\nanalytic:\n" << analytic << "\nfinite difference:\n" << fd;
  return ::testing::AssertionFailure() << os.str();
}

// --- random configurations ----------------------------------------------------------

VectorXd stack(std::initializer_list<Vec2> vs) {
  VectorXd r(2 * static_cast<Eigen::Index>(vs.size()));
  Eigen::Index k = 0;
  for (const Vec2& v : vs) r.segment<2>(2 * k++) = v;
  return r;
}

std::string describe(const char* what, const Vec2& a) {
  std::ostringstream os;
  os.precision(17);
  os << what << " = (" << a.x() << ", " << a.y() << ")";
  return os.str();
}

// --- springs ----------------------------------------------------------------------

struct SpringCase {
  Vec2 d, w;
  double ks, kd, L;
};

// Compressed (L > l), stretched (L < l) and zero-rest-length springs, with and without
// relative velocity.
SpringCase random_spring(std::mt19937& g, int c) {
  SpringCase s;
  const double l = log_uni(g, 0.02, 3.0);
  s.d = l * unit_vec(g);
  s.w = (c % 7 == 6) ? Vec2::Zero() : Vec2(box_vec(g, 5.0));
  s.ks = log_uni(g, 1.0, 5000.0);
  s.kd = log_uni(g, 0.05, 20.0);
  switch (c % 3) {
    case 0: s.L = l * uni(g, 1.05, 4.0); break;                    // compressed
    case 1: s.L = l * uni(g, 0.1, 0.95); break;                    // stretched
    default: s.L = (c % 2) ? 0.0 : l * uni(g, 0.98, 1.02); break;  // zero rest length, or near rest
  }
  return s;
}

std::string describe(const SpringCase& s) {
  std::ostringstream os;
  os.precision(17);
  os << "spring d = (" << s.d.x() << ", " << s.d.y() << "), w = (" << s.w.x() << ", " << s.w.y() << "), ks = " << s.ks
     << ", kd = " << s.kd << ", L = " << s.L << ", l = " << s.d.norm();
  return os.str();
}

TEST(KernelFdSpring, BlocksMatchFiniteDifferences) {
  std::mt19937 g(20240601);
  for (int c = 0; c < 600; ++c) {
    const SpringCase s = random_spring(g, c);
    const double hx = kRelStep * s.d.norm();
    const double hv = kRelStep * std::max(1.0, s.w.norm());
    // The full spring, and its elastic and damping parts alone (blocks are linear in
    // ks and kd, so each part is checked at its own scale).
    const std::array<std::array<double, 2>, 3> coeffs = {{{s.ks, s.kd}, {s.ks, 0.0}, {0.0, s.kd}}};
    for (const auto& k : coeffs) {
      // Named, not a structured binding: clang 14 (the asan build) cannot capture those in a lambda.
      const double ks = k[0], kd = k[1];
      const psys::spring::Blocks b = psys::spring::blocks(s.d, s.w, ks, kd, s.L);
      const Mat2 K = fd_jacobian([&](const Vec2& d) { return psys::spring::force(d, s.w, ks, kd, s.L); }, s.d, hx);
      const Mat2 D = fd_jacobian([&](const Vec2& w) { return psys::spring::force(s.d, w, ks, kd, s.L); }, s.w, hv);
      EXPECT_TRUE(Matches(b.K, K)) << "K_ii, ks = " << ks << ", kd = " << kd << "; " << describe(s);
      EXPECT_TRUE(Matches(b.D, D)) << "D_ii, ks = " << ks << ", kd = " << kd << "; " << describe(s);
    }
  }
}

// df/dx of the pair (x_i, x_j) is [[K, -K], [-K, K]] with K = K_ii (likewise D).
TEST(KernelFdSpring, FourBlockStructureOfThePair) {
  std::mt19937 g(7);
  for (int c = 0; c < 200; ++c) {
    const SpringCase s = random_spring(g, c);
    const Vec2 xj = box_vec(g, 1.0), xi = xj + s.d;
    const Vec2 vj = box_vec(g, 2.0), vi = vj + s.w;
    auto pair_force = [&](const VectorXd& X, const VectorXd& V) {
      const Vec2 fi =
          psys::spring::force(X.segment<2>(0) - X.segment<2>(2), V.segment<2>(0) - V.segment<2>(2), s.ks, s.kd, s.L);
      return stack({fi, Vec2(-fi)});
    };
    const VectorXd X = stack({xi, xj}), V = stack({vi, vj});
    const MatrixXd Kfd = fd_jacobian([&](const VectorXd& x) { return pair_force(x, V); }, X, kRelStep * s.d.norm());
    const MatrixXd Dfd =
        fd_jacobian([&](const VectorXd& v) { return pair_force(X, v); }, V, kRelStep * std::max(1.0, V.norm()));
    const psys::spring::Blocks b = psys::spring::blocks(s.d, s.w, s.ks, s.kd, s.L);
    MatrixXd K(4, 4), D(4, 4);
    K << b.K, -b.K, -b.K, b.K;
    D << b.D, -b.D, -b.D, b.D;
    for (int a = 0; a < 2; ++a)
      for (int bb = 0; bb < 2; ++bb) {
        EXPECT_TRUE(Matches(K.block<2, 2>(2 * a, 2 * bb), Kfd.block<2, 2>(2 * a, 2 * bb)))
            << "K block (" << a << ", " << bb << "); " << describe(s);
        EXPECT_TRUE(Matches(D.block<2, 2>(2 * a, 2 * bb), Dfd.block<2, 2>(2 * a, 2 * bb)))
            << "D block (" << a << ", " << bb << "); " << describe(s);
      }
  }
}

// Without relative velocity the spring is conservative: f_i = -dU/dd.
TEST(KernelFdSpring, ForceIsMinusEnergyGradient) {
  std::mt19937 g(99);
  for (int c = 0; c < 600; ++c) {
    const SpringCase s = random_spring(g, c);
    const Vec2 f = psys::spring::force(s.d, Vec2::Zero(), s.ks, s.kd, s.L);
    const Vec2 grad =
        fd_gradient([&](const Vec2& d) { return psys::spring::energy(d, s.ks, s.L); }, s.d, kRelStep * s.d.norm());
    EXPECT_TRUE(Matches(f, -grad)) << describe(s);
  }
}

TEST(KernelFdSpring, DampingActsOnlyAlongTheSpring) {
  // A relative velocity perpendicular to the spring does no damping work: the force
  // is then the elastic force alone.
  std::mt19937 g(5);
  for (int c = 0; c < 100; ++c) {
    const SpringCase s = random_spring(g, c);
    const Vec2 u = s.d.normalized();
    const Vec2 perp(-u.y(), u.x());
    const Vec2 f = psys::spring::force(s.d, 3.0 * perp, s.ks, s.kd, s.L);
    const Vec2 f0 = psys::spring::force(s.d, Vec2::Zero(), s.ks, s.kd, s.L);
    EXPECT_TRUE(Matches(f0, f, 1e-12)) << describe(s);
    // A stretched spring pulls i towards j, a compressed one pushes it away.
    const double along = f0.dot(u);
    if (s.d.norm() > s.L) {
      EXPECT_LT(along, 0.0) << describe(s);
    } else {
      EXPECT_GT(along, 0.0) << describe(s);
    }
  }
}

// --- triangles --------------------------------------------------------------------

struct TriangleCase {
  std::array<Vec2, 3> x;
  double kA, A0;
};

// Positive and negative (inverted) triangles, with rest areas of either sign.
TriangleCase random_triangle(std::mt19937& g, int c) {
  TriangleCase t;
  const double size = log_uni(g, 0.02, 1.5);
  const Vec2 o = box_vec(g, 1.0);
  do {
    t.x = {o, Vec2(o + size * box_vec(g, 1.0)), Vec2(o + size * box_vec(g, 1.0))};
  } while (std::abs(psys::signed_area(t.x[0], t.x[1], t.x[2])) < 0.02 * size * size);
  const double A = psys::signed_area(t.x[0], t.x[1], t.x[2]);
  t.kA = log_uni(g, 10.0, 2e5);
  switch (c % 5) {
    case 0: t.A0 = A * uni(g, 0.3, 2.0); break;             // same orientation
    case 1: t.A0 = -A * uni(g, 0.3, 2.0); break;            // inverted: A and A0 of opposite signs
    case 2: t.A0 = -std::abs(A) * uni(g, 0.3, 2.0); break;  // negative rest area
    case 3: t.A0 = std::abs(A) * uni(g, 0.3, 2.0); break;   // positive rest area
    default: t.A0 = (c % 2) ? A : 0.0; break;               // at rest, or zero rest area
  }
  return t;
}

std::string describe(const TriangleCase& t) {
  std::ostringstream os;
  os.precision(17);
  os << "triangle (" << t.x[0].transpose() << "), (" << t.x[1].transpose() << "), (" << t.x[2].transpose()
     << "), kA = " << t.kA << ", A0 = " << t.A0 << ", A = " << psys::signed_area(t.x[0], t.x[1], t.x[2]);
  return os.str();
}

double tri_size(const TriangleCase& t) {
  return std::max({(t.x[1] - t.x[0]).norm(), (t.x[2] - t.x[0]).norm(), (t.x[2] - t.x[1]).norm()});
}

VectorXd area_forces(const VectorXd& X, double kA, double A0) {
  const auto f = psys::area::forces(X.segment<2>(0), X.segment<2>(2), X.segment<2>(4), kA, A0);
  return stack({f[0], f[1], f[2]});
}

TEST(KernelFdArea, AllNineBlocksMatchFiniteDifferences) {
  std::mt19937 g(31337);
  int inverted = 0;
  for (int c = 0; c < 500; ++c) {
    const TriangleCase t = random_triangle(g, c);
    if (psys::signed_area(t.x[0], t.x[1], t.x[2]) * t.A0 < 0.0) ++inverted;
    const VectorXd X = stack({t.x[0], t.x[1], t.x[2]});
    const MatrixXd Kfd =
        fd_jacobian([&](const VectorXd& x) { return area_forces(x, t.kA, t.A0); }, X, kRelStep * tri_size(t));
    const auto K = psys::area::blocks(t.x[0], t.x[1], t.x[2], t.kA, t.A0);
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b)
        EXPECT_TRUE(Matches(K[3 * a + b], Kfd.block<2, 2>(2 * a, 2 * b)))
            << "K_" << a << b << " = d f_" << a << " / d x_" << b << "; " << describe(t);
  }
  EXPECT_GT(inverted, 100);
}

TEST(KernelFdArea, GradientOfSignedArea) {
  std::mt19937 g(11);
  for (int c = 0; c < 200; ++c) {
    const TriangleCase t = random_triangle(g, c);
    const VectorXd X = stack({t.x[0], t.x[1], t.x[2]});
    const VectorXd grad = fd_gradient(
        [](const VectorXd& x) { return psys::signed_area(x.segment<2>(0), x.segment<2>(2), x.segment<2>(4)); }, X,
        kRelStep * tri_size(t));
    const psys::area::Gradient G = psys::area::gradient(t.x[0], t.x[1], t.x[2]);
    EXPECT_DOUBLE_EQ(G.A, psys::signed_area(t.x[0], t.x[1], t.x[2]));
    EXPECT_TRUE(Matches(stack({G.g[0], G.g[1], G.g[2]}), grad)) << describe(t);
  }
}

TEST(KernelFdArea, ForcesAreMinusEnergyGradient) {
  std::mt19937 g(4242);
  for (int c = 0; c < 500; ++c) {
    const TriangleCase t = random_triangle(g, c);
    const VectorXd X = stack({t.x[0], t.x[1], t.x[2]});
    const VectorXd grad = fd_gradient(
        [&](const VectorXd& x) {
          return psys::area::energy(x.segment<2>(0), x.segment<2>(2), x.segment<2>(4), t.kA, t.A0);
        },
        X, kRelStep * tri_size(t));
    const VectorXd f = area_forces(X, t.kA, t.A0);
    for (int a = 0; a < 3; ++a)
      EXPECT_TRUE(Matches(f.segment<2>(2 * a), -grad.segment<2>(2 * a))) << "corner " << a << "; " << describe(t);
  }
}

TEST(KernelFdArea, InvertedTrianglePushesBackOut) {
  // With A0 > 0 and the triangle inverted (A < 0), moving along the forces increases A.
  std::mt19937 g(8);
  for (int c = 0; c < 100; ++c) {
    TriangleCase t = random_triangle(g, 1);
    if (psys::signed_area(t.x[0], t.x[1], t.x[2]) > 0.0) std::swap(t.x[1], t.x[2]);
    const double A = psys::signed_area(t.x[0], t.x[1], t.x[2]);
    t.A0 = -A;
    const auto f = psys::area::forces(t.x[0], t.x[1], t.x[2], t.kA, t.A0);
    const psys::area::Gradient G = psys::area::gradient(t.x[0], t.x[1], t.x[2]);
    const double dA = G.g[0].dot(f[0]) + G.g[1].dot(f[1]) + G.g[2].dot(f[2]);
    EXPECT_GT(dA, 0.0) << describe(t);
    // Internal forces: no net force.
    EXPECT_LT((f[0] + f[1] + f[2]).norm(), 1e-9 * std::max(1.0, f[0].norm())) << describe(t);
  }
}

// --- repulsion --------------------------------------------------------------------

struct PairCase {
  Vec2 d;
  double C, R;
};

// Pair distances across the whole range: below the clamp, just above it, in between,
// and just inside the cut-off.
PairCase random_pair(std::mt19937& g, int c) {
  PairCase p;
  p.C = log_uni(g, 0.1, 10.0);
  p.R = log_uni(g, 0.05, 1.0);
  const double rmin = psys::repulsion::kMinFraction * p.R;
  double r = 0.0;
  switch (c % 8) {
    case 0: r = 0.999 * p.R; break;                           // just inside the cut-off
    case 1: r = p.R * uni(g, 0.99, 0.9999); break;            // near the cut-off
    case 2: r = 0.5 * rmin; break;                            // below the clamp
    case 3: r = log_uni(g, 1e-4 * p.R, 0.99 * rmin); break;   // below the clamp
    case 4: r = rmin * uni(g, 1.01, 1.5); break;              // just above the clamp
    default: r = log_uni(g, 1.01 * rmin, 0.99 * p.R); break;  // anywhere inside
  }
  p.d = r * unit_vec(g);
  return p;
}

std::string describe(const PairCase& p) {
  std::ostringstream os;
  os.precision(17);
  os << "pair d = (" << p.d.x() << ", " << p.d.y() << "), r = " << p.d.norm() << " = " << p.d.norm() / p.R
     << " R, C = " << p.C << ", R = " << p.R;
  return os.str();
}

TEST(KernelFdRepulsion, BlockMatchesFiniteDifferences) {
  std::mt19937 g(123);
  for (int c = 0; c < 800; ++c) {
    const PairCase p = random_pair(g, c);
    const Mat2 K = psys::repulsion::block(p.d, p.C, p.R);
    const Mat2 Kfd =
        fd_jacobian([&](const Vec2& d) { return psys::repulsion::force(d, p.C, p.R); }, p.d, kRelStep * p.d.norm());
    EXPECT_TRUE(Matches(K, Kfd)) << describe(p);
  }
}

TEST(KernelFdRepulsion, FourBlockStructureOfThePair) {
  std::mt19937 g(1234);
  for (int c = 0; c < 200; ++c) {
    const PairCase p = random_pair(g, c);
    // Absolute positions of the pair's own scale, so that a step of 1e-6 r is not lost
    // to the rounding of coordinates of order 1.
    const Vec2 xj = 10.0 * p.d.norm() * box_vec(g, 1.0), xi = xj + p.d;
    auto pair_force = [&](const VectorXd& X) {
      const Vec2 fi = psys::repulsion::force(X.segment<2>(0) - X.segment<2>(2), p.C, p.R);
      return stack({fi, Vec2(-fi)});
    };
    const MatrixXd Kfd = fd_jacobian(pair_force, stack({xi, xj}), kRelStep * p.d.norm());
    const Mat2 B = psys::repulsion::block(p.d, p.C, p.R);
    MatrixXd K(4, 4);
    K << B, -B, -B, B;
    EXPECT_TRUE(Matches(K, Kfd)) << describe(p);
  }
}

TEST(KernelFdRepulsion, ForceIsMinusEnergyGradient) {
  std::mt19937 g(321);
  for (int c = 0; c < 800; ++c) {
    const PairCase p = random_pair(g, c);
    const Vec2 f = psys::repulsion::force(p.d, p.C, p.R);
    const Vec2 grad =
        fd_gradient([&](const Vec2& d) { return psys::repulsion::energy(d, p.C, p.R); }, p.d, kRelStep * p.d.norm());
    EXPECT_TRUE(Matches(f, -grad)) << describe(p);
  }
}

TEST(KernelFdRepulsion, ValuesAtTheEdges) {
  std::mt19937 g(77);
  for (int c = 0; c < 100; ++c) {
    PairCase p = random_pair(g, c);
    const Vec2 n = p.d.normalized();
    const double R = p.R, C = p.C, rmin = psys::repulsion::kMinFraction * R;
    // At and outside the cut-off nothing acts ((R, 0) has |d|^2 = R^2 exactly).
    for (const Vec2& d :
         {Vec2(R, 0.0), Vec2(0.0, -R), Vec2((1.0 + 1e-9) * R * n), Vec2(1.5 * R * n), Vec2(3.0 * R * n)}) {
      EXPECT_EQ(psys::repulsion::force(d, C, R), Vec2::Zero());
      EXPECT_EQ(psys::repulsion::block(d, C, R), Mat2::Zero());
      EXPECT_EQ(psys::repulsion::energy(d, C, R), 0.0);
    }
    // Force and energy vanish continuously at the cut-off, and the energy is >= 0.
    const Vec2 inside = (1.0 - 1e-9) * R * n;
    EXPECT_LT(psys::repulsion::force(inside, C, R).norm(), 1e-8 * C);
    EXPECT_LT(psys::repulsion::energy(inside, C, R), 1e-12 * C * R);
    EXPECT_GE(psys::repulsion::energy(p.d, C, R), 0.0);
    // Force along +n with magnitude C (1/q - 1) above the clamp, C (1/0.01 - 1) below.
    const double r = p.d.norm();
    const double mag = C * (R / std::max(r, rmin) - 1.0);
    EXPECT_TRUE(Matches(mag * n, psys::repulsion::force(p.d, C, R), 1e-12)) << describe(p);
    // Force and energy are continuous across the clamp.
    const Vec2 lo = (1.0 - 1e-9) * rmin * n, hi = (1.0 + 1e-9) * rmin * n;
    EXPECT_NEAR(psys::repulsion::energy(lo, C, R), psys::repulsion::energy(hi, C, R), 1e-6 * C * rmin);
    EXPECT_TRUE(Matches(psys::repulsion::force(lo, C, R), psys::repulsion::force(hi, C, R), 1e-6));
    // Coincident particles exert nothing.
    EXPECT_EQ(psys::repulsion::force(Vec2::Zero(), C, R), Vec2::Zero());
    EXPECT_EQ(psys::repulsion::block(Vec2::Zero(), C, R), Mat2::Zero());
  }
}

// --- tolerance sanity: wrong blocks are rejected ------------------------------------

// Builds wrong variants of the true blocks (one sign flipped, one factor of 2) and
// checks that the finite-difference comparison rejects each of them by a wide margin,
// so that the tolerance above is known to be tight enough to catch such bugs.
TEST(KernelFdTolerance, CatchesSignAndFactorTwoErrors) {
  constexpr double kMargin = 10.0 * kTol;
  std::mt19937 g(2718);
  for (int c = 0; c < 100; ++c) {
    // Springs, compressed or stretched by at least 20%, with |w| >= 1 along the spring
    // direction as well as across it.
    const double l = log_uni(g, 0.05, 2.0);
    const Vec2 d = l * unit_vec(g);
    const Vec2 w = uni(g, 1.0, 5.0) * Vec2(d.normalized() + Vec2(-d.y(), d.x()) / l);
    const double ks = log_uni(g, 10.0, 300.0), kd = log_uni(g, 0.5, 5.0);
    const double L = (c % 2) ? l * uni(g, 1.2, 3.0) : l * uni(g, 0.2, 0.8);
    const Vec2 u = d / l;
    const Mat2 P = Mat2::Identity() - u * u.transpose();
    const psys::spring::Blocks b = psys::spring::blocks(d, w, ks, kd, L);
    const Mat2 Kd = psys::spring::blocks(d, w, 0.0, kd, L).K;  // damping part of K
    const Mat2 Kfd = fd_jacobian([&](const Vec2& x) { return psys::spring::force(x, w, ks, kd, L); }, d, kRelStep * l);
    const Mat2 Dfd =
        fd_jacobian([&](const Vec2& v) { return psys::spring::force(d, v, ks, kd, L); }, w, kRelStep * w.norm());
    ASSERT_TRUE(Matches(b.K, Kfd));
    EXPECT_GT(rel_err(-b.K, Kfd), kMargin);
    EXPECT_GT(rel_err(b.K - 2.0 * Kd, Kfd), kMargin) << "damping part of K with the wrong sign";
    EXPECT_GT(rel_err(b.K + Kd, Kfd), kMargin) << "damping part of K twice";
    EXPECT_GT(rel_err(b.K - ks * (1.0 - L / l) * P, Kfd), kMargin) << "(1 - L/l) P twice";
    EXPECT_GT(rel_err(b.K + 2.0 * ks * (1.0 - L / l) * P, Kfd), kMargin) << "(1 - L/l) P with the wrong sign";
    EXPECT_GT(rel_err(b.K + (kd / l) * (u * (P * w).transpose()), Kfd), kMargin) << "u w^T P term dropped";
    EXPECT_GT(rel_err(b.K.transpose(), Kfd), kMargin) << "K transposed";
    EXPECT_GT(rel_err(-b.D, Dfd), kMargin);
    EXPECT_GT(rel_err(2.0 * b.D, Dfd), kMargin);

    // Triangles away from rest (|A - A0| >= 0.3 |A|): the H term with the wrong sign,
    // and the blocks transposed.
    TriangleCase t = random_triangle(g, 0);
    const double A = psys::signed_area(t.x[0], t.x[1], t.x[2]);
    t.A0 = (c % 2) ? -A : A * uni(g, 1.3, 2.0);
    t.kA = log_uni(g, 1e3, 1e5);
    const auto K = psys::area::blocks(t.x[0], t.x[1], t.x[2], t.kA, t.A0);
    const auto K_rest = psys::area::blocks(t.x[0], t.x[1], t.x[2], t.kA, A);  // the g g^T part alone
    const MatrixXd Afd = fd_jacobian([&](const VectorXd& x) { return area_forces(x, t.kA, t.A0); },
                                     stack({t.x[0], t.x[1], t.x[2]}), kRelStep * tri_size(t));
    MatrixXd Kfull(6, 6), Kflip(6, 6), Ktrans(6, 6);
    for (int a = 0; a < 3; ++a)
      for (int bb = 0; bb < 3; ++bb) {
        const Mat2& Kab = K[3 * a + bb];
        Kfull.block<2, 2>(2 * a, 2 * bb) = Kab;
        Kflip.block<2, 2>(2 * a, 2 * bb) = Kab - 2.0 * (Kab - K_rest[3 * a + bb]);
        Ktrans.block<2, 2>(2 * a, 2 * bb) = Kab.transpose();
      }
    ASSERT_TRUE(Matches(Kfull, Afd));
    EXPECT_GT(rel_err(Kflip, Afd), kMargin) << "H term with the wrong sign; " << describe(t);
    EXPECT_GT(rel_err(Ktrans, Afd), kMargin) << "blocks transposed; " << describe(t);
    EXPECT_GT(rel_err(-Kfull, Afd), kMargin);

    // Repulsion just inside the cut-off (where the P term is small) and below the clamp.
    const double R = log_uni(g, 0.05, 0.5), C = R * log_uni(g, 1.0, 10.0);
    for (double q : {0.999, 0.5, 0.005}) {
      const Vec2 dd = q * R * unit_vec(g);
      const double r = dd.norm();
      const Vec2 n = dd / r;
      const Mat2 nn = n * n.transpose();
      const double phi = C * (R / std::max(r, psys::repulsion::kMinFraction * R) - 1.0);
      const Mat2 B = psys::repulsion::block(dd, C, R);
      const Mat2 Bfd = fd_jacobian([&](const Vec2& x) { return psys::repulsion::force(x, C, R); }, dd, kRelStep * r);
      ASSERT_TRUE(Matches(B, Bfd));
      EXPECT_GT(rel_err(B + (phi / r) * (Mat2::Identity() - nn), Bfd), kMargin) << "P term twice, q = " << q;
      EXPECT_GT(rel_err(-B, Bfd), kMargin) << "q = " << q;
      if (q > psys::repulsion::kMinFraction) {
        EXPECT_GT(rel_err(B + 2.0 * (C * R / (r * r)) * nn, Bfd), kMargin) << "phi' with the wrong sign, q = " << q;
      } else {
        EXPECT_GT(rel_err(B - (C * R / (r * r)) * nn, Bfd), kMargin) << "unclamped phi' below the clamp";
      }
    }
  }
}

// --- per-particle kinds: planes, gravity, center, damping -----------------------------

struct ParticleScene {
  psys::Scene scene;
  std::vector<Vec2> x, v;
};

// n particles, some of them locked, against random planes; no particle within 1e-4 of
// a contact boundary (where the plane force has a kink).
ParticleScene random_particle_scene(std::mt19937& g, int n) {
  ParticleScene ps;
  psys::Scene& s = ps.scene;
  s.params.collision_stiffness = log_uni(g, 10.0, 5000.0);
  s.params.center_strength = log_uni(g, 0.5, 50.0);
  s.params.viscous_damping = log_uni(g, 0.01, 2.0);
  s.params.gravity = uni(g, 1.0, 20.0);
  s.add_box_walls();
  s.planes.add(-0.2, 1.0, 0.8);
  for (int q = 0; q < 3; ++q) {
    const Vec2 nrm = uni(g, 0.1, 3.0) * unit_vec(g);
    s.planes.add(nrm.x(), nrm.y(), uni(g, -0.5, 1.0));
  }
  for (int i = 0; i < n; ++i) {
    const double r = uni(g, 0.01, 0.1);
    Vec2 x;
    bool ok = false;
    while (!ok) {
      x = box_vec(g, 1.1);
      ok = true;
      for (Index q = 0; q < s.planes.size(); ++q)
        if (std::abs(psys::plane::penetration(x, r, s.planes.normal[q], s.planes.offset[q])) < 1e-4) ok = false;
    }
    s.particles.add(x, box_vec(g, 3.0), uni(g, 0.05, 1.0), r, i % 5 == 4);
  }
  ps.x = s.particles.x;
  ps.v = s.particles.v;
  return ps;
}

// The 2n x 2n position Jacobian by finite differences of an add_forces range function.
template <class AddForces>
MatrixXd fd_particle_K(const ParticleScene& ps, AddForces&& add, bool wrt_v) {
  const Index n = ps.scene.particles.size();
  std::vector<Vec2> x = ps.x, v = ps.v;
  auto eval = [&](const VectorXd& y) {
    std::vector<Vec2>& target = wrt_v ? v : x;
    for (Index i = 0; i < n; ++i) target[i] = y.segment<2>(2 * i);
    const psys::ForceState st{0.0, x, v};
    std::vector<Vec2> f(x.size(), Vec2::Zero());
    add(psys::detail::ParticleRange{ps.scene, st, 0, n}, f.data());
    VectorXd out(2 * n);
    for (Index i = 0; i < n; ++i) out.segment<2>(2 * i) = f[i];
    return out;
  };
  VectorXd y(2 * n);
  for (Index i = 0; i < n; ++i) y.segment<2>(2 * i) = wrt_v ? ps.v[i] : ps.x[i];
  return fd_jacobian(eval, y, kRelStep);
}

template <class AddBlocks>
MatrixXd dense_diagonal(const ParticleScene& ps, AddBlocks&& add) {
  const Index n = ps.scene.particles.size();
  const psys::ForceState st{0.0, ps.x, ps.v};
  std::vector<Mat2> B(ps.x.size(), Mat2::Zero());
  add(psys::detail::ParticleRange{ps.scene, st, 0, n}, B.data(), B.data());  // each kind writes K or D
  MatrixXd M = MatrixXd::Zero(2 * n, 2 * n);
  for (Index i = 0; i < n; ++i) M.block<2, 2>(2 * i, 2 * i) = B[i];
  return M;
}

template <class Energy>
VectorXd fd_particle_energy_gradient(const ParticleScene& ps, Energy&& energy) {
  const Index n = ps.scene.particles.size();
  std::vector<Vec2> x = ps.x;
  auto eval = [&](const VectorXd& y) {
    for (Index i = 0; i < n; ++i) x[i] = y.segment<2>(2 * i);
    const psys::ForceState st{0.0, x, ps.v};
    return energy(psys::detail::ParticleRange{ps.scene, st, 0, n});
  };
  VectorXd y(2 * n);
  for (Index i = 0; i < n; ++i) y.segment<2>(2 * i) = ps.x[i];
  return fd_gradient(eval, y, kRelStep);
}

template <class AddForces>
VectorXd particle_forces(const ParticleScene& ps, AddForces&& add) {
  const Index n = ps.scene.particles.size();
  const psys::ForceState st{0.0, ps.x, ps.v};
  std::vector<Vec2> f(ps.x.size(), Vec2::Zero());
  add(psys::detail::ParticleRange{ps.scene, st, 0, n}, f.data());
  VectorXd out(2 * n);
  for (Index i = 0; i < n; ++i) out.segment<2>(2 * i) = f[i];
  return out;
}

::testing::AssertionResult BlockwiseMatches(const MatrixXd& analytic, const MatrixXd& fd) {
  for (Eigen::Index i = 0; i < analytic.rows() / 2; ++i)
    for (Eigen::Index j = 0; j < analytic.cols() / 2; ++j) {
      auto r = Matches(analytic.block<2, 2>(2 * i, 2 * j), fd.block<2, 2>(2 * i, 2 * j));
      if (!r) return r << "\nblock (" << i << ", " << j << ")";
    }
  return ::testing::AssertionSuccess();
}

::testing::AssertionResult PerParticleMatches(const VectorXd& analytic, const VectorXd& fd) {
  for (Eigen::Index i = 0; i < analytic.size() / 2; ++i) {
    auto r = Matches(analytic.segment<2>(2 * i), fd.segment<2>(2 * i));
    if (!r) return r << "\nparticle " << i;
  }
  return ::testing::AssertionSuccess();
}

TEST(KernelFdPlane, PenetrationForcesMatchBlocksAndEnergy) {
  std::mt19937 g(555);
  int contacts = 0;
  for (int c = 0; c < 60; ++c) {
    const ParticleScene ps = random_particle_scene(g, 10);
    const auto& s = ps.scene;
    for (Index i = 0; i < s.particles.size(); ++i)
      for (Index q = 0; q < s.planes.size(); ++q)
        if (!s.particles.locked[i] &&
            psys::plane::penetration(ps.x[i], s.particles.radius[i], s.planes.normal[q], s.planes.offset[q]) < 0.0)
          ++contacts;
    const MatrixXd K = dense_diagonal(ps, psys::plane::add_blocks);
    EXPECT_TRUE(BlockwiseMatches(K, fd_particle_K(ps, psys::plane::add_forces, false))) << "scene " << c;
    EXPECT_TRUE(BlockwiseMatches(MatrixXd::Zero(K.rows(), K.cols()), fd_particle_K(ps, psys::plane::add_forces, true)))
        << "scene " << c;
    EXPECT_TRUE(PerParticleMatches(particle_forces(ps, psys::plane::add_forces),
                                   -fd_particle_energy_gradient(ps, psys::plane::range_energy)))
        << "scene " << c;
  }
  EXPECT_GT(contacts, 100);
}

TEST(KernelFdPlane, FloorContactByHand) {
  // Radius 0.03 at y = -0.99 above the floor y = -1 (plane (0, 1, 1)): s = -0.02,
  // f = -k s n = (0, 0.02 k), U = 1/2 k s^2, K = -k n n^T.
  psys::Scene s;
  s.params.collision_stiffness = 1000.0;
  s.planes.add(0.0, 2.0, 2.0);  // the floor, unnormalised
  s.particles.add(Vec2(0.3, -0.99), Vec2(1.0, -1.0), 0.1, 0.03, false);
  s.particles.add(Vec2(0.3, -0.95), Vec2(1.0, -1.0), 0.1, 0.03, false);  // not touching
  s.particles.add(Vec2(0.3, -1.2), Vec2::Zero(), 0.1, 0.03, true);       // locked: skipped
  const psys::ForceState st{0.0, s.particles.x, s.particles.v};
  const psys::detail::ParticleRange r{s, st, 0, s.particles.size()};
  std::vector<Vec2> f(3, Vec2::Zero());
  std::vector<Mat2> K(3, Mat2::Zero());
  psys::plane::add_forces(r, f.data());
  psys::plane::add_blocks(r, K.data(), nullptr);
  EXPECT_NEAR(f[0].x(), 0.0, 1e-12);
  EXPECT_NEAR(f[0].y(), 20.0, 1e-9);
  EXPECT_EQ(f[1], Vec2::Zero());
  EXPECT_EQ(f[2], Vec2::Zero());
  Mat2 K0;
  K0 << 0.0, 0.0, 0.0, -1000.0;
  EXPECT_TRUE(Matches(K0, K[0], 1e-12));
  EXPECT_EQ(K[1], Mat2::Zero());
  EXPECT_EQ(K[2], Mat2::Zero());
  EXPECT_NEAR(psys::plane::range_energy(r), 0.5 * 1000.0 * 0.02 * 0.02, 1e-12);
}

TEST(KernelFdPerParticle, GravityCenterDampingMatchFiniteDifferences) {
  std::mt19937 g(808);
  for (int c = 0; c < 20; ++c) {
    const ParticleScene ps = random_particle_scene(g, 10);
    const Eigen::Index m = 2 * ps.scene.particles.size();
    const MatrixXd Z = MatrixXd::Zero(m, m);
    // Gravity: constant, no Jacobian; U = m |g| y.
    EXPECT_TRUE(BlockwiseMatches(Z, fd_particle_K(ps, psys::gravity::add_forces, false)));
    EXPECT_TRUE(BlockwiseMatches(Z, fd_particle_K(ps, psys::gravity::add_forces, true)));
    EXPECT_TRUE(PerParticleMatches(particle_forces(ps, psys::gravity::add_forces),
                                   -fd_particle_energy_gradient(ps, psys::gravity::range_energy)));
    // Center: K = -C I on unlocked particles.
    EXPECT_TRUE(BlockwiseMatches(dense_diagonal(ps, psys::center::add_blocks),
                                 fd_particle_K(ps, psys::center::add_forces, false)));
    EXPECT_TRUE(BlockwiseMatches(Z, fd_particle_K(ps, psys::center::add_forces, true)));
    EXPECT_TRUE(PerParticleMatches(particle_forces(ps, psys::center::add_forces),
                                   -fd_particle_energy_gradient(ps, psys::center::range_energy)));
    // Damping: D = -d I on unlocked particles.
    EXPECT_TRUE(BlockwiseMatches(dense_diagonal(ps, psys::damping::add_blocks),
                                 fd_particle_K(ps, psys::damping::add_forces, true)));
    EXPECT_TRUE(BlockwiseMatches(Z, fd_particle_K(ps, psys::damping::add_forces, false)));
    // Locked particles feel none of them.
    const VectorXd fg = particle_forces(ps, psys::gravity::add_forces);
    for (Index i = 0; i < ps.scene.particles.size(); ++i) {
      if (!ps.scene.particles.locked[i]) {
        EXPECT_NEAR(fg[2 * i + 1], -ps.scene.particles.mass[i] * ps.scene.params.gravity, 1e-12);
        continue;
      }
      EXPECT_EQ(fg.segment<2>(2 * i), Vec2::Zero());
      EXPECT_EQ(particle_forces(ps, psys::center::add_forces).segment<2>(2 * i), Vec2::Zero());
      EXPECT_EQ(particle_forces(ps, psys::damping::add_forces).segment<2>(2 * i), Vec2::Zero());
    }
  }
}

// --- drag springs ---------------------------------------------------------------------

TEST(KernelFdDrag, BlocksMatchFiniteDifferencesWithMovingTarget) {
  std::mt19937 g(9001);
  for (int c = 0; c < 200; ++c) {
    psys::Scene s;
    s.particles.add(box_vec(g, 1.0), box_vec(g, 3.0), 0.1, 0.03, false);
    s.drags.particle.push_back(0);
    s.drags.stiffness.push_back(log_uni(g, 1.0, 5000.0));
    s.drags.damping.push_back(log_uni(g, 0.05, 20.0));
    s.drags.path.push_back(
        {{0.0, box_vec(g, 1.0)}, {0.5, box_vec(g, 1.0)}, {1.25, box_vec(g, 1.0)}, {2.0, box_vec(g, 1.0)}});
    const double t = uni(g, 0.01, 1.99);
    const psys::DragTarget y = psys::drag_target(s.drags.path[0], t);
    // The target's velocity is the time derivative of its path (away from keyframes).
    const double ht = 1e-7;
    bool near_key = false;
    for (const auto& k : s.drags.path[0]) near_key = near_key || std::abs(k.t - t) < 10.0 * ht;
    if (!near_key) {
      const Vec2 dy =
          (psys::drag_target(s.drags.path[0], t + ht).y - psys::drag_target(s.drags.path[0], t - ht).y) / (2.0 * ht);
      EXPECT_TRUE(Matches(y.dy, dy, 1e-6)) << "t = " << t;
    }

    std::vector<Vec2> x = s.particles.x, v = s.particles.v;
    auto force_at = [&](const Vec2& xp, const Vec2& vp) {
      x[0] = xp;
      v[0] = vp;
      const psys::ForceState st{t, x, v};
      Vec2 f;
      psys::drag::element_forces(s, st, 0, 1, &f);
      return f;
    };
    const Vec2 x0 = s.particles.x[0], v0 = s.particles.v[0];
    const double l = (x0 - y.y).norm();
    const Mat2 Kfd = fd_jacobian([&](const Vec2& xp) { return force_at(xp, v0); }, x0, kRelStep * std::max(l, 1e-3));
    const Mat2 Dfd =
        fd_jacobian([&](const Vec2& vp) { return force_at(x0, vp); }, v0, kRelStep * std::max(1.0, v0.norm()));
    const Vec2 f0 = force_at(x0, v0);
    x[0] = x0;
    v[0] = v0;
    const psys::ForceState st{t, x, v};
    Mat2 K, D;
    psys::drag::element_blocks(s, st, 0, 1, psys::JacobianMode::exact, &K, &D);
    EXPECT_TRUE(Matches(K, Kfd)) << "drag K, t = " << t << ", " << describe("x", x0) << ", " << describe("y", y.y);
    EXPECT_TRUE(Matches(D, Dfd)) << "drag D, t = " << t;
    // The force is the zero-rest-length spring with w = v_p - dy/dt.
    EXPECT_TRUE(
        Matches(psys::spring::force(x0 - y.y, v0 - y.dy, s.drags.stiffness[0], s.drags.damping[0], 0.0), f0, 1e-12));
    // Energy: 1/2 k_s |x_p - y(t)|^2, with f = -dU/dx_p at fixed t.
    const Vec2 grad = fd_gradient(
        [&](const Vec2& xp) {
          x[0] = xp;
          const psys::ForceState se{t, x, v};
          return psys::drag::range_energy(s, se, 0, 1);
        },
        x0, kRelStep * std::max(l, 1e-3));
    const Vec2 f_elastic = -s.drags.stiffness[0] * (x0 - y.y);
    EXPECT_TRUE(Matches(f_elastic, -grad));
  }
}

}  // namespace
