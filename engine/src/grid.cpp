#include "psys/grid.hpp"

#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/parallel_reduce.h>
#include <oneapi/tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <stdexcept>

#include "psys/scene_io.hpp"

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
                                number_text(radius));
  const std::size_t n = x.size();
  radius_ = radius;

  // Cells of side radius / kCellsPerRadius, enlarged while the bounding box would
  // need more than kMaxCellsPerParticle cells per particle.
  Bounds b = finite_bounds(ex, x);
  if (!(b.lo.x() <= b.hi.x())) b.lo = b.hi = Vec2::Zero();  // no finite position
  const double w = b.hi.x() - b.lo.x(), h = b.hi.y() - b.lo.y();
  const double max_cells = kMaxCellsPerParticle * double(n) + 16.0;
  // A margin of 1e-6: the computed cell coordinate (x - lo) / cell is off by a few
  // ulps of itself (< 1e-8 cells even with 10^7 cells a side), so two particles
  // closer than the radius must be less than kCellsPerRadius cells apart in exact
  // arithmetic by more than that, or rounding could put them one cell too far.
  double cell = radius / kCellsPerRadius * (1.0 + 1e-6);
  auto cells_for = [&](double c) { return (std::floor(w / c) + 1.0) * (std::floor(h / c) + 1.0); };
  if (!(cells_for(cell) <= max_cells)) {
    cell = std::max({cell, std::sqrt(w * h / max_cells), w / max_cells, h / max_cells});
    while (!(cells_for(cell) <= max_cells) && std::isfinite(cell)) cell *= 1.25;
  }
  lo_ = b.lo;
  cell_size_ = cell;
  const bool finite_cell = std::isfinite(cell);
  inv_cell_ = finite_cell ? 1.0 / cell : 0.0;
  nx_ = finite_cell ? Index(std::floor(w / cell)) + 1 : 1;
  ny_ = finite_cell ? Index(std::floor(h / cell)) + 1 : 1;
  // The same margin for enlarged cells: R / cell just below a whole number k must
  // not give reach k.
  reach_ = finite_cell ? std::max<Index>(1, Index(std::ceil(radius * (1.0 + 1e-6) / cell))) : 1;
  const std::size_t cells = std::size_t(nx_) * std::size_t(ny_);

  // A stable counting sort over a few contiguous chunks of particles, one per
  // thread: each chunk counts its particles per cell, the counts become each
  // chunk's first slot in each cell, and each chunk scatters its particles in
  // index order. The result is the unique stable order whatever the chunk count.
  // At most kMaxChunks: their histograms take chunks x cells of memory.
  constexpr int kMaxChunks = 8;
  const std::size_t chunks =
      n < ex.serial_below ? 1 : std::size_t(std::clamp(tbb::this_task_arena::max_concurrency(), 1, kMaxChunks));
  const std::size_t chunk_size = (n + chunks - 1) / chunks;
  particle_cell_.resize(n);
  particle_row_.resize(n);
  chunk_count_.resize(chunks * cells);
  const double cx_max = double(nx_ - 1), cy_max = double(ny_ - 1);
  auto each_chunk = [&](auto&& fn) {
    if (chunks == 1) return fn(std::size_t{0});
    tbb::parallel_for(std::size_t{0}, chunks, [&](std::size_t p) { fn(p); });
  };
  each_chunk([&](std::size_t p) {
    Index* count = chunk_count_.data() + p * cells;
    std::fill(count, count + cells, 0);
    for (std::size_t i = p * chunk_size, e = std::min(n, (p + 1) * chunk_size); i < e; ++i) {
      Index cy = 0, c = 0;  // non-finite positions: cell 0
      if (x[i].allFinite()) {
        const Index cx = Index(std::min(cx_max, (x[i].x() - lo_.x()) * inv_cell_));
        cy = Index(std::min(cy_max, (x[i].y() - lo_.y()) * inv_cell_));
        c = cy * nx_ + cx;
      }
      particle_cell_[i] = c;
      particle_row_[i] = cy;
      ++count[c];
    }
  });
  cell_start_.resize(cells + 1);
  cell_start_[0] = 0;
  detail::for_ranges(ex, cells, [&](std::size_t c0, std::size_t c1) {
    for (std::size_t c = c0; c < c1; ++c) {
      Index total = 0;
      for (std::size_t p = 0; p < chunks; ++p) total += chunk_count_[p * cells + c];
      cell_start_[c + 1] = total;
    }
  });
  detail::counts_to_starts(ex, cell_start_);
  detail::for_ranges(ex, cells, [&](std::size_t c0, std::size_t c1) {
    for (std::size_t c = c0; c < c1; ++c) {
      Index slot = cell_start_[c];
      for (std::size_t p = 0; p < chunks; ++p) {
        const Index count = chunk_count_[p * cells + c];
        chunk_count_[p * cells + c] = slot;
        slot += count;
      }
    }
  });
  order_.resize(n);
  each_chunk([&](std::size_t p) {
    Index* slot = chunk_count_.data() + p * cells;
    for (std::size_t i = p * chunk_size, e = std::min(n, (p + 1) * chunk_size); i < e; ++i)
      order_[slot[particle_cell_[i]]++] = Index(i);
  });

  sorted_x_.resize(n);
  cell_.resize(n);
  row_.resize(n);
  rank_.resize(n);
  detail::for_ranges(ex, n, [&](std::size_t bgn, std::size_t end) {
    for (std::size_t k = bgn; k < end; ++k) {
      const Index i = order_[k];
      sorted_x_[k] = x[i];
      cell_[k] = particle_cell_[i];
      row_[k] = particle_row_[i];
      rank_[i] = Index(k);
    }
  });

  // Row by row, so that a cell's coordinates need no division; an integer sum, so
  // any split gives the same.
  auto rows_candidates = [&](Index y0, Index y1) {
    std::int64_t sum = 0;
    for (Index cy = y0; cy < y1; ++cy)
      for (Index cx = 0; cx < nx_; ++cx) {
        const Index c = cy * nx_ + cx;
        const Index in_cell = cell_start_[c + 1] - cell_start_[c];
        if (in_cell == 0) continue;
        const Block bl = block_of(cx, cy);
        std::int64_t block = 0;
        for (Index y = bl.y0; y <= bl.y1; ++y) block += cell_start_[y * nx_ + bl.x1 + 1] - cell_start_[y * nx_ + bl.x0];
        sum += std::int64_t(in_cell) * block;
      }
    return sum;
  };
  if (cells < ex.serial_below) {
    candidates_ = rows_candidates(0, ny_);
  } else {
    candidates_ = tbb::parallel_reduce(
        tbb::blocked_range<Index>(0, ny_, std::max<Index>(1, Index(ex.grain / std::size_t(nx_)))), std::int64_t{0},
        [&](const tbb::blocked_range<Index>& r, std::int64_t acc) { return acc + rows_candidates(r.begin(), r.end()); },
        std::plus<>());
  }
}

}  // namespace psys
