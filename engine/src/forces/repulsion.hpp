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
// The engine finds pairs with a uniform grid (grid.hpp; the *_grid functions). The
// all-pairs evaluation, O(n^2), stays as the oracle the grid must reproduce.
#pragma once
#include <cmath>
#include <vector>

#include "forces/table.hpp"
#include "psys/grid.hpp"

namespace psys::repulsion {

// 1% of R: the force there is 99 C, stiff but finite.
inline constexpr double kMinFraction = 0.01;

// f = scale * d for a pair at r2 = |d|^2 < R^2, r2 > 0: phi(rc) / r with the
// clamped rc, written with one division.
inline double force_scale(double r2, double C, double R) {
  const double r = std::sqrt(r2);
  const double rc = std::max(r, kMinFraction * R);
  return C * (R - rc) / (rc * r);
}

// The force of a pair with r2 = |d|^2 already known.
inline Vec2 force(const Vec2& d, double r2, double C, double R) {
  if (r2 >= R * R || r2 == 0.0) return Vec2::Zero();
  return force_scale(r2, C, R) * d;
}
inline Vec2 force(const Vec2& d, double C, double R) { return force(d, d.squaredNorm(), C, R); }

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

// f[i] += the repulsion on every particle over a neighbour list made valid for the
// positions (NeighbourList::update): each listed pair once, evaluated where it
// lies now and left out beyond R, summed in the list's fixed order. The engine's
// forces (the table's row).
void add_forces_list(const Execution& ex, const Scene& scene, NeighbourList& list, Vec2* f);

// The same over a grid built at s.x with radius R, with no list (a grid sweep at
// every evaluation: the reference the grid tests and the benchmarks compare with). Forces: f[i] += the repulsion
// on every particle i, each pair evaluated once (a half sweep) and summed in a
// fixed order; fs is scratch (forces in sorted order).
void add_forces_grid(const Execution& ex, const Scene& scene, const UniformGrid& grid, std::vector<Vec2>& fs, Vec2* f);
// Energy of the pairs whose first sorted position is in [begin, end).
double energy_grid(const Scene& scene, const UniformGrid& grid, Index begin, Index end);

// J.pair_ij, pair_K, pair_start and pair_entry from a neighbour list made valid for
// s.x: the listed pairs within R at s.x, the same pairs, in the same order, as
// pair_blocks_all_pairs and Incidence would give. Parallel and deterministic.
void pair_blocks_list(const Execution& ex, const Scene& scene, const ForceState& s, NeighbourList& list,
                      JacobianMode mode, JacobianBlocks& J, detail::PairScratch& scratch);

extern const detail::ForceKindOps kind;

}  // namespace psys::repulsion
