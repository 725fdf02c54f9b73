#include "psys/grid.hpp"

#include <oneapi/tbb/parallel_reduce.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "parallel.hpp"

namespace psys {

namespace {

struct Bounds {
  Vec2 lo{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()};
  Vec2 hi{-std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()};
  void add(const Vec2& p) {
    if (!p.allFinite()) return;
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  void add(const Bounds& b) {
    lo = lo.cwiseMin(b.lo);
    hi = hi.cwiseMax(b.hi);
  }
};

// Min and max are exact in any order, so a plain parallel reduction is deterministic.
Bounds finite_bounds(const Execution& ex, std::span<const Vec2> x) {
  auto range = [&](std::size_t b, std::size_t e, Bounds acc) {
    for (std::size_t i = b; i < e; ++i) acc.add(x[i]);
    return acc;
  };
  if (x.size() < ex.serial_below) return range(0, x.size(), Bounds{});
  return tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, x.size(), ex.grain), Bounds{},
      [&](const tbb::blocked_range<std::size_t>& r, Bounds acc) { return range(r.begin(), r.end(), acc); },
      [](Bounds a, const Bounds& b) {
        a.add(b);
        return a;
      });
}

}  // namespace

void UniformGrid::build(const Execution& ex, std::span<const Vec2> x, double radius) {
  if (!(radius > 0.0) || !std::isfinite(radius))
    throw std::invalid_argument("UniformGrid: the search radius must be positive and finite, got " +
                                std::to_string(radius));
  const std::size_t n = x.size();
  radius_ = radius;

  // Cells of side `radius`, enlarged while the bounding box would need more than
  // kMaxCellsPerParticle cells per particle.
  Bounds b = finite_bounds(ex, x);
  if (!(b.lo.x() <= b.hi.x())) b.lo = b.hi = Vec2::Zero();  // no finite position
  const double w = b.hi.x() - b.lo.x(), h = b.hi.y() - b.lo.y();
  const double max_cells = kMaxCellsPerParticle * double(n) + 16.0;
  double cell = radius;
  auto cells_for = [&](double c) { return (std::floor(w / c) + 1.0) * (std::floor(h / c) + 1.0); };
  if (!(cells_for(cell) <= max_cells)) {
    cell = std::max({cell, std::sqrt(w * h / max_cells), w / max_cells, h / max_cells});
    while (!(cells_for(cell) <= max_cells) && std::isfinite(cell)) cell *= 1.25;
  }
  lo_ = b.lo;
  cell_size_ = cell;
  inv_cell_ = std::isfinite(cell) ? 1.0 / cell : 0.0;
  nx_ = std::isfinite(cell) ? Index(std::floor(w / cell)) + 1 : 1;
  ny_ = std::isfinite(cell) ? Index(std::floor(h / cell)) + 1 : 1;
  const std::size_t cells = std::size_t(nx_) * std::size_t(ny_);

  // Cell of every particle, and the count of every cell (atomic increments: the
  // counts do not depend on their order).
  particle_cell_.resize(n);
  cell_start_.assign(cells + 1, 0);
  const double cx_max = double(nx_ - 1), cy_max = double(ny_ - 1);
  detail::for_ranges(ex, n, [&](std::size_t bgn, std::size_t end) {
    for (std::size_t i = bgn; i < end; ++i) {
      Index c = 0;
      if (x[i].allFinite()) {
        const Index cx = Index(std::min(cx_max, (x[i].x() - lo_.x()) * inv_cell_));
        const Index cy = Index(std::min(cy_max, (x[i].y() - lo_.y()) * inv_cell_));
        c = cy * nx_ + cx;
      }
      particle_cell_[i] = c;
      std::atomic_ref<Index>(cell_start_[c + 1]).fetch_add(1, std::memory_order_relaxed);
    }
  });
  detail::counts_to_starts(ex, cell_start_);

  // Scatter into the cells, then sort each cell by particle index: the order inside
  // a cell is then unique, however the scatter interleaved.
  fill_.assign(cell_start_.begin(), cell_start_.end() - 1);
  order_.resize(n);
  detail::for_ranges(ex, n, [&](std::size_t bgn, std::size_t end) {
    for (std::size_t i = bgn; i < end; ++i) {
      const Index slot = std::atomic_ref<Index>(fill_[particle_cell_[i]]).fetch_add(1, std::memory_order_relaxed);
      order_[slot] = Index(i);
    }
  });
  if (n >= ex.serial_below)  // a serial scatter is already in index order
    detail::for_ranges(ex, cells, [&](std::size_t c0, std::size_t c1) {
      for (std::size_t c = c0; c < c1; ++c) {
        Index* first = order_.data() + cell_start_[c];
        Index* last = order_.data() + cell_start_[c + 1];
        for (Index* p = first + 1; p < last; ++p)  // insertion sort: cells hold a handful
          for (Index* q = p; q > first && q[-1] > q[0]; --q) std::swap(q[-1], q[0]);
      }
    });

  sorted_x_.resize(n);
  cell_.resize(n);
  rank_.resize(n);
  detail::for_ranges(ex, n, [&](std::size_t bgn, std::size_t end) {
    for (std::size_t k = bgn; k < end; ++k) {
      const Index i = order_[k];
      sorted_x_[k] = x[i];
      cell_[k] = particle_cell_[i];
      rank_[i] = Index(k);
    }
  });

  candidates_ = detail::deterministic_sum(ex, cells, [&](std::size_t c0, std::size_t c1) {
    std::int64_t sum = 0;
    for (std::size_t c = c0; c < c1; ++c) {
      const Index in_cell = cell_start_[c + 1] - cell_start_[c];
      if (in_cell == 0) continue;
      const Index cy = Index(c) / nx_, cx = Index(c) - cy * nx_;
      const Index x0 = std::max<Index>(cx - 1, 0), x1 = std::min<Index>(cx + 1, nx_ - 1);
      std::int64_t block = 0;
      for (Index y = std::max<Index>(cy - 1, 0); y <= std::min<Index>(cy + 1, ny_ - 1); ++y)
        block += cell_start_[y * nx_ + x1 + 1] - cell_start_[y * nx_ + x0];
      sum += std::int64_t(in_cell) * block;
    }
    return sum;
  });
}

}  // namespace psys
