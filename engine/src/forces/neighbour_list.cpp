#include "forces/neighbour_list.hpp"

#include <algorithm>
#include <bitset>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "forces/repulsion.hpp"
#include "parallel.hpp"
#include "psys/forces.hpp"
#include "psys/profile.hpp"
#include "psys/scene_io.hpp"

namespace psys::repulsion {

namespace {

constexpr Index kC = kClusterSize;
constexpr std::size_t kSC = std::size_t(kClusterSize);

// The list covers pairs closer than R (1 + skin) (1 + kMargin): the margin covers
// the rounding of the distances compared here and in the displacement check (a
// few ulps), so that the argument of the header holds in floating point too.
constexpr double kMargin = 1e-9;

// Rows above a cluster's that the build searches: cells are at least R / 2
// (grid.hpp), so the grid's reach is 1 or 2 (3 if the ratio rounds up).
constexpr Index kMaxReach = 7;

// A vector grown with slack, so that a list that grows by a few clusters between
// rebuilds does not allocate each time (psys_alloc_tests).
template <class T>
void resize_with_slack(std::vector<T>& v, std::size_t n) {
  if (n > v.capacity()) v.reserve(n + n / 4 + 1024);
  v.resize(n);
}

// Particles with a non-finite coordinate sort last in their row and stay out of
// the clusters' x extents (their distances compare false).
inline bool finite(double x, double y) { return std::isfinite(x) && std::isfinite(y); }

// Lane l = 4 a + b of a cluster pair (c, d) pairs slot a of c with slot b of d.
// The lanes with both slots occupied, and on a self pair (d = c) only b > a.
constexpr unsigned kSelfLanes = 0x08CEu;  // (0,1) (0,2) (0,3) (1,2) (1,3) (2,3)
inline unsigned row_lanes(unsigned occupied_c) {
  unsigned rows = 0;
  for (unsigned a = 0; a < kSC; ++a)
    if (occupied_c >> a & 1u) rows |= 0xFu << (4 * a);
  return rows;
}
inline unsigned occupied_lanes(unsigned rows_c, unsigned occupied_d, bool self) {
  return rows_c & (occupied_d * 0x1111u) & (self ? kSelfLanes : 0xFFFFu);
}

// The portable lane test is also compiled for AVX2, chosen at run time (the
// same decisions: the same distances). Not under ThreadSanitizer: the clones'
// ifunc resolvers run during relocation, before TSan's runtime is up, and crash
// the program at load.
#if defined(__SANITIZE_THREAD__)
#define PSYS_PORTABLE_CLONES
#elif defined(__has_feature)
#if __has_feature(thread_sanitizer)
#define PSYS_PORTABLE_CLONES
#endif
#endif
#if !defined(PSYS_PORTABLE_CLONES) && defined(__x86_64__)
#define PSYS_PORTABLE_CLONES __attribute__((target_clones("avx2", "default")))
#endif
#ifndef PSYS_PORTABLE_CLONES
#define PSYS_PORTABLE_CLONES
#endif

// The 16 lanes of clusters at slots s and t (slot a of the first, b of the
// second: bit 4 a + b) closer than sqrt(r2), in positions (x, y).
inline unsigned lanes_closer(const double* x, const double* y, std::size_t s, std::size_t t, double r2) {
  unsigned near = 0;
  for (unsigned l = 0; l < 16; ++l) {
    const double dx = x[s + (l >> 2)] - x[t + (l & 3u)], dy = y[s + (l >> 2)] - y[t + (l & 3u)];
    near |= unsigned(dx * dx + dy * dy < r2) << l;
  }
  return near;
}

// What the build's lane test reads: positions by slot at the build, occupancy.
struct BuildView {
  const double *bx, *by;
  const std::uint8_t* occupied;
};
// Candidate partners [first[r], last[r]) of cluster c, r < rows.
struct Candidates {
  Index first[kMaxReach + 1], last[kMaxReach + 1];
  int rows;
};
// The candidates d of cluster c with a lane (occupied, b > a on d = c) closer than
// sqrt(reach2) at the build, in order: the first `room` of them written to
// out[], with their lanes; returns how many there are. Two versions that decide
// alike (the same distances, computed the same way): a portable loop and one in
// AVX-512 (lane_test() chooses).
using LaneTest = Index (*)(const BuildView& b, Index c, const Candidates& cand, double reach2, Index* out,
                           std::uint16_t* lanes, Index room);

PSYS_PORTABLE_CLONES Index near_lanes_portable(const BuildView& v, Index c, const Candidates& cand, double reach2,
                                               Index* out, std::uint16_t* lanes, Index room) {
  const std::size_t s = kSC * std::size_t(c);
  const unsigned rows = row_lanes(v.occupied[c]);
  Index count = 0;
  for (int r = 0; r < cand.rows; ++r)
    for (Index d = cand.first[r]; d < cand.last[r]; ++d) {
      const std::size_t t = kSC * std::size_t(d);
      const unsigned near = lanes_closer(v.bx, v.by, s, t, reach2) & occupied_lanes(rows, v.occupied[d], d == c);
      if (count < room) out[count] = d, lanes[count] = std::uint16_t(near);
      count += near != 0;
    }
  return count;
}

// within[q] for the cluster pairs of clusters [c0, c1): the listed lanes closer
// than sqrt(r2) at positions (x, y). Two versions that decide alike.
using WithinTest = void (*)(const double* x, const double* y, const Index* start, const Index* partner,
                            const std::uint16_t* lanes, Index c0, Index c1, double r2, std::uint16_t* within);
PSYS_PORTABLE_CLONES void within_portable(const double* x, const double* y, const Index* start, const Index* partner,
                                          const std::uint16_t* lanes, Index c0, Index c1, double r2,
                                          std::uint16_t* within) {
  for (Index c = c0; c < c1; ++c) {
    const std::size_t s = kSC * std::size_t(c);
    for (Index q = start[c]; q < start[c + 1]; ++q) {
      const std::size_t t = kSC * std::size_t(partner[q]);
      within[q] = std::uint16_t(lanes_closer(x, y, s, t, r2) & lanes[q]);
    }
  }
}

// The portable force kernel, and the reference for the AVX-512 one: the same
// operations in the same order (no fused multiply-adds in this build, square
// root and division correctly rounded), so both give the same bits. A lane beyond
// R, at distance 0 or not listed gets exactly 0, its square root and division
// taken at r = R; its force is the same expression as force_scale's.
void clusters_portable(const ClusterView v, Index c0, Index c1, double C, double R) {
  const double R2 = R * R, rmin = kMinFraction * R;
  for (Index c = c0; c < c1; ++c) {
    const std::size_t s = kSC * std::size_t(c);
    const double xi[4] = {v.sx[s], v.sx[s + 1], v.sx[s + 2], v.sx[s + 3]};
    const double yi[4] = {v.sy[s], v.sy[s + 1], v.sy[s + 2], v.sy[s + 3]};
    double ax[16] = {}, ay[16] = {};
    for (Index q = v.start[c]; q < v.start[c + 1]; ++q) {
      const std::size_t t = kSC * std::size_t(v.partner[q]);
      const unsigned lanes = v.lanes[q];
      double gx[16], gy[16];
      for (unsigned l = 0; l < 16; ++l) {
        const unsigned a = l >> 2, b = l & 3u;
        const double dx = xi[a] - v.sx[t + b], dy = yi[a] - v.sy[t + b];
        const double r2 = dx * dx + dy * dy;
        const bool in = (lanes >> l & 1u) && r2 < R2 && r2 > 0.0;
        const double r = std::sqrt(in ? r2 : R2);
        const double rc = std::max(r, rmin);
        const double scale = C * (R - rc) / (rc * r);
        gx[l] = in ? scale * dx : 0.0;
        gy[l] = in ? scale * dy : 0.0;
        ax[l] += gx[l];
        ay[l] += gy[l];
      }
      for (unsigned b = 0; b < 4; ++b) {
        v.fx[t + b] -= (gx[b] + gx[8 + b]) + (gx[4 + b] + gx[12 + b]);
        v.fy[t + b] -= (gy[b] + gy[8 + b]) + (gy[4 + b] + gy[12 + b]);
      }
    }
    for (unsigned a = 0; a < 4; ++a) {
      v.fx[s + a] += (ax[4 * a] + ax[4 * a + 1]) + (ax[4 * a + 2] + ax[4 * a + 3]);
      v.fy[s + a] += (ay[4 * a] + ay[4 * a + 1]) + (ay[4 * a + 2] + ay[4 * a + 3]);
    }
  }
}

#if defined(__x86_64__)
// The force kernel in AVX2 (machines without AVX-512): a cluster pair as four
// vectors, one per slot of the first cluster against the partner's four, the
// lane masks as vectors; the portable loop's operations and order.
__attribute__((target("avx2"))) void clusters_avx2(const ClusterView v, Index c0, Index c1, double C, double R) {
  const __m256d vR2 = _mm256_set1_pd(R * R), vR = _mm256_set1_pd(R), vC = _mm256_set1_pd(C);
  const __m256d vmin = _mm256_set1_pd(kMinFraction * R), zero = _mm256_setzero_pd();
  const __m256i bit = _mm256_setr_epi64x(1, 2, 4, 8);
  for (Index c = c0; c < c1; ++c) {
    const std::size_t s = kSC * std::size_t(c);
    __m256d xi[4], yi[4], ax[4], ay[4];
    for (std::size_t a = 0; a < kSC; ++a)
      xi[a] = _mm256_set1_pd(v.sx[s + a]), yi[a] = _mm256_set1_pd(v.sy[s + a]), ax[a] = ay[a] = zero;
    for (Index q = v.start[c]; q < v.start[c + 1]; ++q) {
      const std::size_t t = kSC * std::size_t(v.partner[q]);
      const unsigned lanes = v.lanes[q];
      const __m256d jx = _mm256_loadu_pd(v.sx + t), jy = _mm256_loadu_pd(v.sy + t);
      __m256d gx[4], gy[4];
      for (std::size_t a = 0; a < kSC; ++a) {
        const __m256i sel = _mm256_and_si256(_mm256_set1_epi64x(static_cast<long long>(lanes >> (4 * a) & 0xFu)), bit);
        const __m256d listed = _mm256_castsi256_pd(_mm256_cmpeq_epi64(sel, bit));
        const __m256d dx = _mm256_sub_pd(xi[a], jx), dy = _mm256_sub_pd(yi[a], jy);
        const __m256d r2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
        const __m256d in = _mm256_and_pd(
            listed, _mm256_and_pd(_mm256_cmp_pd(r2, vR2, _CMP_LT_OQ), _mm256_cmp_pd(r2, zero, _CMP_GT_OQ)));
        const __m256d r = _mm256_sqrt_pd(_mm256_blendv_pd(vR2, r2, in));
        const __m256d rc = _mm256_max_pd(r, vmin);
        const __m256d scale = _mm256_div_pd(_mm256_mul_pd(vC, _mm256_sub_pd(vR, rc)), _mm256_mul_pd(rc, r));
        gx[a] = _mm256_and_pd(in, _mm256_mul_pd(scale, dx));
        gy[a] = _mm256_and_pd(in, _mm256_mul_pd(scale, dy));
        ax[a] = _mm256_add_pd(ax[a], gx[a]), ay[a] = _mm256_add_pd(ay[a], gy[a]);
      }
      const __m256d fjx = _mm256_add_pd(_mm256_add_pd(gx[0], gx[2]), _mm256_add_pd(gx[1], gx[3]));
      const __m256d fjy = _mm256_add_pd(_mm256_add_pd(gy[0], gy[2]), _mm256_add_pd(gy[1], gy[3]));
      _mm256_storeu_pd(v.fx + t, _mm256_sub_pd(_mm256_loadu_pd(v.fx + t), fjx));
      _mm256_storeu_pd(v.fy + t, _mm256_sub_pd(_mm256_loadu_pd(v.fy + t), fjy));
    }
    for (std::size_t a = 0; a < kSC; ++a) {
      // (0 + 1) + (2 + 3) of the slot's four lanes.
      const __m256d px = _mm256_add_pd(ax[a], _mm256_permute_pd(ax[a], 0x5));
      const __m256d py = _mm256_add_pd(ay[a], _mm256_permute_pd(ay[a], 0x5));
      v.fx[s + a] += _mm_cvtsd_f64(_mm_add_sd(_mm256_castpd256_pd128(px), _mm256_extractf128_pd(px, 1)));
      v.fy[s + a] += _mm_cvtsd_f64(_mm_add_sd(_mm256_castpd256_pd128(py), _mm256_extractf128_pd(py, 1)));
    }
  }
}
#endif

#if defined(__x86_64__)
// GCC 12's intrinsics start some results from an undefined vector, which
// -Wmaybe-uninitialized reports as uninitialised.
#pragma GCC diagnostic push
#if !defined(__clang__)  // GCC's own warning (clang has no such group)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#pragma GCC diagnostic ignored "-Wuninitialized"
#define PSYS_AVX512 __attribute__((target("avx512f,avx512vl")))
#define PSYS_AVX512_INLINE PSYS_AVX512 inline __attribute__((always_inline))

// A cluster pair is two vectors of eight lanes: slots 0 and 1 of the first
// cluster against the four of the second, then slots 2 and 3.
struct ClusterLanes {
  __m512d xl, xh, yl, yh;
};
PSYS_AVX512_INLINE ClusterLanes cluster_lanes(const double* x, const double* y) {
  const __m512i first_two = _mm512_setr_epi64(0, 0, 0, 0, 1, 1, 1, 1);
  const __m512i last_two = _mm512_setr_epi64(2, 2, 2, 2, 3, 3, 3, 3);
  const __m512d xi = _mm512_zextpd256_pd512(_mm256_loadu_pd(x)), yi = _mm512_zextpd256_pd512(_mm256_loadu_pd(y));
  return {_mm512_permutexvar_pd(first_two, xi), _mm512_permutexvar_pd(last_two, xi),
          _mm512_permutexvar_pd(first_two, yi), _mm512_permutexvar_pd(last_two, yi)};
}

// The 16 lanes of cluster i (its lanes) against the cluster at (x, y)[0, 4)
// closer than sqrt(r2): bit 4 a + b.
PSYS_AVX512_INLINE unsigned lanes_closer(const ClusterLanes& i, const double* x, const double* y, __m512d r2) {
  const __m512d jx = _mm512_broadcast_f64x4(_mm256_loadu_pd(x)), jy = _mm512_broadcast_f64x4(_mm256_loadu_pd(y));
  const __m512d dxl = _mm512_sub_pd(i.xl, jx), dyl = _mm512_sub_pd(i.yl, jy);
  const __m512d dxh = _mm512_sub_pd(i.xh, jx), dyh = _mm512_sub_pd(i.yh, jy);
  const __mmask8 lo =
      _mm512_cmp_pd_mask(_mm512_add_pd(_mm512_mul_pd(dxl, dxl), _mm512_mul_pd(dyl, dyl)), r2, _CMP_LT_OQ);
  const __mmask8 hi =
      _mm512_cmp_pd_mask(_mm512_add_pd(_mm512_mul_pd(dxh, dxh), _mm512_mul_pd(dyh, dyh)), r2, _CMP_LT_OQ);
  return unsigned(lo) | unsigned(hi) << 8;
}

PSYS_AVX512 Index near_lanes_avx512(const BuildView& v, Index c, const Candidates& cand, double reach2, Index* out,
                                    std::uint16_t* lanes, Index room) {
  const std::size_t s = kSC * std::size_t(c);
  const ClusterLanes i = cluster_lanes(v.bx + s, v.by + s);
  const __m512d r2 = _mm512_set1_pd(reach2);
  const unsigned rows = row_lanes(v.occupied[c]);
  Index count = 0;
  for (int r = 0; r < cand.rows; ++r)
    for (Index d = cand.first[r]; d < cand.last[r]; ++d) {
      const std::size_t t = kSC * std::size_t(d);
      const unsigned near = lanes_closer(i, v.bx + t, v.by + t, r2) & occupied_lanes(rows, v.occupied[d], d == c);
      if (count < room) out[count] = d, lanes[count] = std::uint16_t(near);
      count += near != 0;
    }
  return count;
}

PSYS_AVX512 void within_avx512(const double* x, const double* y, const Index* start, const Index* partner,
                               const std::uint16_t* lanes, Index c0, Index c1, double r2, std::uint16_t* within) {
  const __m512d vr2 = _mm512_set1_pd(r2);
  for (Index c = c0; c < c1; ++c) {
    const std::size_t s = kSC * std::size_t(c);
    const ClusterLanes i = cluster_lanes(x + s, y + s);
    for (Index q = start[c]; q < start[c + 1]; ++q) {
      const std::size_t t = kSC * std::size_t(partner[q]);
      within[q] = std::uint16_t(lanes_closer(i, x + t, y + t, vr2) & lanes[q]);
    }
  }
}

// The force kernel.
struct Constants {
  __m512d R2, R, C, rmin;
};
// Eight lanes of a cluster pair: the forces (gx, gy) of i's slots against j's,
// 0 outside `mask` and beyond R.
PSYS_AVX512_INLINE void eight_lanes(__m512d ix, __m512d iy, __m512d jx, __m512d jy, __mmask8 mask, const Constants& k,
                                    __m512d& gx, __m512d& gy) {
  const __m512d dx = _mm512_sub_pd(ix, jx), dy = _mm512_sub_pd(iy, jy);
  const __m512d r2 = _mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy));
  __mmask8 in = _mm512_mask_cmp_pd_mask(mask, r2, k.R2, _CMP_LT_OQ);
  in = _mm512_mask_cmp_pd_mask(in, r2, _mm512_setzero_pd(), _CMP_GT_OQ);
  const __m512d r = _mm512_sqrt_pd(_mm512_mask_blend_pd(in, k.R2, r2));
  const __m512d rc = _mm512_max_pd(r, k.rmin);
  const __m512d scale = _mm512_div_pd(_mm512_mul_pd(k.C, _mm512_sub_pd(k.R, rc)), _mm512_mul_pd(rc, r));
  gx = _mm512_maskz_mul_pd(in, scale, dx);
  gy = _mm512_maskz_mul_pd(in, scale, dy);
}
// Each group of four lanes summed as (0 + 1) + (2 + 3), into lanes 0 and 4.
PSYS_AVX512_INLINE __m512d sum_fours(__m512d a) {
  const __m512d t = _mm512_add_pd(a, _mm512_permute_pd(a, 0x55));
  return _mm512_add_pd(t, _mm512_shuffle_f64x2(t, t, _MM_SHUFFLE(2, 3, 0, 1)));
}
PSYS_AVX512 void clusters_avx512(const ClusterView v, Index c0, Index c1, double C, double R) {
  const Constants k{_mm512_set1_pd(R * R), _mm512_set1_pd(R), _mm512_set1_pd(C), _mm512_set1_pd(kMinFraction * R)};
  const __m512d zero = _mm512_setzero_pd();
  const __m512i own_lanes = _mm512_setr_epi64(0, 4, 8, 12, 0, 0, 0, 0);
  for (Index c = c0; c < c1; ++c) {
    const std::size_t s = kSC * std::size_t(c);
    const ClusterLanes i = cluster_lanes(v.sx + s, v.sy + s);
    __m512d axl = zero, axh = zero, ayl = zero, ayh = zero;
    for (Index q = v.start[c]; q < v.start[c + 1]; ++q) {
      const std::size_t t = kSC * std::size_t(v.partner[q]);
      const unsigned lanes = v.lanes[q];
      const __m512d jx = _mm512_broadcast_f64x4(_mm256_loadu_pd(v.sx + t));
      const __m512d jy = _mm512_broadcast_f64x4(_mm256_loadu_pd(v.sy + t));
      __m512d gxl, gyl, gxh, gyh;
      eight_lanes(i.xl, i.yl, jx, jy, __mmask8(lanes & 0xFFu), k, gxl, gyl);
      eight_lanes(i.xh, i.yh, jx, jy, __mmask8(lanes >> 8), k, gxh, gyh);
      axl = _mm512_add_pd(axl, gxl), axh = _mm512_add_pd(axh, gxh);
      ayl = _mm512_add_pd(ayl, gyl), ayh = _mm512_add_pd(ayh, gyh);
      // The partner's share: (slot 0 + slot 2) + (slot 1 + slot 3), per slot of it.
      const __m512d sxp = _mm512_add_pd(gxl, gxh), syp = _mm512_add_pd(gyl, gyh);
      const __m256d fjx = _mm256_add_pd(_mm512_castpd512_pd256(sxp), _mm512_extractf64x4_pd(sxp, 1));
      const __m256d fjy = _mm256_add_pd(_mm512_castpd512_pd256(syp), _mm512_extractf64x4_pd(syp, 1));
      _mm256_storeu_pd(v.fx + t, _mm256_sub_pd(_mm256_loadu_pd(v.fx + t), fjx));
      _mm256_storeu_pd(v.fy + t, _mm256_sub_pd(_mm256_loadu_pd(v.fy + t), fjy));
    }
    // The cluster's own, each slot's four lanes as (0 + 1) + (2 + 3).
    const __m256d ownx = _mm512_castpd512_pd256(_mm512_permutex2var_pd(sum_fours(axl), own_lanes, sum_fours(axh)));
    const __m256d owny = _mm512_castpd512_pd256(_mm512_permutex2var_pd(sum_fours(ayl), own_lanes, sum_fours(ayh)));
    _mm256_storeu_pd(v.fx + s, _mm256_add_pd(_mm256_loadu_pd(v.fx + s), ownx));
    _mm256_storeu_pd(v.fy + s, _mm256_add_pd(_mm256_loadu_pd(v.fy + s), owny));
  }
}
#undef PSYS_AVX512_INLINE
#undef PSYS_AVX512
#pragma GCC diagnostic pop
#endif

bool cpu_has_avx512() {
#if defined(__x86_64__)
  __builtin_cpu_init();  // may be called before the constructor that does it
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl");
#else
  return false;
#endif
}

// The lane tests a list uses: AVX-512 where the CPU has it, unless asked for the
// portable ones.
LaneTest lane_test(bool portable) {
#if defined(__x86_64__)
  static const bool avx512 = cpu_has_avx512();
  if (avx512 && !portable) return near_lanes_avx512;
#endif
  (void)portable;
  return near_lanes_portable;
}
WithinTest within_test(bool portable) {
#if defined(__x86_64__)
  static const bool avx512 = cpu_has_avx512();
  if (avx512 && !portable) return within_avx512;
#endif
  (void)portable;
  return within_portable;
}

}  // namespace

ClusterKernel cluster_kernel_portable() { return clusters_portable; }

ClusterKernel cluster_kernel_avx2() {
#if defined(__x86_64__)
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx2")) return clusters_avx2;
#endif
  return nullptr;
}

ClusterKernel cluster_kernel_avx512() {
#if defined(__x86_64__)
  if (cpu_has_avx512()) return clusters_avx512;
#endif
  return nullptr;
}

ClusterKernel cluster_kernel() {
  if (const ClusterKernel k = cluster_kernel_avx512()) return k;
  if (const ClusterKernel k = cluster_kernel_avx2()) return k;
  return cluster_kernel_portable();
}

}  // namespace psys::repulsion

namespace psys {
// The guard's limit; its refusals are below and in NeighbourList::build.
std::int64_t max_candidate_pairs(Index particles) { return 128 * std::int64_t(particles) + (std::int64_t{1} << 24); }
}  // namespace psys

namespace psys::repulsion {

void refuse_too_many_candidates(const UniformGrid& grid, double R) {
  const Index n = grid.particles();
  if (grid.candidate_pairs() <= max_candidate_pairs(n)) return;
  throw TooManyPairs("repulsion: the " + std::to_string(n) + " particles are packed so densely that a pair sweep " +
                     "would examine " + std::to_string(grid.candidate_pairs()) + " candidate pairs (the limit is " +
                     std::to_string(max_candidate_pairs(n)) + "); many particles sit within repulsion_radius " +
                     number_text(R) + " of one another: spread them out or lower repulsion_radius");
}

std::int64_t NeighbourList::pairs() const {
  std::int64_t count = 0;
  for (const std::uint16_t m : lanes_) count += std::bitset<16>(m).count();
  return count;
}

void NeighbourList::lanes_within(const Execution& ex, double radius, std::vector<std::uint16_t>& within) const {
  const WithinTest test = within_test(portable_lane_tests_);
  within.resize(lanes_.size());
  const std::size_t clusters = occupied_.size();
  const Execution by_cluster = detail::for_cost(ex, 16 * (lanes_.size() / std::max<std::size_t>(clusters, 1) + 1));
  detail::for_ranges(by_cluster, clusters, [&](std::size_t c0, std::size_t c1) {
    test(sx_.data(), sy_.data(), start_.data(), partner_.data(), lanes_.data(), Index(c0), Index(c1), radius * radius,
         within.data());
  });
}

std::vector<Vec2> NeighbourList::build_positions() const {
  std::vector<Vec2> x;
  if (!valid_) return x;
  x.resize(std::size_t(particles_));
  for (std::size_t s = 0; s < order_.size(); ++s)
    if (order_[s] >= 0) x[std::size_t(order_[s])] = Vec2(bx_[s], by_[s]);  // the grid's copies
  return x;
}

void NeighbourList::restore(std::span<const Vec2> x_build) {
  valid_ = false;
  pending_.assign(x_build.begin(), x_build.end());
}

double NeighbourList::refresh(const Execution& ex, std::span<const Vec2> x) {
  const Index* order = order_.data();
  double *sx = sx_.data(), *sy = sy_.data(), *fx = fx_.data(), *fy = fy_.data();
  const double *bx = bx_.data(), *by = by_.data();
  constexpr double kInf = std::numeric_limits<double>::infinity();
  // A maximum does not depend on the order of its terms: deterministic.
  return detail::deterministic_max(ex, order_.size(), [&](std::size_t s) {
    fx[s] = fy[s] = 0.0;
    if (order[s] < 0) return 0.0;  // an empty slot: stays at 0, never listed
    const Vec2 p = x[std::size_t(order[s])];
    sx[s] = p.x(), sy[s] = p.y();
    const double dx = p.x() - bx[s], dy = p.y() - by[s];
    const double d2 = dx * dx + dy * dy;
    return d2 <= kInf ? d2 : kInf;  // NaN: rebuild
  });
}

bool NeighbourList::update(const Execution& ex, std::span<const Vec2> x, double R, double skin, UniformGrid& grid,
                           Profiler* profiler) {
  const std::size_t n = x.size();
  bool rebuilt = false;
  if (!pending_.empty()) {  // a restored list: rebuild it where it was built
    if (pending_.size() == n) {
      const PhaseScope timed(profiler, Phase::neighbour_list);
      build(ex, pending_, R, skin, grid, profiler);
      rebuilt = true;
    }
    pending_.clear();
  }
  if (valid_ && std::size_t(particles_) == n && R == R_ && skin == skin_ && reach_ > 0.0) {
    const double limit = 0.5 * reach_ * R;
    if (refresh(ex, x) < limit * limit) return rebuilt;
  }
  {
    const PhaseScope timed(profiler, Phase::neighbour_list);
    build(ex, x, R, skin, grid, profiler);
  }
  refresh(ex, x);
  return true;
}

// A build is four passes, each over the grid's rows:
//   build_grid      the grid at R (1 + skin), or at R if the skin's candidates exceed the guard
//   fill_clusters   each row's particles into slots in x order, in clusters of four
//   find_partners   each cluster's partner clusters with a lane within the grid's radius
//   index_bands     the first cluster of each band of rows
void NeighbourList::build(const Execution& ex, std::span<const Vec2> x, double R, double skin, UniformGrid& grid,
                          Profiler* profiler) {
  valid_ = false;
  build_grid(ex, x, R, skin, grid, profiler);
  const RowCosts costs = row_costs(ex, x.size(), grid.cells_y());
  fill_clusters(ex, costs, grid);
  find_partners(ex, costs, grid);
  index_bands(grid);
  particles_ = Index(x.size());
  R_ = R, skin_ = skin;
  valid_ = true;
  ++builds_;
}

void NeighbourList::build_grid(const Execution& ex, std::span<const Vec2> x, double R, double skin, UniformGrid& grid,
                               Profiler* profiler) {
  const std::size_t n = x.size();
  {
    const PhaseScope timed(profiler, Phase::grid_build);
    grid.build(ex, x, R * (1.0 + skin) * (1.0 + kMargin));
  }
  // A scene the guard lets through at R but not with the skin (the skin adds
  // (1 + skin)^2 candidates) gets a list without one, rebuilt at every
  // evaluation: the guard judges the pairs within R, whatever the skin.
  reach_ = skin;
  if (grid.candidate_pairs() > max_candidate_pairs(Index(n)) && skin > 0.0) {
    const PhaseScope timed(profiler, Phase::grid_build);
    grid.build(ex, x, R * (1.0 + kMargin));
    reach_ = 0.0;
  }
  refuse_too_many_candidates(grid, R);
}

NeighbourList::RowCosts NeighbourList::row_costs(const Execution& ex, std::size_t n, Index rows) {
  // A row costs about its particles' worth of a light stage per item (a copy, a
  // short sort), and 16 of them where a cluster tests ~12 candidates of 16 lanes.
  const std::size_t per_row = n / std::size_t(std::max<Index>(rows, 1)) + 1;
  return {detail::for_cost(ex, 4 * per_row), detail::for_cost(ex, 16 * per_row)};
}

void NeighbourList::fill_clusters(const Execution& ex, const RowCosts& costs, const UniformGrid& grid) {
  // Clusters: each row of cells cut into runs of four, the last padded.
  const Index nx = grid.cells_x(), ny = grid.cells_y();
  const Index* cell_start = grid.cell_start().data();
  auto row_first = [&](Index y) { return cell_start[std::size_t(y) * std::size_t(nx)]; };
  row_cluster_.resize(std::size_t(ny) + 1);
  row_cluster_[0] = 0;
  for (Index y = 0; y < ny; ++y) row_cluster_[std::size_t(y) + 1] = (row_first(y + 1) - row_first(y) + kC - 1) / kC;
  detail::counts_to_starts(ex, row_cluster_);
  const std::size_t clusters = std::size_t(row_cluster_[std::size_t(ny)]), slots = kSC * clusters;
  resize_with_slack(order_, slots);
  for (auto* v : {&sx_, &sy_, &bx_, &by_, &fx_, &fy_}) resize_with_slack(*v, slots);
  resize_with_slack(occupied_, clusters);
  resize_with_slack(box_, 2 * clusters);
  resize_with_slack(start_, clusters + 1);

  // Each row's particles into its slots, sorted by x (stable, so the result is
  // unique), then each cluster's occupied slots and x extent. Rows write only
  // their own slots: the same list for any thread count.
  const auto order = grid.order();
  const auto sorted = grid.sorted_x();
  detail::for_ranges(costs.light, std::size_t(ny), [&](std::size_t y0, std::size_t y1) {
    for (std::size_t y = y0; y < y1; ++y) {
      const Index k0 = row_first(Index(y)), k1 = row_first(Index(y) + 1);
      const std::size_t s0 = kSC * std::size_t(row_cluster_[y]), s1 = kSC * std::size_t(row_cluster_[y + 1]);
      for (Index k = k0; k < k1; ++k) {
        const std::size_t s = s0 + std::size_t(k - k0);
        order_[s] = order[std::size_t(k)], bx_[s] = sorted[std::size_t(k)].x(), by_[s] = sorted[std::size_t(k)].y();
      }
      // One insertion sort over the row: the cells are in x order already (a
      // particle moves only within its cell), except the non-finite ones, which
      // go to the row's end.
      const std::size_t b = s0, e = s0 + std::size_t(k1 - k0);
      for (std::size_t s = b + 1; s < e; ++s) {
        const Index p = order_[s];
        const double px = bx_[s], py = by_[s];
        const bool pf = finite(px, py);
        std::size_t u = s;
        // Before: finite and (the other non-finite or farther left).
        for (; u > b && pf && (!finite(bx_[u - 1], by_[u - 1]) || px < bx_[u - 1]); --u)
          order_[u] = order_[u - 1], bx_[u] = bx_[u - 1], by_[u] = by_[u - 1];
        order_[u] = p, bx_[u] = px, by_[u] = py;
      }
      for (std::size_t s = s0 + std::size_t(k1 - k0); s < s1; ++s) order_[s] = -1, bx_[s] = by_[s] = 0.0;
      double last_x = -std::numeric_limits<double>::infinity();
      for (std::size_t c = s0 / kSC; c < s1 / kSC; ++c) {
        unsigned occupied = 0;
        double x0 = std::numeric_limits<double>::infinity(), x1 = -x0;
        for (std::size_t a = 0; a < kSC; ++a) {
          const std::size_t s = kSC * c + a;
          if (order_[s] < 0) continue;
          occupied |= 1u << a;
          if (!finite(bx_[s], by_[s])) continue;
          x0 = std::min(x0, bx_[s]), x1 = std::max(x1, bx_[s]);
        }
        if (x0 > x1) x0 = x1 = last_x;  // no finite position: an empty extent that keeps the row's x order
        last_x = x1;
        occupied_[c] = std::uint8_t(occupied);
        box_[2 * c] = x0, box_[2 * c + 1] = x1;
      }
    }
  });
}

void NeighbourList::find_partners(const Execution& ex, const RowCosts& costs, const UniformGrid& grid) {
  const Index ny = grid.cells_y();
  const std::size_t clusters = occupied_.size();
  // Cluster pairs: d >= c in c's row and the rows above within reach with a lane
  // closer than the grid's radius at the build. The candidates in a row are a
  // window of clusters whose x extents come within Rl of c's.
  const double Rl = grid.radius(), Rl2 = Rl * Rl;
  const Index reach = grid.reach();
  if (reach > kMaxReach) throw std::logic_error("neighbour list: grid reach " + std::to_string(reach));
  const double* box = box_.data();
  const LaneTest near_lanes = lane_test(portable_lane_tests_);
  const BuildView view{bx_.data(), by_.data(), occupied_.data()};
  // Each cluster's windows, one per row from its own: [first, last) pairs, kept
  // between the two passes below. Both ends only move right as c does (x_min and
  // x_max of c non-decreasing), so each is a pointer advanced, not a search.
  const std::size_t per_cluster = std::size_t(reach) + 1;
  resize_with_slack(windows_, 2 * per_cluster * clusters);
  auto windows_of_row = [&](std::size_t y) {
    const std::size_t last_row = std::min(y + std::size_t(reach), std::size_t(ny) - 1);
    Index first[kMaxReach + 1], last[kMaxReach + 1];
    const Index c0 = row_cluster_[y], ce = row_cluster_[y + 1];
    last[0] = c0 + 1;
    for (std::size_t u = y + 1; u <= last_row; ++u) first[u - y] = last[u - y] = row_cluster_[u];
    std::int64_t count = 0;
    for (Index c = c0; c < ce; ++c) {
      const double X0 = box[2 * c], X1 = box[2 * c + 1];
      Index* w = windows_.data() + 2 * per_cluster * std::size_t(c);
      // c itself (the pairs within it) and the clusters after it in its row.
      Index& e = last[0];
      e = std::max(e, c + 1);
      while (e < ce && box[2 * e] - X1 < Rl) ++e;
      w[0] = c, w[1] = e, count += e - c;
      std::size_t r = 1;
      for (std::size_t u = y + 1; u <= last_row; ++u, ++r) {
        Index &d0 = first[r], &d1 = last[r];
        const Index end = row_cluster_[u + 1];
        while (d0 < end && X0 - box[2 * d0 + 1] >= Rl) ++d0;
        d1 = std::max(d1, d0);
        while (d1 < end && box[2 * d1] - X1 < Rl) ++d1;
        w[2 * r] = d0, w[2 * r + 1] = d1, count += d1 - d0;
      }
      for (; r < per_cluster; ++r) w[2 * r] = w[2 * r + 1] = 0;  // rows past the grid's top
    }
    return count;
  };
  // The windows and their candidates counted per row, then each row's partners
  // tested and written compactly into the row's part of the scratch, then copied
  // into place. A cluster's partners depend on the build positions alone, so the
  // list is the same for any split.
  row_candidates_.resize(std::size_t(ny) + 1);
  row_candidates_[0] = 0;
  detail::for_ranges(costs.search, std::size_t(ny), [&](std::size_t y0, std::size_t y1) {
    for (std::size_t y = y0; y < y1; ++y) row_candidates_[y + 1] = windows_of_row(y);
  });
  detail::counts_to_starts(ex, row_candidates_);
  resize_with_slack(scratch_partner_, std::size_t(row_candidates_[std::size_t(ny)]));
  resize_with_slack(scratch_lanes_, std::size_t(row_candidates_[std::size_t(ny)]));
  start_[0] = 0;
  detail::for_ranges(costs.search, std::size_t(ny), [&](std::size_t y0, std::size_t y1) {
    for (std::size_t y = y0; y < y1; ++y) {
      std::int64_t at = row_candidates_[y];
      const std::int64_t end = row_candidates_[y + 1];
      Candidates cand;
      cand.rows = int(per_cluster);
      for (Index c = row_cluster_[y]; c < row_cluster_[y + 1]; ++c) {
        const Index* w = windows_.data() + 2 * per_cluster * std::size_t(c);
        for (std::size_t r = 0; r < per_cluster; ++r) cand.first[r] = w[2 * r], cand.last[r] = w[2 * r + 1];
        const Index kept =
            near_lanes(view, c, cand, Rl2, scratch_partner_.data() + at, scratch_lanes_.data() + at, Index(end - at));
        start_[std::size_t(c) + 1] = kept;
        at += kept;
      }
    }
  });
  std::int64_t total = 0;
  for (std::size_t c = 0; c < clusters; ++c) total += start_[c + 1];
  if (total > std::int64_t(std::numeric_limits<Index>::max()))
    throw TooManyPairs("repulsion: the neighbour list's " + std::to_string(total) +
                       " cluster pairs are more than it can index (2^31); lower repulsion_radius or use fewer "
                       "particles");
  detail::counts_to_starts(ex, start_);
  resize_with_slack(partner_, std::size_t(start_[clusters]));
  resize_with_slack(lanes_, std::size_t(start_[clusters]));
  detail::for_ranges(costs.light, std::size_t(ny), [&](std::size_t y0, std::size_t y1) {
    for (std::size_t y = y0; y < y1; ++y) {
      const std::size_t from = std::size_t(row_candidates_[y]), to = std::size_t(start_[std::size_t(row_cluster_[y])]);
      const std::size_t count = std::size_t(start_[std::size_t(row_cluster_[y + 1])]) - to;
      std::copy_n(scratch_partner_.data() + from, count, partner_.data() + to);
      std::copy_n(scratch_lanes_.data() + from, count, lanes_.data() + to);
    }
  });
}

void NeighbourList::index_bands(const UniformGrid& grid) {
  const Index bands = grid.bands(), reach = grid.reach(), ny = grid.cells_y();
  band_cluster_.resize(std::size_t(bands) + 1);
  for (Index b = 0; b <= bands; ++b) band_cluster_[std::size_t(b)] = row_cluster_[std::size_t(std::min(b * reach, ny))];
}

}  // namespace psys::repulsion
