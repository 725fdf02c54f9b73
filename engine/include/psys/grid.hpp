// Uniform grid for fixed-radius neighbour search (the radius-limited repulsion).
//
// Cells are squares of side >= the search radius over the bounding box of the
// particles, so every pair closer than the radius lies in the same or adjacent
// cells. build() sorts the particles by cell (a counting sort, in parallel, with no
// allocation once the buffers have grown): sorted position k holds particle
// order()[k], cell c holds sorted positions [cell_start()[c], cell_start()[c+1]),
// cells in row-major order, and within a cell particles keep their index order, so
// the result is unique whatever the thread count.
//
// A neighbour sweep for sorted position k visits the 3 x 3 block of cells around
// its cell as three contiguous runs of sorted positions (one per row), in a fixed
// order: sums over it are deterministic.
#pragma once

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

  // Sorts positions x into cells of side >= radius (> 0). Non-finite positions go
  // to cell 0 and have no neighbours (distances to them are NaN).
  void build(const Execution& ex, std::span<const Vec2> x, double radius);

  Index particles() const { return Index(order_.size()); }
  double radius() const { return radius_; }
  double cell_size() const { return cell_size_; }
  Index cells_x() const { return nx_; }
  Index cells_y() const { return ny_; }
  Vec2 origin() const { return lo_; }

  std::span<const Index> order() const { return order_; }         // sorted position -> particle
  std::span<const Index> rank() const { return rank_; }           // particle -> sorted position
  std::span<const Vec2> sorted_x() const { return sorted_x_; }    // positions in sorted order
  std::span<const Index> cell_start() const { return cell_start_; }  // [cells + 1]
  Index cell_of_sorted(Index k) const { return cell_[k]; }

  // The number of (ordered) candidate pairs a full sweep examines: the sum over
  // cells of (particles in the cell) x (particles in its 3 x 3 block), self
  // included. Known after build(), before any pair is looked at: the guard against
  // scenes packed so densely that a sweep would take hours.
  std::int64_t candidate_pairs() const { return candidates_; }

  // The neighbours of one sweep, handed over in batches: sorted positions m[q] and
  // d = sorted_x[k] - sorted_x[m[q]] (dx, dy) with r2 = |d|^2, for q < count.
  static constexpr int kBatch = 64;
  struct NeighbourBatch {
    int count = 0;
    alignas(64) double dx[kBatch], dy[kBatch], r2[kBatch];
    Index m[kBatch];
  };

  // batch_fn(const NeighbourBatch&) over every sorted position m != k with
  // |sorted_x[k] - sorted_x[m]| < radius, in a fixed order: rows of the 3 x 3 block
  // bottom to top, m increasing within a row. Candidates are compacted without
  // branching on the distance test (a third or so pass it, unpredictably).
  template <class BatchFn>
  void for_each_neighbour_batch(Index k, NeighbourBatch& b, BatchFn&& batch_fn) const {
    const Index c = cell_[k];
    const Index cy = c / nx_, cx = c - cy * nx_;
    const Index x0 = cx > 0 ? cx - 1 : 0, x1 = cx + 1 < nx_ ? cx + 1 : nx_ - 1;
    const Index y0 = cy > 0 ? cy - 1 : 0, y1 = cy + 1 < ny_ ? cy + 1 : ny_ - 1;
    const double xk = sorted_x_[k].x(), yk = sorted_x_[k].y();
    const double r2max = radius_ * radius_;
    int count = 0;
    for (Index y = y0; y <= y1; ++y) {
      const Index begin = cell_start_[y * nx_ + x0], end = cell_start_[y * nx_ + x1 + 1];
      for (Index m = begin; m < end; ++m) {
        const double dx = xk - sorted_x_[m].x(), dy = yk - sorted_x_[m].y();
        const double r2 = dx * dx + dy * dy;
        b.dx[count] = dx;
        b.dy[count] = dy;
        b.r2[count] = r2;
        b.m[count] = m;
        count += int(r2 < r2max) & int(m != k);
        if (count == kBatch) {
          b.count = count;
          batch_fn(static_cast<const NeighbourBatch&>(b));
          count = 0;
        }
      }
    }
    b.count = count;
    if (count > 0) batch_fn(static_cast<const NeighbourBatch&>(b));
  }

  // fn(m, d, r2) for each neighbour of sorted position k, in the same order.
  template <class Fn>
  void for_each_neighbour(Index k, Fn&& fn) const {
    NeighbourBatch b;
    for_each_neighbour_batch(k, b, [&](const NeighbourBatch& nb) {
      for (int q = 0; q < nb.count; ++q) fn(nb.m[q], Vec2(nb.dx[q], nb.dy[q]), nb.r2[q]);
    });
  }

 private:
  double radius_ = 0.0, cell_size_ = 0.0, inv_cell_ = 0.0;
  Vec2 lo_ = Vec2::Zero();
  Index nx_ = 1, ny_ = 1;
  std::int64_t candidates_ = 0;
  std::vector<Index> order_, rank_, cell_start_;
  std::vector<Index> cell_;  // [sorted positions] the cell of each
  std::vector<Index> particle_cell_, fill_;  // scratch of build()
  std::vector<Vec2> sorted_x_;
};

}  // namespace psys
