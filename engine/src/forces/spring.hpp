// Damped spring between i and j (stiffness k_s, damping k_d, rest length L):
//   d = x_i - x_j, l = |d|, u = d / l, w = v_i - v_j, P = I - u u^T
//   f_i = -[k_s (l - L) + k_d (w.u)] u,  f_j = -f_i,  U = 1/2 k_s (l - L)^2
//   K_ii = -k_s [u u^T + (1 - L/l) P] - (k_d / l) [(w.u) P + u w^T P]
//   D_ii = -k_d u u^T,  and K_jj = K_ii, K_ij = K_ji = -K_ii (likewise D).
// The same kernel with L = 0 and w = v_p - dy/dt is the drag spring.
#pragma once
#include <algorithm>

#include "forces/table.hpp"

namespace psys::spring {

struct Blocks {
  Mat2 K;  // K_ii
  Mat2 D;  // D_ii
};

// Below this length a spring's direction is undefined; it then exerts no force
// (only reachable when both ends coincide exactly).
inline constexpr double kMinLength = 1e-300;

inline Vec2 force(const Vec2& d, const Vec2& w, double ks, double kd, double L) {
  const double l = d.norm();
  if (l < kMinLength) return Vec2::Zero();
  const Vec2 u = d / l;
  return -(ks * (l - L) + kd * w.dot(u)) * u;
}

// mode solver: (1 - L/l) clamped at 0 and the damping term of K dropped, so that
// -K and -D are positive semi-definite (forces.hpp, JacobianMode).
inline Blocks blocks(const Vec2& d, const Vec2& w, double ks, double kd, double L,
                     JacobianMode mode = JacobianMode::exact) {
  const double l = d.norm();
  if (l < kMinLength) return {-ks * Mat2::Identity(), Mat2::Zero()};
  const Vec2 u = d / l;
  const Mat2 uu = u * u.transpose();
  const Mat2 P = Mat2::Identity() - uu;
  if (mode == JacobianMode::solver) return {-ks * (uu + std::max(0.0, 1.0 - L / l) * P), -kd * uu};
  const Mat2 K = -ks * (uu + (1.0 - L / l) * P) - (kd / l) * (w.dot(u) * P + u * (P * w).transpose());
  return {K, -kd * uu};
}

inline double energy(const Vec2& d, double ks, double L) {
  const double e = d.norm() - L;
  return 0.5 * ks * e * e;
}

// Range functions over springs [begin, end).
void element_forces(const Scene& scene, const ForceState& s, Index begin, Index end, Vec2* slot);
void element_blocks(const Scene& scene, const ForceState& s, Index begin, Index end, JacobianMode mode, Mat2* K,
                    Mat2* D);
double range_energy(const Scene& scene, const ForceState& s, Index begin, Index end);
extern const detail::ForceKindOps kind;

}  // namespace psys::spring
