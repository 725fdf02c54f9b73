// The repulsion's neighbour (Verlet) list: every pair closer than R (1 + skin) at
// the positions of its build, listed once, and reused while no particle has moved
// more than skin R / 2 since then. A pair closer than R now was closer than
// R + skin R at the build (each side moved less than skin R / 2), so it is in the
// list: the forces over the list are those over all pairs.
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
// Layout: the grid's sorted order at the build (grid.hpp), CSR over sorted
// positions: pairs [start[k], start[k + 1]) of sorted position k are (k, partner)
// with partner > k, in the grid's half-sweep order, and owner[p] = k. The grid's
// bands carry over: the pairs of band b touch bands b and b + 1 only, so even
// bands write in parallel, then odd ones, as the grid's half sweep does; the sum
// order is fixed by the list alone, for any thread count. sx and sy are the
// current positions in sorted order (structure of arrays), refreshed by update().
//
// skin = 0: no reuse, the list is rebuilt at every evaluation (the pairs within R,
// as the grid sweep finds them). So is a list whose grid at R (1 + skin) has more
// candidates than the TooManyPairs guard allows while the grid at R has not: the
// guard stops the same scenes as before the lists.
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

// Throws TooManyPairs, saying why, when `grid` (built at R, or at R plus a skin)
// has more candidate pairs than max_candidate_pairs(particles) (forces.hpp).
void refuse_too_many_candidates(const UniformGrid& grid, double R);

// The build's sweep over sorted positions [k0, k1) of a grid: their pairs (the
// grid's half sweep) into out, one position after another, each position's count
// into count[k - k0]; returns the total. out needs the positions' candidates and 8
// more. Two versions write the same list: a portable loop, and one in AVX-512
// (nullptr where the CPU lacks it) that the build uses where it can. Exposed for
// the test that they agree.
using SweepKernel = Index (*)(const UniformGrid& grid, std::size_t k0, std::size_t k1, Index* out, Index* count);
SweepKernel sweep_kernel_portable();
SweepKernel sweep_kernel_avx512();

class NeighbourList {
 public:
  // Makes the list valid for positions x, cut-off R and skin (a fraction of R):
  // refreshes sx, sy and checks the displacements; rebuilds (in `grid`, which it
  // leaves built at R (1 + skin)) when any particle moved skin R / 2 or more since
  // the build, or anything else changed. Returns whether it rebuilt. Throws
  // TooManyPairs (forces.hpp) when the grid's candidates or the list's pairs exceed
  // max_candidate_pairs(n).
  // A build is timed as Phase::neighbour_list in `profiler` (may be null), its
  // grid as Phase::grid_build.
  bool update(const Execution& ex, std::span<const Vec2> x, double R, double skin, UniformGrid& grid,
              Profiler* profiler = nullptr);
  // The next update() rebuilds.
  void invalidate() { valid_ = false, pending_.clear(); }
  // The next update() builds the list at `x_build` (the build positions of a list
  // saved with state()), then checks the positions at hand against them.
  void restore(std::span<const Vec2> x_build);

  bool valid() const { return valid_; }
  // The build positions by particle index (empty if no valid list): what a
  // checkpoint carries to rebuild the same list.
  std::vector<Vec2> build_positions() const;

  Index particles() const { return Index(order_.size()); }
  double radius() const { return R_; }  // R of the build
  double skin() const { return skin_; }
  double effective_skin() const { return reach_; }  // 0 when the skin's candidates exceeded the guard
  std::int64_t pairs() const { return std::int64_t(partner_.size()); }
  std::int64_t builds() const { return builds_; }

  std::span<const Index> order() const { return order_; }  // sorted position -> particle
  std::span<const Index> start() const { return start_; }  // [particles + 1]
  std::span<const Index> owner() const { return owner_; }
  std::span<const Index> partner() const { return partner_; }
  const double* sx() const { return sx_.data(); }
  const double* sy() const { return sy_.data(); }
  Index bands() const { return Index(band_start_.size()) - 1; }
  // Sorted positions [band_begin(b), band_begin(b + 1)) lie in band b.
  Index band_begin(Index b) const { return band_start_[std::size_t(b)]; }
  // Scratch of the force sweep: forces in sorted order, zeroed by update().
  Vec2* sorted_forces() { return fs_.data(); }

 private:
  void build(const Execution& ex, std::span<const Vec2> x, double R, double skin, UniformGrid& grid,
             Profiler* profiler);
  // sx, sy = x in sorted order; returns max |x - x_build|^2 (+inf for a non-finite one).
  double refresh(const Execution& ex, std::span<const Vec2> x);

  bool valid_ = false;
  double R_ = 0.0, skin_ = 0.0;
  double reach_ = 0.0;  // the skin the list was built with: skin_, or 0 where the skin's candidates exceed the guard
  std::int64_t builds_ = 0;
  std::vector<Index> order_, start_, owner_, partner_, band_start_;
  std::vector<std::int64_t> block_slot_, block_pairs_;  // build(): per block of positions, its first slot and pair
  std::vector<Index> scratch_;                          // build(): each block's partners, in its candidate slots
  std::vector<double> sx_, sy_, bx_, by_;               // current and build positions, sorted
  std::vector<Vec2> fs_;
  std::vector<Vec2> pending_;  // restore()'s positions
};

}  // namespace psys::repulsion
