// Uniform grid for fixed-radius neighbour search (the radius-limited repulsion).
//
// Cells are squares of side radius / 2 (or larger, see kMaxCellsPerParticle) over
// the bounding box of the particles; every pair closer than the radius lies within
// reach() = ceil(radius / cell) cells of each other in x and y. Half-radius cells
// make the block searched around a particle (5 x 5 cells, 6.25 R^2) tighter around
// its disc (3.14 R^2) than 3 x 3 cells of side R (9 R^2): 30% fewer candidates.
//
// build() sorts the particles by cell (a counting sort, in parallel, with no
// allocation once the buffers have grown): sorted position k holds particle
// order()[k], cell c holds sorted positions [cell_start()[c], cell_start()[c+1]),
// cells in row-major order, and within a cell particles keep their index order, so
// the result is unique whatever the thread count.
//
// A neighbour sweep for sorted position k visits the block of cells around its
// cell row by row, each row one contiguous run of sorted positions, in a fixed
// order: sums over it are deterministic.
#pragma once

#include <algorithm>
#include <cstdint>
#include <span>
#include <vector>

#include "psys/execution.hpp"
#include "psys/math.hpp"

namespace psys {

class UniformGrid {
 public:
  // The grid never has more than this many cells per particle (plus a few): a few
  // far-away particles make the cells larger instead of the grid huge.
  static constexpr double kMaxCellsPerParticle = 2.0;
  // Cell side radius / kCellsPerRadius, unless the cap above enlarges it.
  static constexpr int kCellsPerRadius = 2;

  // Sorts positions x into cells of side >= radius / kCellsPerRadius (> 0). Non-finite positions go
  // to cell 0 and have no neighbours (distances to them are NaN).
  void build(const Execution& ex, std::span<const Vec2> x, double radius);

  Index particles() const { return Index(order_.size()); }
  double radius() const { return radius_; }
  double cell_size() const { return cell_size_; }
  Index cells_x() const { return nx_; }
  Index cells_y() const { return ny_; }
  // How many cells either way the block searched around a cell reaches.
  Index reach() const { return reach_; }
  Vec2 origin() const { return lo_; }

  std::span<const Index> order() const { return order_; }            // sorted position -> particle
  std::span<const Index> rank() const { return rank_; }              // particle -> sorted position
  std::span<const Vec2> sorted_x() const { return sorted_x_; }       // positions in sorted order
  std::span<const Index> cell_start() const { return cell_start_; }  // [cells + 1]
  Index cell_of_sorted(Index k) const { return cell_[k]; }

  // The number of (ordered) candidate pairs a full sweep examines: the sum over
  // cells of (particles in the cell) x (particles in its block), self included.
  // Known after build(), before any pair is looked at: the guard against scenes
  // packed so densely that a sweep would take hours.
  std::int64_t candidate_pairs() const { return candidates_; }

  // batch_fn(const Index* m, int count) over every sorted position m with
  // |sorted_x[k] - sorted_x[m]| < radius, k itself included (at distance 0), in
  // batches of at most kBatch, in a fixed order: rows of the block bottom to top, m
  // increasing within a row.
  static constexpr int kBatch = 128;
  template <class BatchFn>
  void for_each_neighbour_batch(Index k, BatchFn&& batch_fn) const {
    sweep(k, false, batch_fn);
  }

  // The half sweep: the same over the neighbours that come after k in the block's
  // order (m > k in k's own row, and the rows above), so that every pair within
  // the radius is visited exactly once, from its first sorted position. A half
  // sweep from a particle in band b (bands: horizontal strips of reach() rows)
  // reaches bands b and b + 1 only: sweeps in every other band can write to both
  // sides of their pairs in parallel without conflicts.
  template <class BatchFn>
  void for_each_upper_neighbour_batch(Index k, BatchFn&& batch_fn) const {
    sweep(k, true, batch_fn);
  }
  Index bands() const { return (ny_ + reach_ - 1) / reach_; }
  // Sorted positions [band_begin(b), band_begin(b + 1)) lie in band b.
  Index band_begin(Index b) const { return cell_start_[std::min(b * reach_, ny_) * nx_]; }

  // fn(m, d, r2) for each neighbour m != k of sorted position k, in the same
  // order, d = sorted_x[k] - sorted_x[m], r2 = |d|^2.
  template <class Fn>
  void for_each_neighbour(Index k, Fn&& fn) const {
    const Vec2 xk = sorted_x_[k];
    for_each_neighbour_batch(k, [&](const Index* m, int count) {
      for (int q = 0; q < count; ++q) {
        if (m[q] == k) continue;
        const Vec2 d = xk - sorted_x_[m[q]];
        fn(m[q], d, d.squaredNorm());
      }
    });
  }

 private:
  // The block of cell c: the cells within reach of it, columns [x0, x1] and rows
  // [y0, y1], clipped to the grid; row is c's own.
  struct Block {
    Index row, x0, x1, y0, y1;
  };
  Block block_of(Index cx, Index cy) const {
    return {cy, std::max<Index>(cx - reach_, 0), std::min<Index>(cx + reach_, nx_ - 1), std::max<Index>(cy - reach_, 0),
            std::min<Index>(cy + reach_, ny_ - 1)};
  }
  // The block of sorted position k's cell, from its row kept by build() (a
  // division per position would cost more than the rest of a build's bookkeeping).
  Block block_of_sorted(Index k) const { return block_of(cell_[k] - row_[k] * nx_, row_[k]); }
  // Candidates are compacted without branching on the distance test (a third to a
  // half pass it, unpredictably); only the index is stored, in a local buffer the
  // compiler can keep the count of in a register, so each candidate costs a load,
  // a few flops and one store.
  template <class BatchFn>
  void sweep(Index k, bool upper, BatchFn& batch_fn) const {
    const Block b = block_of_sorted(k);
    const Index cy = b.row, x0 = b.x0, x1 = b.x1, y0 = upper ? b.row : b.y0, y1 = b.y1;
    const double xk = sorted_x_[k].x(), yk = sorted_x_[k].y();
    const double r2max = radius_ * radius_;
    const Vec2* sx = sorted_x_.data();
    const Index* start = cell_start_.data();
    Index buf[kBatch];
    int count = 0;
    for (Index y = y0; y <= y1; ++y) {
      Index m = upper && y == cy ? k + 1 : start[y * nx_ + x0];
      const Index end = start[y * nx_ + x1 + 1];
      while (m < end) {
        if (count + (end - m) > kBatch && count > 0) {
          batch_fn(static_cast<const Index*>(buf), count);
          count = 0;
        }
        const Index stop = end - m > kBatch ? m + kBatch : end;  // a run longer than a batch goes in pieces
        for (; m < stop; ++m) {
          const double dx = xk - sx[m].x(), dy = yk - sx[m].y();
          buf[count] = m;
          count += int(dx * dx + dy * dy < r2max);
        }
      }
    }
    if (count > 0) batch_fn(static_cast<const Index*>(buf), count);
  }

  double radius_ = 0.0, cell_size_ = 0.0, inv_cell_ = 0.0;
  Vec2 lo_ = Vec2::Zero();
  Index nx_ = 1, ny_ = 1, reach_ = 1;
  std::int64_t candidates_ = 0;
  std::vector<Index> order_, rank_, cell_start_;
  std::vector<Index> cell_, row_;                                  // [sorted positions] the cell of each, its row
  std::vector<Index> particle_cell_, particle_row_, chunk_count_;  // scratch of build()
  std::vector<Vec2> sorted_x_;
};

}  // namespace psys
