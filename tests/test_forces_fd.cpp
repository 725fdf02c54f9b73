// Whole-system finite-difference checks through the public API: the dense Jacobians
// JacobianBlocks::dense_K / dense_D assembled from ForceSystem::jacobians against
// central differences of ForceSystem::forces with respect to every position and
// velocity coordinate, per force kind (ForceMask::only) and for all kinds together;
// and ForceSystem::energy's potential of every conservative kind against the forces
// (f = -grad U).
//
// Scenes are random (fixed seed) and small: particles inside and penetrating the box
// walls and an oblique plane, compressed and stretched springs, triangles with rest
// areas of both signs (some inverted), drag springs whose targets move between
// keyframes, repulsion pairs below the clamp, in the middle of the range and just
// inside the cut-off, and a locked particle.
//
// Step and tolerance: positions are of order 1 and every pair, spring and triangle in
// the scenes is longer than 1e-3, so a fixed step of 1e-6 (velocities: 1e-6 max(1, |v|))
// has a truncation error below 1e-6 relative and a round-off error around 1e-10 |f|.
// Each 2x2 block (i, j) must agree to kTol = 1e-5 relative to max(1, max |block|): two
// orders of magnitude above what the correct Jacobians show, and far below what a
// wrong sign or factor of 2 in any term gives (test_kernels_fd.cpp checks that margin).
// The scene generator keeps every particle at least 1e-4 away from any contact
// boundary, the repulsion cut-off and the repulsion clamp, where the forces have kinks.
#include <gtest/gtest.h>

#include "forces/bend.hpp"

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "forces/repulsion.hpp"
#include "psys/forces.hpp"
#include "psys/scene.hpp"
#include "psys/scene_fields.hpp"
#include "test_draws.hpp"

namespace {

using psys::test::box_vec;
using psys::test::kTol;
using psys::test::log_uni;
using psys::test::uni;
using psys::test::unit_vec;

using Eigen::MatrixXd;
using Eigen::VectorXd;
using psys::ForceKind;
using psys::ForceMask;
using psys::ForceState;
using psys::ForceSystem;
using psys::Index;
using psys::Mat2;
using psys::Scene;
using psys::Vec2;

constexpr double kStep = 1e-6;
using psys::repulsion::kMinFraction;  // the repulsion clamp, as a fraction of R

int pick(std::mt19937& g, int n) { return std::uniform_int_distribution<int>(0, n - 1)(g); }

// --- random scenes ------------------------------------------------------------------

struct Coverage {
  int contacts = 0, compressed = 0, stretched = 0, inverted = 0, below_clamp = 0, near_cutoff = 0, pairs = 0;
  int locked_with_spring = 0;
  int bends = 0;
};

// True if no particle sits within a kink's reach of the finite-difference steps.
bool away_from_kinks(const Scene& s) {
  const auto& p = s.particles;
  const double R = s.params.repulsion_radius, rmin = kMinFraction * R;
  for (Index i = 0; i < p.size(); ++i) {
    for (Index q = 0; q < s.planes.size(); ++q)
      if (std::abs(s.planes.normal[q].dot(p.x[i]) + s.planes.offset[q] - p.radius[i]) < 1e-4) return false;
    for (Index j = i + 1; j < p.size(); ++j) {
      const double r = (p.x[i] - p.x[j]).norm();
      if (r < 1e-3 || std::abs(r - R) < 1e-4 || std::abs(r - rmin) < 1e-4) return false;
    }
  }
  return true;
}

// A random scene with every force kind present and every toggle on (external force:
// gravity). The last three particles are placed next to earlier ones, at a distance
// below the repulsion clamp, in the middle of the range and just inside the cut-off.
// `drags` drag springs pull random particles (possibly the same one twice).
Scene random_scene(std::mt19937& g, int drags, Coverage* cov = nullptr) {
  Scene s;
  s.name = "fd";
  auto& P = s.params;
  P.gravity = uni(g, 5.0, 15.0);
  P.collision_stiffness = log_uni(g, 100.0, 3000.0);
  P.center_strength = log_uni(g, 1.0, 40.0);
  P.viscous_damping = log_uni(g, 0.05, 1.0);
  P.repulsion_strength = log_uni(g, 0.3, 5.0);
  P.repulsion_radius = uni(g, 0.2, 0.4);
  s.toggles.external = psys::ExternalForce::gravity;
  s.toggles.collisions = psys::CollisionMode::force;
  s.toggles.area = true;
  s.toggles.repulsion = true;
  s.add_box_walls();
  s.planes.add(-0.2, 1.0, 0.8);

  const int n = 10, free_n = n - 3;
  const int locked = pick(g, free_n);
  const double R = P.repulsion_radius, rmin = kMinFraction * R;
  do {
    s.particles = psys::Particles{};
    for (int i = 0; i < free_n; ++i)
      s.particles.add(box_vec(g, 1.08), box_vec(g, 3.0), uni(g, 0.05, 0.5), uni(g, 0.02, 0.08), i == locked);
    const std::array<double, 3> dist = {rmin * uni(g, 0.3, 0.8), R * uni(g, 0.05, 0.8), 0.999 * R};
    for (double r : dist) {
      const Vec2 x = s.particles.x[static_cast<std::size_t>(pick(g, free_n))] + r * unit_vec(g);
      s.particles.add(x, box_vec(g, 3.0), uni(g, 0.05, 0.5), uni(g, 0.02, 0.08), false);
    }
  } while (!away_from_kinks(s));

  // Springs between random pairs (one of them on the locked particle), rest lengths
  // 0.5..0.95 or 1.05..2 times the current length.
  for (int k = 0; k < 14; ++k) {
    Index i = pick(g, n), j = pick(g, n);
    if (k == 0) i = locked;
    if (i == j) continue;
    s.add_spring(i, j);
    s.springs.rest.back() *= (k % 2) ? uni(g, 0.5, 0.95) : uni(g, 1.05, 2.0);
    s.springs.stiffness.back() = log_uni(g, 10.0, 2000.0);
    s.springs.damping.back() = log_uni(g, 0.1, 5.0);
  }
  // Triangles: rest areas of the same sign (some at rest) or the opposite sign.
  for (int k = 0; k < 5; ++k) {
    const Index a = pick(g, n), b = pick(g, n), c = pick(g, n);
    if (a == b || b == c || a == c) continue;
    s.add_triangle(a, b, c);
    double& A0 = s.triangles.rest_area.back();
    A0 *= (k % 2) ? -uni(g, 0.5, 1.5) : uni(g, 0.5, 1.5);
    s.triangles.stiffness.back() = log_uni(g, 100.0, 1e4);
  }
  // Drag springs with four keyframes over [0, 2].
  for (int k = 0; k < drags; ++k) {
    s.drags.particle.push_back(pick(g, n));
    s.drags.stiffness.push_back(log_uni(g, 10.0, 2000.0));
    s.drags.damping.push_back(log_uni(g, 0.1, 5.0));
    std::vector<psys::Keyframe> path;
    for (double t : {0.0, 0.6, 1.3, 2.0}) path.push_back({t, box_vec(g, 1.0)});
    s.drags.path.push_back(path);
  }
  // Bending springs on triples with arms of at least 0.05, rest angles up to 2.5 rad
  // away from the current angle (never near the wrap of theta - theta0 at +-pi).
  for (int k = 0; k < 6; ++k) {
    const Index i = pick(g, n), j = pick(g, n), l = pick(g, n);
    if (i == j || j == l || i == l) continue;
    const auto& x = s.particles.x;
    if ((x[i] - x[j]).norm() < 0.05 || (x[l] - x[j]).norm() < 0.05) continue;
    psys::fields::add_element(s, psys::fields::array<psys::Bends>(), i, j, l);
    s.bends.rest_angle.back() = psys::bend::wrap_angle(s.bends.rest_angle.back() + uni(g, -2.5, 2.5));
    s.bends.stiffness.back() = log_uni(g, 0.05, 20.0);
    s.bends.damping.back() = log_uni(g, 0.01, 1.0);
    if (cov) ++cov->bends;
  }

  if (cov) {
    const auto& p = s.particles;
    for (Index i = 0; i < p.size(); ++i) {
      if (p.locked[i]) continue;
      for (Index q = 0; q < s.planes.size(); ++q)
        if (s.planes.normal[q].dot(p.x[i]) + s.planes.offset[q] - p.radius[i] < 0.0) ++cov->contacts;
    }
    for (Index k = 0; k < s.springs.size(); ++k) {
      const auto [i, j] = s.springs.ij[k];
      const double l = (p.x[i] - p.x[j]).norm();
      if (l < s.springs.rest[k])
        ++cov->compressed;
      else
        ++cov->stretched;
      if (p.locked[i] || p.locked[j]) ++cov->locked_with_spring;
    }
    for (Index k = 0; k < s.triangles.size(); ++k) {
      const auto [a, b, c] = s.triangles.ijk[k];
      if (psys::signed_area(p.x[a], p.x[b], p.x[c]) * s.triangles.rest_area[k] < 0.0) ++cov->inverted;
    }
    for (Index i = 0; i < p.size(); ++i)
      for (Index j = i + 1; j < p.size(); ++j) {
        const double r = (p.x[i] - p.x[j]).norm();
        if (r < R) ++cov->pairs;
        if (r < rmin) ++cov->below_clamp;
        if (r < R && r > 0.99 * R) ++cov->near_cutoff;
      }
  }
  return s;
}

// A time strictly between two keyframes of the drag paths.
double random_time(std::mt19937& g) {
  const std::array<std::array<double, 2>, 3> spans = {{{0.0, 0.6}, {0.6, 1.3}, {1.3, 2.0}}};
  const auto& sp = spans[static_cast<std::size_t>(pick(g, 3))];
  return uni(g, sp[0] + 0.05, sp[1] - 0.05);
}

// --- finite differences of ForceSystem ----------------------------------------------

struct Dense {
  MatrixXd K, D;
};

Dense fd_jacobians(ForceSystem& fs, double t, const std::vector<Vec2>& x, const std::vector<Vec2>& v, ForceMask mask) {
  const Index n = static_cast<Index>(x.size());
  std::vector<Vec2> xs = x, vs = v, fp(x.size()), fm(x.size());
  Dense J{MatrixXd(2 * n, 2 * n), MatrixXd(2 * n, 2 * n)};
  auto column = [&](MatrixXd& M, Index col, double h) {
    for (Index i = 0; i < n; ++i) M.block<2, 1>(2 * i, col) = (fp[i] - fm[i]) / (2.0 * h);
  };
  for (Index p = 0; p < n; ++p)
    for (int c = 0; c < 2; ++c) {
      const double h = kStep;
      xs[p][c] = x[p][c] + h;
      fs.forces(ForceState{t, xs, vs}, fp, mask);
      xs[p][c] = x[p][c] - h;
      fs.forces(ForceState{t, xs, vs}, fm, mask);
      xs[p][c] = x[p][c];
      column(J.K, 2 * p + c, h);

      const double hv = kStep * std::max(1.0, v[p].cwiseAbs().maxCoeff());
      vs[p][c] = v[p][c] + hv;
      fs.forces(ForceState{t, xs, vs}, fp, mask);
      vs[p][c] = v[p][c] - hv;
      fs.forces(ForceState{t, xs, vs}, fm, mask);
      vs[p][c] = v[p][c];
      column(J.D, 2 * p + c, hv);
    }
  return J;
}

// Central-difference gradient of one kind's potential with respect to every position.
VectorXd fd_energy_gradient(const ForceSystem& fs, double t, const std::vector<Vec2>& x, const std::vector<Vec2>& v,
                            ForceKind kind) {
  const Index n = static_cast<Index>(x.size());
  std::vector<Vec2> xs = x;
  VectorXd grad(2 * n);
  for (Index p = 0; p < n; ++p)
    for (int c = 0; c < 2; ++c) {
      xs[p][c] = x[p][c] + kStep;
      const double up = fs.energy(ForceState{t, xs, v}).potential[static_cast<std::size_t>(kind)];
      xs[p][c] = x[p][c] - kStep;
      const double um = fs.energy(ForceState{t, xs, v}).potential[static_cast<std::size_t>(kind)];
      xs[p][c] = x[p][c];
      grad[2 * p + c] = (up - um) / (2.0 * kStep);
    }
  return grad;
}

// Every 2x2 block (i, j) of `analytic` against `fd`, to kTol relative to
// max(1, max |analytic block|). Reports the worst block.
::testing::AssertionResult BlocksMatch(const MatrixXd& analytic, const MatrixXd& fd, double* worst_out = nullptr) {
  double worst = 0.0;
  Eigen::Index wi = 0, wj = 0;
  for (Eigen::Index i = 0; i < analytic.rows() / 2; ++i)
    for (Eigen::Index j = 0; j < analytic.cols() / 2; ++j) {
      const Mat2 a = analytic.block<2, 2>(2 * i, 2 * j), f = fd.block<2, 2>(2 * i, 2 * j);
      const double e = (a - f).cwiseAbs().maxCoeff() / std::max(1.0, a.cwiseAbs().maxCoeff());
      if (e > worst) {
        worst = e;
        wi = i;
        wj = j;
      }
    }
  if (worst_out) *worst_out = std::max(*worst_out, worst);
  if (worst <= kTol) return ::testing::AssertionSuccess();
  std::ostringstream os;
  os.precision(12);
  os << "block (" << wi << ", " << wj << "): relative error " << worst << " > " << kTol << "\nanalytic:\n"
     << analytic.block<2, 2>(2 * wi, 2 * wj) << "\nfinite difference:\n"
     << fd.block<2, 2>(2 * wi, 2 * wj);
  return ::testing::AssertionFailure() << os.str();
}

// Per particle: f_i against -grad_i U, to kTol relative to max(1, |f_i|).
::testing::AssertionResult ForcesMatch(const std::vector<Vec2>& f, const VectorXd& minus_grad,
                                       double* worst_out = nullptr) {
  double worst = 0.0;
  std::size_t wi = 0;
  for (std::size_t i = 0; i < f.size(); ++i) {
    const Vec2 g = minus_grad.segment<2>(2 * static_cast<Eigen::Index>(i));
    const double e = (f[i] - g).cwiseAbs().maxCoeff() / std::max(1.0, f[i].cwiseAbs().maxCoeff());
    if (e > worst) {
      worst = e;
      wi = i;
    }
  }
  if (worst_out) *worst_out = std::max(*worst_out, worst);
  if (worst <= kTol) return ::testing::AssertionSuccess();
  std::ostringstream os;
  os.precision(12);
  os << "particle " << wi << ": relative error " << worst << " > " << kTol << "\nforce: " << f[wi].transpose()
     << "\n-grad U: " << minus_grad.segment<2>(2 * static_cast<Eigen::Index>(wi)).transpose();
  return ::testing::AssertionFailure() << os.str();
}

std::string kind_name(ForceKind k) { return std::string(psys::to_string(k)); }

// --- tests ----------------------------------------------------------------------------

// Each kind alone: dense K and D against finite differences of its forces.
TEST(ForceFdJacobians, EachKindMatchesFiniteDifferences) {
  std::mt19937 g(1001);
  Coverage cov;
  double worst = 0.0;
  for (int sc = 0; sc < 30; ++sc) {
    const int drags = 1 + sc % 3;
    const Scene scene = random_scene(g, drags, &cov);
    ForceSystem fs(scene, sc % 2 ? psys::Execution::always_parallel() : psys::Execution{});
    const double t = random_time(g);
    const ForceState st{t, scene.particles.x, scene.particles.v};
    for (ForceKind kind : psys::kAllForceKinds) {
      const ForceMask mask = ForceMask::only(kind);
      psys::JacobianBlocks J;
      fs.jacobians(st, J, mask);
      const Dense F = fd_jacobians(fs, t, scene.particles.x, scene.particles.v, mask);
      EXPECT_TRUE(BlocksMatch(J.dense_K(scene), F.K, &worst))
          << "K of " << kind_name(kind) << ", scene " << sc << " (" << drags << " drag springs)";
      EXPECT_TRUE(BlocksMatch(J.dense_D(scene), F.D, &worst))
          << "D of " << kind_name(kind) << ", scene " << sc << " (" << drags << " drag springs)";
    }
  }
  // The scenes exercise what they are meant to.
  EXPECT_GT(cov.contacts, 20);
  EXPECT_GT(cov.compressed, 50);
  EXPECT_GT(cov.stretched, 50);
  EXPECT_GT(cov.inverted, 20);
  EXPECT_GE(cov.below_clamp, 25);
  EXPECT_GE(cov.near_cutoff, 25);
  EXPECT_GT(cov.locked_with_spring, 20);
  EXPECT_GT(cov.bends, 100);
  RecordProperty("worst_relative_error", std::to_string(worst));
}

// All active kinds together, through the default (toggle-driven) overloads, for each
// external force; and with every kind at once (ForceMask::all()).
TEST(ForceFdJacobians, ActiveKindsTogetherMatchFiniteDifferences) {
  std::mt19937 g(2002);
  for (int sc = 0; sc < 12; ++sc) {
    const int drags = 1 + sc % 2;
    Scene scene = random_scene(g, drags);
    ForceSystem fs(scene);
    const double t = random_time(g);
    const ForceState st{t, scene.particles.x, scene.particles.v};
    for (auto ext : {psys::ExternalForce::gravity, psys::ExternalForce::center, psys::ExternalForce::none}) {
      scene.toggles.external = ext;
      const ForceMask active = psys::active_forces(scene);
      EXPECT_EQ(active.has(ForceKind::gravity), ext == psys::ExternalForce::gravity);
      EXPECT_EQ(active.has(ForceKind::center), ext == psys::ExternalForce::center);
      for (ForceKind k : {ForceKind::damping, ForceKind::plane, ForceKind::spring, ForceKind::drag, ForceKind::area,
                          ForceKind::bend, ForceKind::repulsion})
        EXPECT_TRUE(active.has(k)) << kind_name(k);
      psys::JacobianBlocks J;
      fs.jacobians(st, J);
      const Dense F = fd_jacobians(fs, t, scene.particles.x, scene.particles.v, active);
      EXPECT_TRUE(BlocksMatch(J.dense_K(scene), F.K))
          << "K, external " << psys::to_string(ext) << ", scene " << sc << " (" << drags << " drag springs)";
      EXPECT_TRUE(BlocksMatch(J.dense_D(scene), F.D))
          << "D, external " << psys::to_string(ext) << ", scene " << sc << " (" << drags << " drag springs)";

      // The default overload of forces() is the active mask.
      std::vector<Vec2> f0(scene.particles.x.size()), f1(scene.particles.x.size());
      fs.forces(st, f0);
      fs.forces(st, f1, active);
      for (std::size_t i = 0; i < f0.size(); ++i) EXPECT_EQ(f0[i], f1[i]) << "particle " << i;
    }
    scene.toggles.external = psys::ExternalForce::gravity;

    // Every kind at once, and the total as the sum of the kinds.
    psys::JacobianBlocks J;
    fs.jacobians(st, J, ForceMask::all());
    const Dense F = fd_jacobians(fs, t, scene.particles.x, scene.particles.v, ForceMask::all());
    EXPECT_TRUE(BlocksMatch(J.dense_K(scene), F.K))
        << "K, all kinds, scene " << sc << " (" << drags << " drag springs)";
    EXPECT_TRUE(BlocksMatch(J.dense_D(scene), F.D))
        << "D, all kinds, scene " << sc << " (" << drags << " drag springs)";
    const std::size_t n = scene.particles.x.size();
    std::vector<Vec2> total(n), part(n), sum(n, Vec2::Zero());
    fs.forces(st, total, ForceMask::all());
    for (ForceKind k : psys::kAllForceKinds) {
      fs.forces(st, part, ForceMask::only(k));
      for (std::size_t i = 0; i < n; ++i) sum[i] += part[i];
    }
    for (std::size_t i = 0; i < n; ++i)
      EXPECT_LT((total[i] - sum[i]).cwiseAbs().maxCoeff(), 1e-12 * std::max(1.0, total[i].cwiseAbs().maxCoeff()))
          << "particle " << i << ", scene " << sc;
  }
}

// f = -grad U for every conservative kind, with the toggles that make the kind active.
// Damping coefficients are set to 0 so that springs and drag springs are conservative
// (the drag potential depends on t through the target; the gradient is at fixed t).
TEST(ForceFdEnergy, ConservativeForcesAreMinusEnergyGradient) {
  std::mt19937 g(3003);
  const std::array<ForceKind, 8> conservative = {ForceKind::gravity, ForceKind::center,   ForceKind::plane,
                                                 ForceKind::spring,  ForceKind::area,     ForceKind::drag,
                                                 ForceKind::bend,    ForceKind::repulsion};
  double worst = 0.0;
  for (int sc = 0; sc < 24; ++sc) {
    const int drags = 1 + sc % 2;
    Scene scene = random_scene(g, drags);
    scene.params.viscous_damping = 0.0;
    std::fill(scene.springs.damping.begin(), scene.springs.damping.end(), 0.0);
    std::fill(scene.drags.damping.begin(), scene.drags.damping.end(), 0.0);
    std::fill(scene.bends.damping.begin(), scene.bends.damping.end(), 0.0);
    ForceSystem fs(scene);
    const double t = random_time(g);
    const ForceState st{t, scene.particles.x, scene.particles.v};
    for (ForceKind kind : conservative) {
      scene.toggles.external = kind == ForceKind::center ? psys::ExternalForce::center : psys::ExternalForce::gravity;
      ASSERT_TRUE(psys::active_forces(scene).has(kind)) << kind_name(kind);
      std::vector<Vec2> f(scene.particles.x.size());
      fs.forces(st, f, ForceMask::only(kind));
      VectorXd minus_grad = -fd_energy_gradient(fs, t, scene.particles.x, scene.particles.v, kind);
      EXPECT_TRUE(ForcesMatch(f, minus_grad, &worst))
          << kind_name(kind) << ", scene " << sc << " (" << drags << " drag springs), t = " << t;
    }
  }
  RecordProperty("worst_relative_error", std::to_string(worst));
}

// The same with the springs' and drag springs' damping on but no relative velocity
// along them: all particles at rest and the drag targets held (t after the last
// keyframe), so the damping terms vanish and the forces are conservative again.
TEST(ForceFdEnergy, DampedSpringsAtRestAreConservative) {
  std::mt19937 g(3004);
  for (int sc = 0; sc < 10; ++sc) {
    const int drags = 1 + sc % 2;
    Scene scene = random_scene(g, drags);
    for (auto& v : scene.particles.v) v.setZero();
    ForceSystem fs(scene);
    const double t = 2.5;  // after the last keyframe: dy/dt = 0
    const ForceState st{t, scene.particles.x, scene.particles.v};
    for (ForceKind kind : {ForceKind::spring, ForceKind::drag, ForceKind::bend}) {
      std::vector<Vec2> f(scene.particles.x.size());
      fs.forces(st, f, ForceMask::only(kind));
      EXPECT_TRUE(ForcesMatch(f, -fd_energy_gradient(fs, t, scene.particles.x, scene.particles.v, kind)))
          << kind_name(kind) << ", scene " << sc << " (" << drags << " drag springs)";
    }
  }
}

TEST(ForceFdEnergy, KineticAndInactiveKinds) {
  std::mt19937 g(3005);
  for (int sc = 0; sc < 5; ++sc) {
    Scene scene = random_scene(g, 2);
    ForceSystem fs(scene);
    const ForceState st{random_time(g), scene.particles.x, scene.particles.v};
    double kinetic = 0.0;
    for (Index i = 0; i < scene.particles.size(); ++i)
      if (!scene.particles.locked[i]) kinetic += 0.5 * scene.particles.mass[i] * scene.particles.v[i].squaredNorm();
    auto E = fs.energy(st);
    EXPECT_NEAR(E.kinetic, kinetic, 1e-12 * kinetic);
    EXPECT_EQ(E.potential[static_cast<std::size_t>(ForceKind::damping)], 0.0);
    EXPECT_EQ(E.potential[static_cast<std::size_t>(ForceKind::center)], 0.0);  // external = gravity
    EXPECT_GT(E.potential[static_cast<std::size_t>(ForceKind::plane)], 0.0);   // some particle penetrates
    EXPECT_GT(E.potential[static_cast<std::size_t>(ForceKind::repulsion)], 0.0);
    EXPECT_NEAR(E.total(), E.kinetic + E.potential_total(), 1e-12 * std::abs(E.total()));
    scene.toggles.external = psys::ExternalForce::none;
    scene.toggles.collisions = psys::CollisionMode::impulse;
    scene.toggles.area = false;
    scene.toggles.repulsion = false;
    E = fs.energy(st);
    for (ForceKind k : {ForceKind::gravity, ForceKind::center, ForceKind::plane, ForceKind::area, ForceKind::repulsion})
      EXPECT_EQ(E.potential[static_cast<std::size_t>(k)], 0.0) << kind_name(k);
  }
}

// The drag spring between keyframes, by hand: the target moves, so the damping acts on
// w = v_p - dy/dt, not on v_p.
TEST(ForceFdDrag, MovingTargetByHand) {
  Scene scene;
  scene.particles.add(Vec2(0.5, 0.2), Vec2(0.3, -0.4), 0.1, 0.03, false);
  scene.particles.add(Vec2(-0.5, 0.1), Vec2(1.0, 1.0), 0.1, 0.03, false);
  const double ks = 200.0, kd = 10.0;
  scene.drags.particle = {0};
  scene.drags.stiffness = {ks};
  scene.drags.damping = {kd};
  scene.drags.path = {{{0.0, Vec2(0.0, 0.0)}, {1.0, Vec2(1.0, 2.0)}, {3.0, Vec2(-1.0, 0.0)}}};
  ForceSystem fs(scene);
  const double t = 2.0;
  const Vec2 y(0.0, 1.0), dy(-1.0, -1.0);  // halfway along the second segment
  const ForceState st{t, scene.particles.x, scene.particles.v};
  std::vector<Vec2> f(2);
  fs.forces(st, f, ForceMask::only(ForceKind::drag));
  const Vec2 d = scene.particles.x[0] - y, w = scene.particles.v[0] - dy;
  const Vec2 u = d.normalized();
  const Vec2 expected = -(ks * d.norm() + kd * w.dot(u)) * u;
  EXPECT_LT((f[0] - expected).norm(), 1e-12 * expected.norm());
  EXPECT_EQ(f[1], Vec2::Zero());
  const Vec2 if_static = -(ks * d.norm() + kd * scene.particles.v[0].dot(u)) * u;
  EXPECT_GT((expected - if_static).norm(), 1.0);  // the target's velocity matters here

  // And its blocks against finite differences at this t.
  psys::JacobianBlocks J;
  fs.jacobians(st, J, ForceMask::only(ForceKind::drag));
  const Dense F = fd_jacobians(fs, t, scene.particles.x, scene.particles.v, ForceMask::only(ForceKind::drag));
  EXPECT_TRUE(BlocksMatch(J.dense_K(scene), F.K));
  EXPECT_TRUE(BlocksMatch(J.dense_D(scene), F.D));
  // Following the target exactly (v_p = dy/dt) leaves only the elastic pull.
  std::vector<Vec2> v = scene.particles.v;
  v[0] = dy;
  fs.forces(ForceState{t, scene.particles.x, v}, f, ForceMask::only(ForceKind::drag));
  EXPECT_LT((f[0] + ks * d).norm(), 1e-12 * ks * d.norm());
}

// Several drag springs: each pulls its own particle with its own force, and the total
// is the sum. The smallest scene that shows it: two particles at rest, each dragged to
// a fixed target, f_p = -k_s (x_p - y_p).
TEST(ForceFdDrag, EveryDragSpringPullsItsOwnParticle) {
  Scene scene;
  scene.particles.add(Vec2(0.5, 0.0), Vec2::Zero(), 0.1, 0.03, false);
  scene.particles.add(Vec2(-0.5, 0.0), Vec2::Zero(), 0.1, 0.03, false);
  scene.particles.add(Vec2(0.0, 0.5), Vec2::Zero(), 0.1, 0.03, false);
  scene.drags.particle = {0, 1, 2, 2};
  scene.drags.stiffness = {100.0, 200.0, 300.0, 400.0};
  scene.drags.damping = {1.0, 1.0, 1.0, 1.0};
  scene.drags.path = {
      {{0.0, Vec2(0.0, 0.0)}}, {{0.0, Vec2(0.0, -1.0)}}, {{0.0, Vec2(1.0, 0.5)}}, {{0.0, Vec2(0.0, 0.0)}}};
  ForceSystem fs(scene);
  const ForceState st{1.0, scene.particles.x, scene.particles.v};
  std::vector<Vec2> f(3);
  fs.forces(st, f, ForceMask::only(ForceKind::drag));
  const std::array<Vec2, 3> expected = {Vec2(-50.0, 0.0),                       // 100 * (0, 0) - (0.5, 0)
                                        Vec2(100.0, -200.0),                    // 200 * (0, -1) - (-0.5, 0)
                                        Vec2(300.0, 0.0) + Vec2(0.0, -200.0)};  // two springs on particle 2
  for (std::size_t i = 0; i < 3; ++i)
    EXPECT_LT((f[i] - expected[i]).norm(), 1e-10)
        << "particle " << i << ": force " << f[i].transpose() << ", expected " << expected[i].transpose();
  // The blocks agree: one -k_s I per drag spring on its particle.
  psys::JacobianBlocks J;
  fs.jacobians(st, J, ForceMask::only(ForceKind::drag));
  const MatrixXd K = J.dense_K(scene);
  EXPECT_TRUE(
      BlocksMatch(K, fd_jacobians(fs, 1.0, scene.particles.x, scene.particles.v, ForceMask::only(ForceKind::drag)).K));
  EXPECT_DOUBLE_EQ(K(4, 4), -700.0);
}

// Locked particles feel no per-particle force (gravity, center, damping, planes) and
// have no per-particle blocks or energy, but element forces still act on them.
TEST(ForceFdScene, LockedParticlesSkipPerParticleForces) {
  Scene scene;
  scene.toggles.collisions = psys::CollisionMode::force;
  scene.add_box_walls();
  scene.particles.add(Vec2(0.2, -0.99), Vec2(1.0, 1.0), 0.1, 0.03, true);   // locked, in the floor
  scene.particles.add(Vec2(0.3, -0.99), Vec2(1.0, 1.0), 0.1, 0.03, false);  // free, in the floor
  scene.add_spring(0, 1);
  scene.springs.rest[0] = 0.2;
  ForceSystem fs(scene);
  const ForceState st{0.0, scene.particles.x, scene.particles.v};
  EXPECT_EQ(scene.particles.v[0], Vec2::Zero());
  for (ForceKind k : {ForceKind::gravity, ForceKind::center, ForceKind::damping, ForceKind::plane}) {
    std::vector<Vec2> f(2);
    fs.forces(st, f, ForceMask::only(k));
    EXPECT_EQ(f[0], Vec2::Zero()) << kind_name(k);
    EXPECT_NE(f[1], Vec2::Zero()) << kind_name(k);
    psys::JacobianBlocks J;
    fs.jacobians(st, J, ForceMask::only(k));
    EXPECT_EQ(J.particle_K[0], Mat2::Zero()) << kind_name(k);
    EXPECT_EQ(J.particle_D[0], Mat2::Zero()) << kind_name(k);
  }
  std::vector<Vec2> f(2);
  fs.forces(st, f, ForceMask::only(ForceKind::spring));
  EXPECT_NE(f[0], Vec2::Zero());
  EXPECT_EQ(f[0], -f[1]);
  // One penetrating free particle: the plane energy is that particle's alone.
  const auto E = fs.energy(st);
  EXPECT_NEAR(E.potential[static_cast<std::size_t>(ForceKind::plane)], 0.5 * 1000.0 * 0.02 * 0.02, 1e-12);
  EXPECT_NEAR(E.potential[static_cast<std::size_t>(ForceKind::gravity)], 0.1 * 9.81 * -0.99, 1e-12);
}

// The per-kind block lists are what dense_K/dense_D assemble: element order, sizes and
// the sorted repulsion pairs (i < j).
TEST(ForceFdScene, BlockListsHaveElementShape) {
  std::mt19937 g(4004);
  const Scene scene = random_scene(g, 2);
  ForceSystem fs(scene);
  const ForceState st{random_time(g), scene.particles.x, scene.particles.v};
  psys::JacobianBlocks J;
  fs.jacobians(st, J, ForceMask::all());
  EXPECT_EQ(J.particle_K.size(), scene.particles.x.size());
  EXPECT_EQ(J.of(psys::ForceKind::spring).K.size(), scene.springs.ij.size());
  EXPECT_EQ(J.of(psys::ForceKind::spring).D.size(), scene.springs.ij.size());
  EXPECT_EQ(J.of(psys::ForceKind::drag).K.size(), scene.drags.particle.size());
  EXPECT_EQ((J.of(psys::ForceKind::area).K.size() / 9), scene.triangles.ijk.size());
  EXPECT_TRUE(J.of(psys::ForceKind::area).D.empty());
  EXPECT_GT(scene.bends.size(), 0);
  EXPECT_EQ(J.of(psys::ForceKind::bend).K.size(), 9 * std::size_t(scene.bends.size()));
  EXPECT_EQ(J.of(psys::ForceKind::bend).D.size(), 9 * std::size_t(scene.bends.size()));
  ASSERT_EQ(J.pair_ij.size(), J.pair_K.size());
  std::size_t pairs = 0;
  const double R = scene.params.repulsion_radius;
  for (Index i = 0; i < scene.particles.size(); ++i)
    for (Index j = i + 1; j < scene.particles.size(); ++j)
      if ((scene.particles.x[i] - scene.particles.x[j]).norm() < R) ++pairs;
  EXPECT_EQ(J.pair_ij.size(), pairs);
  for (std::size_t p = 0; p < J.pair_ij.size(); ++p) {
    EXPECT_LT(J.pair_ij[p][0], J.pair_ij[p][1]);
    if (p > 0) {
      EXPECT_LT(J.pair_ij[p - 1], J.pair_ij[p]);
    }
  }
  // Without a kind in the mask its lists are empty.
  fs.jacobians(st, J, ForceMask::only(ForceKind::gravity));
  EXPECT_TRUE(J.of(psys::ForceKind::spring).K.empty());
  EXPECT_TRUE(J.of(psys::ForceKind::area).K.empty());
  EXPECT_TRUE(J.of(psys::ForceKind::drag).K.empty());
  EXPECT_TRUE(J.of(psys::ForceKind::bend).K.empty());
  EXPECT_TRUE(J.pair_K.empty());
  EXPECT_TRUE(J.dense_K(scene).isZero(0.0));
  EXPECT_TRUE(J.dense_D(scene).isZero(0.0));
}

}  // namespace
