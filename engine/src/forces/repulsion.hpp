// Radius-limited repulsion (the report's "equilibrium force"), strength C, cut-off R.
// For a pair at distance r = |x_i - x_j| < R, n = (x_i - x_j) / r:
//   phi(r) = C (R/r - 1),  f_i = phi(r) n,  f_j = -f_i,
//   K_ii = phi'(r) n n^T + (phi(r)/r)(I - n n^T),  phi'(r) = -C R / r^2,  K_ij = -K_ii,
//   U = C [R ln(R/r) - (R - r)] >= 0.
// The force grows without bound as r -> 0, so r is clamped below at
// kMinFraction * R: closer pairs feel the force (and energy slope) they would at that
// distance, along their true direction. A pair at exactly the same point has no
// direction and exerts nothing.
//
// This file is the all-pairs evaluation, O(n^2): the oracle that any faster pair
// search must reproduce.
#pragma once
#include <cmath>
#include <vector>

#include "psys/forces.hpp"

namespace psys::repulsion {

// 1% of R: the force there is 99 C, stiff but finite.
inline constexpr double kMinFraction = 0.01;

inline Vec2 force(const Vec2& d, double C, double R) {
  const double r2 = d.squaredNorm();
  if (r2 >= R * R || r2 == 0.0) return Vec2::Zero();
  const double r = std::sqrt(r2);
  const double rc = std::max(r, kMinFraction * R);
  return (C * (R / rc - 1.0) / r) * d;
}

// Mode solver keeps only phi'(r) n n^T (forces.hpp).
inline Mat2 block(const Vec2& d, double C, double R, JacobianMode mode = JacobianMode::exact) {
  const double r2 = d.squaredNorm();
  if (r2 >= R * R || r2 == 0.0) return Mat2::Zero();
  const double r = std::sqrt(r2);
  const double rmin = kMinFraction * R;
  const Vec2 n = d / r;
  const Mat2 nn = n * n.transpose();
  const double rc = std::max(r, rmin);
  const double phi = C * (R / rc - 1.0);
  const double dphi = r > rmin ? -C * R / (r * r) : 0.0;
  if (mode == JacobianMode::solver) return dphi * nn;
  return dphi * nn + (phi / r) * (Mat2::Identity() - nn);
}

inline double energy(const Vec2& d, double C, double R) {
  const double r2 = d.squaredNorm();
  if (r2 >= R * R) return 0.0;
  const double r = std::sqrt(r2);
  const double rmin = kMinFraction * R;
  if (r >= rmin) return C * (R * std::log(R / r) - (R - r));
  // Below the clamp the force is constant, so U continues linearly.
  return C * (R * std::log(R / rmin) - (R - rmin)) + C * (R / rmin - 1.0) * (rmin - r);
}

// f[i] += sum over all j != i of the force of pair (i, j), for i in [begin, end).
void add_forces_all_pairs(const Scene& scene, const ForceState& s, Index begin, Index end, Vec2* f);
// All interacting pairs i < j in lexicographic order, with their K_ii blocks.
void pair_blocks_all_pairs(const Scene& scene, const ForceState& s, JacobianMode mode,
                           std::vector<std::array<Index, 2>>& ij, std::vector<Mat2>& K);
// Energy of the pairs (i, j > i) for i in [begin, end).
double energy_all_pairs(const Scene& scene, const ForceState& s, Index begin, Index end);

}  // namespace psys::repulsion
