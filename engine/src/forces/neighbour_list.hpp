// The repulsion's neighbour (Verlet) list: every pair closer than R (1 + skin) at
// the positions of its build is covered, and the list is reused while no particle
// has moved more than skin R / 2 since then. A pair closer than R now was closer
// than R + skin R at the build (each side moved less than skin R / 2), so it is
// covered: the forces over the list are those over all pairs.
//
// Validity is checked at every evaluation against the positions at hand, whatever
// wrote them (an integrator's trial state, the viewer, Python's sim.x): the check
// compares positions per index, so any write, even a permutation, that keeps every
// particle within skin R / 2 of the build position of its index keeps the list
// valid, and any other is caught. What the check cannot see, and what must call
// invalidate(): nothing for correctness; Simulation invalidates after a reorder (to
// rebuild in the new order, for locality) and a topology change, and a restore
// from a checkpoint rebuilds from the checkpoint's build positions (so that a
// resumed run sums in the same order as the uninterrupted one). A change of R or
// of the skin, or of the particle count, is seen by update() itself.
//
// Layout: clusters of kClusterSize particles (GROMACS's "nbnxm" scheme, in 2D).
// The grid's rows (horizontal strips one cell high), each sorted by x, are cut
// into runs of four: cluster c holds slots [4c, 4c + 4), the last cluster of a row
// padded with empty slots (order() -1, never listed). The list holds cluster
// pairs, not particle pairs: cluster c's partners [start[c], start[c + 1]) are the
// clusters d >= c, from c's row (c itself first) and the rows above within the
// grid's reach, with at least one pair of their particles closer than
// R (1 + skin) at the build; lanes[q], 16 bits, says which: bit 4 a + b for slot
// a of c and slot b of d (b > a when d = c). Every particle pair closer than
// R (1 + skin) at the build is one lane of one listed cluster pair. The force
// loop computes all 16 lanes of a cluster pair at once, the partner's four
// positions one contiguous load, and keeps forces in registers: no per-pair
// index, gather or scatter, at the price of computing about 4.3 lanes for each
// pair within R on a gas (the others, masked, give exactly 0).
//
// The grid's bands carry over: the cluster pairs of band b touch bands b and b + 1
// only, so even bands write in parallel, then odd ones; the sum order is fixed by
// the list alone, for any thread count. sx and sy are the current positions by
// slot (structure of arrays), refreshed by update().
//
// skin = 0: no reuse, the list is rebuilt at every evaluation (the pairs within R).
// So is a list whose grid at R (1 + skin) has more candidates than the TooManyPairs
// guard allows while the grid at R has not: the guard judges the pairs within R,
// whatever the skin.
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "psys/execution.hpp"
#include "psys/grid.hpp"
#include "psys/math.hpp"

namespace psys {
class Profiler;
}

namespace psys::repulsion {

inline constexpr int kClusterSize = 4;

// Throws TooManyPairs, saying why, when `grid` (built at R, or at R plus a skin)
// has more candidate pairs than max_candidate_pairs(particles) (forces.hpp).
void refuse_too_many_candidates(const UniformGrid& grid, double R);

// What the force loop reads and writes (by slot), for the kernels below.
struct ClusterView {
  const double *sx, *sy;         // positions by slot
  double *fx, *fy;               // forces by slot, accumulated into
  const Index *start, *partner;  // cluster pairs, CSR by cluster
  const std::uint16_t* lanes;    // per cluster pair, the listed lanes
};
// The forces of the cluster pairs of clusters [c0, c1), in list order (the view by
// value: its pointers stay in registers across the stores): the
// partner's share subtracted in the loop, the cluster's own added at its end.
// Three versions compute the same bits: a portable loop, and one in AVX2 and one
// in AVX-512 intrinsics (nullptr where the CPU lacks it). Exposed for the test
// that they agree; cluster_kernel() is the widest the CPU has, the engine's.
using ClusterKernel = void (*)(ClusterView v, Index c0, Index c1, double C, double R);
ClusterKernel cluster_kernel_portable();
ClusterKernel cluster_kernel_avx2();
ClusterKernel cluster_kernel_avx512();
ClusterKernel cluster_kernel();

class NeighbourList {
 public:
  // Makes the list valid for positions x, cut-off R and skin (a fraction of R):
  // refreshes sx, sy and checks the displacements; rebuilds (in `grid`, which it
  // leaves built at R (1 + skin)) when any particle moved skin R / 2 or more since
  // the build, or anything else changed. Returns whether it rebuilt. Throws
  // TooManyPairs (forces.hpp) when the grid's candidates exceed
  // max_candidate_pairs(n).
  // A build is timed as Phase::neighbour_list in `profiler` (may be null), its
  // grid as Phase::grid_build.
  bool update(const Execution& ex, std::span<const Vec2> x, double R, double skin, UniformGrid& grid,
              Profiler* profiler = nullptr);
  // The next update() rebuilds.
  void invalidate() { valid_ = false, pending_.clear(); }
  // For the test that the portable lane tests (the build's and lanes_within's,
  // which CPUs without AVX-512 run) decide as the AVX-512 ones: use them here.
  void use_portable_lane_tests() { portable_lane_tests_ = true; }
  // The next update() builds the list at `x_build` (the build positions of a list
  // saved with state()), then checks the positions at hand against them.
  void restore(std::span<const Vec2> x_build);

  bool valid() const { return valid_; }
  // The build positions by particle index (empty if no valid list): what a
  // checkpoint carries to rebuild the same list.
  std::vector<Vec2> build_positions() const;

  Index particles() const { return particles_; }
  double radius() const { return R_; }  // R of the build
  double skin() const { return skin_; }
  double effective_skin() const { return reach_; }  // 0 when the skin's candidates exceeded the guard
  Index clusters() const { return Index(occupied_.size()); }
  std::int64_t cluster_pairs() const { return std::int64_t(partner_.size()); }
  // Lanes the force loop computes: kClusterSize^2 per cluster pair.
  std::int64_t lanes() const { return cluster_pairs() * kClusterSize * kClusterSize; }
  // Particle pairs listed (closer than R (1 + skin) at the build), counted on demand.
  std::int64_t pairs() const;
  std::int64_t builds() const { return builds_; }

  std::span<const Index> order() const { return order_; }  // slot -> particle, -1 for an empty slot
  Index bands() const { return Index(band_cluster_.size()) - 1; }
  // Clusters [band_begin(b), band_begin(b + 1)) lie in band b.
  Index band_begin(Index b) const { return band_cluster_[std::size_t(b)]; }
  // The force loop's view; its forces are zeroed by update().
  ClusterView view() {
    return {sx_.data(), sy_.data(), fx_.data(), fy_.data(), start_.data(), partner_.data(), lanes_.data()};
  }
  // within[q] = the listed lanes of cluster pair q closer than `radius` at the
  // current positions (sx, sy; the test d.x^2 + d.y^2 < radius^2 on d = x_a - x_b).
  void lanes_within(const Execution& ex, double radius, std::vector<std::uint16_t>& within) const;
  // fn(a, b) for the slots of every listed particle pair of the clusters of band
  // b, in list order; with `lanes`, only the lanes it sets (per cluster pair).
  template <class Fn>
  void for_each_slot_pair(Index b, Fn&& fn) const {
    for_each_slot_pair(b, lanes_.data(), fn);
  }
  template <class Fn>
  void for_each_slot_pair(Index b, const std::uint16_t* lanes, Fn&& fn) const {
    for (Index c = band_begin(b), e = band_begin(b + 1); c < e; ++c)
      for (Index q = start_[std::size_t(c)]; q < start_[std::size_t(c) + 1]; ++q) {
        const Index d = partner_[std::size_t(q)];
        for (unsigned m = lanes[std::size_t(q)]; m != 0; m &= m - 1) {
          const int l = __builtin_ctz(m);
          fn(kClusterSize * c + l / kClusterSize, kClusterSize * d + l % kClusterSize);
        }
      }
  }

 private:
  void build(const Execution& ex, std::span<const Vec2> x, double R, double skin, UniformGrid& grid,
             Profiler* profiler);
  // build()'s passes, in its order.
  struct RowCosts {
    Execution light, search;  // a row's cost per item: copies and sorts; the cluster pair tests
  };
  static RowCosts row_costs(const Execution& ex, std::size_t n, Index rows);
  void build_grid(const Execution& ex, std::span<const Vec2> x, double R, double skin, UniformGrid& grid,
                  Profiler* profiler);
  void fill_clusters(const Execution& ex, const RowCosts& costs, const UniformGrid& grid);
  void find_partners(const Execution& ex, const RowCosts& costs, const UniformGrid& grid);
  void index_bands(const UniformGrid& grid);
  // sx, sy = x by slot, forces zeroed; returns max |x - x_build|^2 (+inf for a non-finite one).
  double refresh(const Execution& ex, std::span<const Vec2> x);

  bool valid_ = false, portable_lane_tests_ = false;
  double R_ = 0.0, skin_ = 0.0;
  double reach_ = 0.0;  // the skin the list was built with: skin_, or 0 where the skin's candidates exceed the guard
  Index particles_ = 0;
  std::int64_t builds_ = 0;
  std::vector<Index> order_, start_, partner_, row_cluster_, band_cluster_;
  std::vector<std::uint16_t> lanes_;
  std::vector<std::int64_t> row_candidates_;  // build(): per row, where its candidates start in the scratch
  std::vector<Index> windows_;                // build(): per cluster and row, its candidates [first, last)
  std::vector<Index> scratch_partner_;        // build(): each row's partners, in its candidates' room
  std::vector<std::uint16_t> scratch_lanes_;
  std::vector<std::uint8_t> occupied_;  // build(): per cluster, bit a set where slot 4c + a holds a particle
  std::vector<double> box_;             // build(): per cluster, x_min and x_max of its finite positions
  std::vector<double> sx_, sy_, bx_, by_, fx_, fy_;  // by slot: current and build positions, forces
  std::vector<Vec2> pending_;                        // restore()'s positions
};

}  // namespace psys::repulsion
