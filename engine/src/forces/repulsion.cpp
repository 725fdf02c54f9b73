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
  const double R2 = R * R;
  const std::size_t n = std::size_t(list.particles());
  const Index* order = list.order().data();
  const Index* start = list.start().data();
  const Index* partner = list.partner().data();
  const double *sx = list.sx(), *sy = list.sy();
  // The oracle's test, on the same numbers: d = x_i - x_j or its negation.
  auto within = [&](Index k, Index m) {
    const double dx = sx[k] - sx[m], dy = sy[k] - sy[m];
    return dx * dx + dy * dy < R2;
  };
  // The listed pairs within R, band by band as the forces (each writes both sides).
  auto for_bands = [&](auto&& band) { for_bands_even_then_odd(ex, list.pairs(), list.bands(), band); };
  // Every particle's partner count (by sorted position), then its partners, sorted by index.
  w.cursor.assign(n, 0);
  Index* cursor = w.cursor.data();
  for_bands([&](Index b) {
    for (Index k = list.band_begin(b), e = list.band_begin(b + 1); k < e; ++k)
      for (Index q = start[k]; q < start[k + 1]; ++q)
        if (within(k, partner[q])) ++cursor[k], ++cursor[partner[q]];
  });
  J.pair_start.resize(n + 1);
  J.pair_start[0] = 0;
  detail::for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k) J.pair_start[std::size_t(order[k]) + 1] = cursor[k];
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
  detail::for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k) cursor[k] = J.pair_start[std::size_t(order[k])];
  });
  for_bands([&](Index b) {
    for (Index k = list.band_begin(b), e = list.band_begin(b + 1); k < e; ++k)
      for (Index q = start[k]; q < start[k + 1]; ++q) {
        const Index m = partner[q];
        if (!within(k, m)) continue;
        w.partner[std::size_t(cursor[k]++)] = order[m];
        w.partner[std::size_t(cursor[m]++)] = order[k];
      }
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

namespace {

// The pair loop at the compute limit: (g[2q], g[2q + 1]) = the force of list pairs
// (owner[q], partner[q]), q < count, from the sorted positions sx, sy. No branch:
// a pair beyond R (the skin's) or at distance 0 gets exactly 0, its square root
// and division taken at r = R so that nothing is infinite. Compiled for AVX-512 and
// AVX2 besides the portable build, chosen at run time: with the fused
// multiply-adds off (-ffp-contract=off) and square root and division correctly
// rounded, every clone computes the same bits as the scalar loop, and as
// force_scale (kept in step with it: the same operations in the same order).
// Not under ThreadSanitizer: the clones' ifunc resolvers run during relocation,
// before TSan's runtime is up, and crash the program at load.
#if defined(__SANITIZE_THREAD__)
#define PSYS_PAIR_LOOP_CLONES
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define PSYS_PAIR_LOOP_CLONES
#endif
#endif
#ifndef PSYS_PAIR_LOOP_CLONES
#define PSYS_PAIR_LOOP_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#endif
PSYS_PAIR_LOOP_CLONES void list_forces(const Index* __restrict owner, const Index* __restrict partner,
                                       const double* __restrict sx, const double* __restrict sy, double* __restrict g,
                                       int count, double C, double R) {
  const double R2 = R * R, rmin = kMinFraction * R;
  for (int q = 0; q < count; ++q) {
    const Index k = owner[q], m = partner[q];
    const double dx = sx[k] - sx[m], dy = sy[k] - sy[m];
    const double r2 = dx * dx + dy * dy;
    const bool in = r2 < R2 && r2 > 0.0;
    const double r = std::sqrt(in ? r2 : R2);
    const double rc = std::max(r, rmin);
    const double scale = in ? C * (R - rc) / (rc * r) : 0.0;
    g[2 * q] = scale * dx;  // interleaved: the scatter adds each as one 16-byte vector
    g[2 * q + 1] = scale * dy;
  }
}

}  // namespace

void add_forces_list(const Execution& ex, const Scene& scene, NeighbourList& list, Vec2* f) {
  const double C = scene.params.repulsion_strength, R = scene.params.repulsion_radius;
  const std::size_t n = std::size_t(list.particles());
  const Index* start = list.start().data();
  const Index* owner = list.owner().data();
  const Index* partner = list.partner().data();
  const double *sx = list.sx(), *sy = list.sy();
  Vec2* fs = list.sorted_forces();
  // A band's pairs in chunks: the forces of a chunk's pairs (vectorised), then
  // each added to both sides in list order. The chunks are fixed by the list, so
  // the sum order is too.
  constexpr Index kChunk = 512;
  // By value: a store to fs[] could alias a captured reference, so each would be
  // reloaded per pair.
  auto band = [&list, start, owner, partner, sx, sy, fs, C, R](Index b) {
    alignas(64) double g[2 * kChunk];
    const Index k1 = list.band_begin(b + 1), pend = start[k1];
    Index k = list.band_begin(b);
    for (Index p = start[k]; p < pend;) {
      const Index p1 = std::min(pend, p + kChunk);
      list_forces(owner + p, partner + p, sx, sy, g, int(p1 - p), C, R);
      const Vec2* gv = reinterpret_cast<const Vec2*>(g);  // gv[q - p]: pair q's force
      // Particles k with pairs in [p, p1); the last may go on in the next chunk.
      for (; k < k1; ++k) {
        const Index qb = std::max(start[k], p), qe = std::min(start[k + 1], p1);
        Vec2 a0 = Vec2::Zero(), a1 = Vec2::Zero();  // two partial sums: the adds need not wait on each other
        const Vec2* gq = gv + (qb - p);
        const Index* mq = partner + qb;
        const Index count = qe - qb;
        Index q = 0;
        for (; q + 1 < count; q += 2) {
          a0 += gq[q];
          a1 += gq[q + 1];
          fs[mq[q]] -= gq[q];
          fs[mq[q + 1]] -= gq[q + 1];
        }
        if (q < count) {
          a0 += gq[q];
          fs[mq[q]] -= gq[q];
        }
        fs[k] += a0 + a1;
        if (start[k + 1] > p1) break;
      }
      p = p1;
    }
  };
  for_bands_even_then_odd(ex, list.pairs(), list.bands(), band);  // neighbour_list.hpp
  const Index* order = list.order().data();
  detail::for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k) f[order[k]] += fs[k];
  });
}

const detail::ForceKindOps kind = {
    ForceKind::repulsion,        detail::Shape::pairs, {}, {}, {add_forces_list, pair_blocks_list, energy_grid},
    detail::Dependence::position};

}  // namespace psys::repulsion
