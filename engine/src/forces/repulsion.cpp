#include "forces/repulsion.hpp"

#include <algorithm>
#include <limits>
#include <string>

#include <oneapi/tbb/parallel_for.h>

#include "parallel.hpp"

namespace psys::repulsion {

void add_forces_all_pairs(const Scene& scene, const ForceState& s, Index begin, Index end, Vec2* f) {
  const double C = scene.params.repulsion_strength, R = scene.params.repulsion_radius;
  const Index n = scene.particles.size();
  for (Index i = begin; i < end; ++i) {
    Vec2 fi = Vec2::Zero();
    for (Index j = 0; j < n; ++j)
      if (j != i) fi += force(s.x[i] - s.x[j], C, R);
    f[i] += fi;
  }
}

void pair_blocks_all_pairs(const Scene& scene, const ForceState& s, JacobianMode mode,
                           std::vector<std::array<Index, 2>>& ij, std::vector<Mat2>& K) {
  const double C = scene.params.repulsion_strength, R = scene.params.repulsion_radius;
  const Index n = scene.particles.size();
  ij.clear();
  K.clear();
  for (Index i = 0; i < n; ++i)
    for (Index j = i + 1; j < n; ++j) {
      const Vec2 d = s.x[i] - s.x[j];
      if (d.squaredNorm() < R * R) {
        ij.push_back({i, j});
        K.push_back(block(d, C, R, mode));
      }
    }
}

double energy_all_pairs(const Scene& scene, const ForceState& s, Index begin, Index end) {
  const double C = scene.params.repulsion_strength, R = scene.params.repulsion_radius;
  const Index n = scene.particles.size();
  double u = 0.0;
  for (Index i = begin; i < end; ++i)
    for (Index j = i + 1; j < n; ++j) u += energy(s.x[i] - s.x[j], C, R);
  return u;
}

}  // namespace psys::repulsion

namespace psys::repulsion {

namespace {

// scale[q] = force_scale(dx[q]^2 + dy[q]^2) for q < count, without branches so
// that it vectorises: a coincident pair (r2 = 0, no direction) is evaluated at
// r = R, where the scale is exactly 0. Restrict pointers and plain values, so
// nothing the stores could alias is reloaded.
inline void pair_scales(const double* __restrict dx, const double* __restrict dy, double* __restrict scale, int count,
                        double C, double R) {
  const double R2 = R * R;
  for (int q = 0; q < count; ++q) {
    const double r2 = dx[q] * dx[q] + dy[q] * dy[q];
    scale[q] = force_scale(r2 == 0.0 ? R2 : r2, C, R);
  }
}

// band(b) for every band, even bands first, then odd ones, each set in parallel
// (a band writes only itself and the next), also when serial: the order in which
// a particle's force adds up must not depend on the path. `pairs`, the pairs the
// bands sweep, decides whether to split: a pair costs about what a particle of a
// light stage does, and a gas of 10k particles has 200k of them.
template <class Band>
void for_bands_even_then_odd(const Execution& ex, std::int64_t pairs, Index bands, Band&& band) {
  for (Index parity = 0; parity < 2; ++parity) {
    const Index count = (bands - parity + 1) / 2;
    if (pairs < std::int64_t(ex.serial_below))
      for (Index i = 0; i < count; ++i) band(2 * i + parity);
    else
      tbb::parallel_for(Index(0), count, [&](Index i) { band(2 * i + parity); });
  }
}

}  // namespace

void add_forces_grid(const Execution& ex, const Scene& scene, const UniformGrid& grid, std::vector<Vec2>& fs, Vec2* f) {
  const double C = scene.params.repulsion_strength, R = scene.params.repulsion_radius;
  const std::size_t n = std::size_t(grid.particles());
  const auto order = grid.order();
  const Vec2* sx = grid.sorted_x().data();
  fs.assign(n, Vec2::Zero());

  // Every pair once, from its first sorted position, writing both sides; bands
  // run serially inside, every other band in parallel (grid.hpp).
  auto band = [&](Index b) {
    alignas(64) double dx[UniformGrid::kBatch], dy[UniformGrid::kBatch], scale[UniformGrid::kBatch];
    for (Index k = grid.band_begin(b), e = grid.band_begin(b + 1); k < e; ++k) {
      const double xk = sx[k].x(), yk = sx[k].y();
      // Four partial sums (a fixed pattern, so still deterministic) keep the adds
      // from waiting on one another.
      double fx[4] = {0, 0, 0, 0}, fy[4] = {0, 0, 0, 0};
      grid.for_each_upper_neighbour_batch(k, [&](const Index* m, int count) {
        for (int q = 0; q < count; ++q) {
          dx[q] = xk - sx[m[q]].x();
          dy[q] = yk - sx[m[q]].y();
        }
        pair_scales(dx, dy, scale, count, C, R);
        for (int q = 0; q < count; ++q) {
          const double gx = scale[q] * dx[q], gy = scale[q] * dy[q];
          fx[q & 3] += gx;
          fy[q & 3] += gy;
          fs[m[q]] -= Vec2(gx, gy);
        }
      });
      fs[k] += Vec2((fx[0] + fx[1]) + (fx[2] + fx[3]), (fy[0] + fy[1]) + (fy[2] + fy[3]));
    }
  };
  for_bands_even_then_odd(ex, grid.candidate_pairs() / 2, grid.bands(), band);
  detail::for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k) f[order[k]] += fs[k];
  });
}

double energy_grid(const Scene& scene, const UniformGrid& grid, Index begin, Index end) {
  const double C = scene.params.repulsion_strength, R = scene.params.repulsion_radius;
  const Vec2* sx = grid.sorted_x().data();
  double u = 0.0;
  for (Index k = begin; k < end; ++k)
    grid.for_each_upper_neighbour_batch(k, [&](const Index* m, int count) {
      for (int q = 0; q < count; ++q) u += energy(sx[k] - sx[m[q]], C, R);
    });
  return u;
}

void pair_blocks_list(const Execution& ex, const Scene& scene, const ForceState& s, NeighbourList& list,
                      JacobianMode mode, JacobianBlocks& J, detail::PairScratch& w) {
  const double C = scene.params.repulsion_strength, R = scene.params.repulsion_radius;
  const std::size_t n = std::size_t(list.particles()), slots = list.order().size();
  const Index* order = list.order().data();
  // The listed pairs within R at the state, by the oracle's test on the same
  // numbers (d = x_i - x_j or its negation), as lane masks per cluster pair, then
  // visited band by band as the forces (each writes both sides).
  list.lanes_within(ex, R, w.within);
  auto for_bands = [&](auto&& pair) {
    for_bands_even_then_odd(ex, list.lanes(), list.bands(),
                            [&](Index b) { list.for_each_slot_pair(b, w.within.data(), pair); });
  };
  // Every particle's partner count (by slot), then its partners, sorted by index.
  w.cursor.assign(slots, 0);
  Index* cursor = w.cursor.data();
  for_bands([&](Index k, Index m) { ++cursor[k], ++cursor[m]; });
  J.pair_start.resize(n + 1);
  J.pair_start[0] = 0;
  detail::for_ranges(ex, slots, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k)
      if (order[k] >= 0) J.pair_start[std::size_t(order[k]) + 1] = cursor[k];
  });
  // The list's offsets are Index (32 bits): refuse a list that would not fit
  // (the candidate guard allows more at n above ~16M).
  const auto entries = detail::deterministic_sum(ex, n, [&](std::size_t b, std::size_t e) {
    std::int64_t sum = 0;
    for (std::size_t i = b; i < e; ++i) sum += J.pair_start[i + 1];
    return sum;
  });
  if (entries > std::int64_t(std::numeric_limits<Index>::max()))
    throw TooManyPairs("repulsion: the implicit step's pair list would hold " + std::to_string(entries / 2) +
                       " pairs, more than it can index (2^30); lower repulsion_radius or use fewer particles");
  detail::counts_to_starts(ex, J.pair_start);
  w.partner.resize(std::size_t(J.pair_start[n]));
  detail::for_ranges(ex, slots, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k)
      if (order[k] >= 0) cursor[k] = J.pair_start[std::size_t(order[k])];
  });
  for_bands([&](Index k, Index m) {
    w.partner[std::size_t(cursor[k]++)] = order[m];
    w.partner[std::size_t(cursor[m]++)] = order[k];
  });
  w.lower.resize(n);
  w.upper_start.assign(n + 1, 0);
  detail::for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      Index* first = w.partner.data() + J.pair_start[i];
      Index* last = w.partner.data() + J.pair_start[i + 1];
      std::sort(first, last);  // the order the bands wrote them in does not matter
      w.lower[i] = Index(std::lower_bound(first, last, Index(i)) - first);
      w.upper_start[i + 1] = Index(last - first) - w.lower[i];
    }
  });
  detail::counts_to_starts(ex, w.upper_start);

  // Pair p = (i, j > i) is the (p - upper_start[i])-th partner of i above i; the
  // incidence entry of the lower side (j, i < j) finds i in j's sorted partners.
  const std::size_t pairs = std::size_t(w.upper_start[n]);
  J.pair_ij.resize(pairs);
  J.pair_K.resize(pairs);
  J.pair_entry.resize(w.partner.size());
  detail::for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      const Index start_i = J.pair_start[i], count = J.pair_start[i + 1] - start_i;
      for (Index q = 0; q < count; ++q) {
        const Index j = w.partner[start_i + q];
        Index p;
        if (j > Index(i)) {
          p = w.upper_start[i] + (q - w.lower[i]);
          J.pair_ij[p] = {Index(i), j};
          J.pair_K[p] = block(s.x[i] - s.x[j], C, R, mode);
        } else {
          const Index* first = w.partner.data() + J.pair_start[j];
          const Index* last = w.partner.data() + J.pair_start[j + 1];
          const Index pos = Index(std::lower_bound(first, last, Index(i)) - first);
          p = w.upper_start[j] + (pos - w.lower[j]);
        }
        J.pair_entry[start_i + q] = p;
      }
    }
  });
}

void add_forces_list(const Execution& ex, const Scene& scene, NeighbourList& list, Vec2* f) {
  const double C = scene.params.repulsion_strength, R = scene.params.repulsion_radius;
  static const ClusterKernel kernel = cluster_kernel();  // the widest the CPU has
  const ClusterView v = list.view();
  auto band = [&](Index b) { kernel(v, list.band_begin(b), list.band_begin(b + 1), C, R); };
  for_bands_even_then_odd(ex, list.lanes(), list.bands(), band);  // neighbour_list.hpp
  const Index* order = list.order().data();
  detail::for_ranges(ex, list.order().size(), [&](std::size_t b, std::size_t e) {
    for (std::size_t s = b; s < e; ++s)
      if (order[s] >= 0) f[order[s]] += Vec2(v.fx[s], v.fy[s]);
  });
}

const detail::ForceKindOps kind = {
    ForceKind::repulsion,        detail::Shape::pairs, {}, {}, {add_forces_list, pair_blocks_list, energy_grid},
    detail::Dependence::position};

}  // namespace psys::repulsion
