// Bending spring over a particle triple (i, j, k), j the hinge: a damped angular
// spring on the signed angle theta from a = x_i - x_j to b = x_k - x_j,
//   theta = atan2(a x b, a . b),  delta = theta - theta0 wrapped into (-pi, pi]
//   g_i = -J a / |a|^2,  g_k = J b / |b|^2,  g_j = -(g_i + g_k)   (g = dtheta/dx, J a = (-a_y, a_x))
//   dtheta/dt = g . v = sum_p g_p . v_p
//   f_p = -(k_b delta + k_d dtheta/dt) g_p,   U = 1/2 k_b delta^2
// With H the Hessian of theta (blocks below) and c = k_b delta + k_d dtheta/dt:
//   K_pq = -k_b g_p g_q^T - c H_pq - k_d g_p (sum_r H_qr v_r)^T,   D_pq = -k_d g_p g_q^T
// H's blocks, from the Hessian of a vector's angle h(a) = -(J a a^T + a a^T J^T) / |a|^4:
//   H_ii = -h(a), H_ij = H_ji = h(a), H_kk = h(b), H_kj = H_jk = -h(b),
//   H_jj = h(b) - h(a), H_ik = H_ki = 0.
// Solver blocks (forces.hpp, JacobianMode::solver): the terms with H are dropped,
// leaving K = -k_b g g^T and D = -k_d g g^T, both negative semi-definite.
#pragma once
#include <array>
#include <cmath>
#include <numbers>

#include "forces/table.hpp"

namespace psys::bend {

// Below this squared arm length the angle is undefined; the bend then exerts no
// force (only reachable when a particle sits exactly on the hinge).
inline constexpr double kMinArm2 = 1e-300;

using psys::wrap_angle;

struct Geometry {
  bool valid = false;
  double delta = 0.0;                                                  // theta - theta0, wrapped
  std::array<Vec2, 3> g = {Vec2::Zero(), Vec2::Zero(), Vec2::Zero()};  // dtheta/dx_p, p = i, j, k
  Mat2 ha = Mat2::Zero(), hb = Mat2::Zero();                           // h(a), h(b)
};

inline Mat2 angle_hessian(const Vec2& a, double a2) {
  const Vec2 Ja(-a.y(), a.x());
  return -(Ja * a.transpose() + a * Ja.transpose()) / (a2 * a2);
}

inline Geometry geometry(const Vec2& xi, const Vec2& xj, const Vec2& xk, double theta0) {
  Geometry G;
  const Vec2 a = xi - xj, b = xk - xj;
  const double a2 = a.squaredNorm(), b2 = b.squaredNorm();
  if (a2 < kMinArm2 || b2 < kMinArm2) return G;
  G.valid = true;
  G.delta = wrap_angle(bend_angle(xi, xj, xk) - theta0);
  G.g[0] = -Vec2(-a.y(), a.x()) / a2;
  G.g[2] = Vec2(-b.y(), b.x()) / b2;
  G.g[1] = -(G.g[0] + G.g[2]);
  G.ha = angle_hessian(a, a2);
  G.hb = angle_hessian(b, b2);
  return G;
}

// Block (p, q) of theta's Hessian.
inline Mat2 hessian_block(const Geometry& G, int p, int q) {
  static constexpr int kA[3][3] = {{-1, 1, 0}, {1, -1, 0}, {0, 0, 0}};  // coefficient of h(a)
  static constexpr int kB[3][3] = {{0, 0, 0}, {0, 1, -1}, {0, -1, 1}};  // coefficient of h(b)
  return double(kA[p][q]) * G.ha + double(kB[p][q]) * G.hb;
}

inline double angular_velocity(const Geometry& G, const std::array<Vec2, 3>& v) {
  return G.g[0].dot(v[0]) + G.g[1].dot(v[1]) + G.g[2].dot(v[2]);
}

inline std::array<Vec2, 3> forces(const std::array<Vec2, 3>& x, const std::array<Vec2, 3>& v, double kb, double kd,
                                  double theta0) {
  const Geometry G = geometry(x[0], x[1], x[2], theta0);
  if (!G.valid) return {Vec2::Zero(), Vec2::Zero(), Vec2::Zero()};
  const double c = -(kb * G.delta + kd * angular_velocity(G, v));
  return {c * G.g[0], c * G.g[1], c * G.g[2]};
}

struct Blocks {
  std::array<Mat2, 9> K, D;  // (p, q) at 3 p + q
};

inline Blocks blocks(const std::array<Vec2, 3>& x, const std::array<Vec2, 3>& v, double kb, double kd, double theta0,
                     JacobianMode mode = JacobianMode::exact) {
  Blocks B;
  const Geometry G = geometry(x[0], x[1], x[2], theta0);
  if (!G.valid) {
    B.K.fill(Mat2::Zero());
    B.D.fill(Mat2::Zero());
    return B;
  }
  const bool exact = mode == JacobianMode::exact;
  const double c = kb * G.delta + kd * angular_velocity(G, v);
  std::array<Vec2, 3> w = {Vec2::Zero(), Vec2::Zero(), Vec2::Zero()};  // w_q = sum_r H_qr v_r = d(dtheta/dt)/dx_q
  if (exact)
    for (int q = 0; q < 3; ++q)
      for (int r = 0; r < 3; ++r) w[q] += hessian_block(G, q, r) * v[r];
  for (int p = 0; p < 3; ++p)
    for (int q = 0; q < 3; ++q) {
      const Mat2 gg = G.g[p] * G.g[q].transpose();
      Mat2 K = -kb * gg;
      if (exact) K -= c * hessian_block(G, p, q) + kd * G.g[p] * w[q].transpose();
      B.K[3 * p + q] = K;
      B.D[3 * p + q] = -kd * gg;
    }
  return B;
}

inline double energy(const Vec2& xi, const Vec2& xj, const Vec2& xk, double kb, double theta0) {
  const Geometry G = geometry(xi, xj, xk, theta0);
  return G.valid ? 0.5 * kb * G.delta * G.delta : 0.0;
}

// Range functions over bends [begin, end).
void element_forces(const Scene& scene, const ForceState& s, Index begin, Index end, Vec2* slot);
void element_blocks(const Scene& scene, const ForceState& s, Index begin, Index end, JacobianMode mode, Mat2* K,
                    Mat2* D);
double range_energy(const Scene& scene, const ForceState& s, Index begin, Index end);
extern const detail::ForceKindOps kind;

}  // namespace psys::bend
