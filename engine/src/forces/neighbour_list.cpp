#include "forces/neighbour_list.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "parallel.hpp"
#include "psys/forces.hpp"
#include "psys/profile.hpp"
#include "psys/scene_io.hpp"

namespace psys::repulsion {

namespace {

// The list holds pairs closer than R (1 + skin) (1 + kMargin): the margin covers the
// rounding of the distances compared here and in the displacement check (a few
// ulps), so that the argument of the header holds in floating point too.
constexpr double kMargin = 1e-9;

// Sorted positions per block of the build's sweep: large enough that a block's
// bookkeeping is small against its sweep (about 25 candidates each), small enough
// that 100k particles give two threads many blocks to share.
constexpr std::size_t kBlock = 512;
// A position's owner entries are written as one run of this many (a few vector
// stores, no loop on its count) when its pairs fit.
constexpr Index kOwnerRun = 16;

// A vector grown with slack, so that a list that grows by a few pairs between
// rebuilds does not allocate each time (psys_alloc_tests).
template <class T>
void resize_with_slack(std::vector<T>& v, std::size_t n) {
  if (n > v.capacity()) v.reserve(n + n / 4 + 1024);
  v.resize(n);
}

// Each group of eight candidates of the AVX-512 sweep stores eight indices, however
// many pass: room past a block's last pair.
constexpr std::int64_t kSweepPad = 8;

// The pairs of sorted positions [k0, k1) into out, each position's count into
// count[k - k0]; returns the total. The portable loop (UniformGrid::upper_neighbours)
// and an AVX-512 one that tests eight candidates at once and compresses the
// indices of those within the radius; both write the same list.
Index sweep_portable(const UniformGrid& grid, std::size_t k0, std::size_t k1, Index* out, Index* count) {
  Index total = 0;
  for (std::size_t k = k0; k < k1; ++k) {
    const Index c = grid.upper_neighbours(Index(k), out + total);
    total += c;
    count[k - k0] = c;
  }
  return total;
}

#if defined(__x86_64__)
__attribute__((target("avx512f,avx512vl,bmi2"))) Index sweep_avx512(const UniformGrid& grid, std::size_t k0,
                                                                    std::size_t k1, Index* out, Index* count) {
  const double* p = grid.sorted_x().data()->data();  // x, y interleaved
  const __m512d r2max = _mm512_set1_pd(grid.radius() * grid.radius());
  const __m512i xs = _mm512_setr_epi64(0, 2, 4, 6, 8, 10, 12, 14), ys = _mm512_setr_epi64(1, 3, 5, 7, 9, 11, 13, 15);
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  constexpr int kMaxRows = 8;
  // Cells of R / 2 or larger give reach 1 or 2 (3 rows at most): a guard.
  if (grid.reach() + 1 > kMaxRows) return sweep_portable(grid, k0, k1, out, count);
  Index first[kMaxRows], last[kMaxRows];
  Index total = 0;
  for (std::size_t k = k0; k < k1; ++k) {
    const int rows = grid.upper_runs(Index(k), first, last);
    const __m512d xk = _mm512_set1_pd(p[2 * k]), yk = _mm512_set1_pd(p[2 * k + 1]);
    Index* o = out + total;
    for (int row = 0; row < rows; ++row)
      for (Index m = first[row], end = last[row]; m < end; m += 8) {
        // Candidates m .. m + 7, masked at the row's end (masked loads do not fault).
        const int left = end - m;
        const __mmask8 valid = left >= 8 ? __mmask8(0xff) : __mmask8((1u << left) - 1u);
        const __mmask8 lo = __mmask8(_pdep_u32(valid & 0xfu, 0x55u) * 3u);  // two doubles per candidate
        const __mmask8 hi = __mmask8(_pdep_u32(valid >> 4, 0x55u) * 3u);
        const __m512d a = _mm512_maskz_loadu_pd(lo, p + 2 * m), b = _mm512_maskz_loadu_pd(hi, p + 2 * m + 8);
        const __m512d dx = _mm512_sub_pd(xk, _mm512_permutex2var_pd(a, xs, b));
        const __m512d dy = _mm512_sub_pd(yk, _mm512_permutex2var_pd(a, ys, b));
        const __m512d d2 = _mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy));
        const __mmask8 in = _mm512_mask_cmp_pd_mask(valid, d2, r2max, _CMP_LT_OQ);
        const __m256i idx = _mm256_add_epi32(_mm256_set1_epi32(m), lane);
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(o), _mm256_maskz_compress_epi32(in, idx));
        o += __builtin_popcount(in);
      }
    const Index c = Index(o - (out + total));
    total += c;
    count[k - k0] = c;
  }
  return total;
}
#endif

}  // namespace

SweepKernel sweep_kernel_portable() { return sweep_portable; }

SweepKernel sweep_kernel_avx512() {
#if defined(__x86_64__)
  __builtin_cpu_init();  // may be called before the constructor that does it
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("bmi2"))
    return sweep_avx512;
#endif
  return nullptr;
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

std::vector<Vec2> NeighbourList::build_positions() const {
  std::vector<Vec2> x;
  if (!valid_) return x;
  x.resize(order_.size());
  for (std::size_t k = 0; k < order_.size(); ++k)
    x[std::size_t(order_[k])] = Vec2(bx_[k], by_[k]);  // the grid's copies
  return x;
}

void NeighbourList::restore(std::span<const Vec2> x_build) {
  valid_ = false;
  pending_.assign(x_build.begin(), x_build.end());
}

double NeighbourList::refresh(const Execution& ex, std::span<const Vec2> x) {
  const Index* order = order_.data();
  double *sx = sx_.data(), *sy = sy_.data();
  Vec2* fs = fs_.data();
  const double *bx = bx_.data(), *by = by_.data();
  constexpr double kInf = std::numeric_limits<double>::infinity();
  // A maximum does not depend on the order of its terms: deterministic.
  return detail::deterministic_max(ex, order_.size(), [&](std::size_t k) {
    const Vec2 p = x[std::size_t(order[k])];
    sx[k] = p.x(), sy[k] = p.y();
    fs[k].setZero();
    const double dx = p.x() - bx[k], dy = p.y() - by[k];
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
  if (valid_ && order_.size() == n && R == R_ && skin == skin_ && reach_ > 0.0) {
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

void NeighbourList::build(const Execution& ex, std::span<const Vec2> x, double R, double skin, UniformGrid& grid,
                          Profiler* profiler) {
  valid_ = false;
  const std::size_t n = x.size();
  {
    const PhaseScope timed(profiler, Phase::grid_build);
    grid.build(ex, x, R * (1.0 + skin) * (1.0 + kMargin));
  }
  // A scene the guard lets through at R but not with the skin (the skin adds
  // (1 + skin)^2 candidates) gets a list without one, rebuilt at every
  // evaluation: the guard stops the same scenes as before the lists.
  reach_ = skin;
  if (grid.candidate_pairs() > max_candidate_pairs(Index(n)) && skin > 0.0) {
    const PhaseScope timed(profiler, Phase::grid_build);
    grid.build(ex, x, R * (1.0 + kMargin));
    reach_ = 0.0;
  }
  refuse_too_many_candidates(grid, R);
  // The half sweep's candidates, (candidates + n) / 2, index the list's slots.
  if ((grid.candidate_pairs() + std::int64_t(n)) / 2 > std::int64_t(std::numeric_limits<Index>::max()))
    throw TooManyPairs("repulsion: the neighbour list's " + std::to_string(grid.candidate_pairs()) +
                       " candidate pairs are more than it can index (2^31); lower repulsion_radius or use fewer "
                       "particles");
  order_.assign(grid.order().begin(), grid.order().end());

  // Each sorted position's partners above it (the grid's half sweep), block by
  // block of kBlock sorted positions: a block's candidates bound its slots in the
  // scratch, its sweep writes its pairs there contiguously, and one copy per block
  // closes the gaps. Blocks are fixed by n, not by the threads, and each writes
  // only its own entries: the list is the same for any thread count.
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  auto block_end = [&](std::size_t j) { return std::min(n, (j + 1) * kBlock); };
  block_slot_.resize(blocks + 1);
  block_pairs_.resize(blocks + 1);
  block_slot_[0] = block_pairs_[0] = 0;
  // Per block, as per particle: a position tests about candidates / n of them.
  const std::size_t cost = std::size_t(grid.candidate_pairs() / std::int64_t(std::max<std::size_t>(n, 1)) / 2);
  const Execution per_particle = detail::for_cost(ex, cost);
  const Execution by_block{1, per_particle.serial_below / kBlock};
  detail::for_ranges(by_block, blocks, [&](std::size_t j0, std::size_t j1) {
    for (std::size_t j = j0; j < j1; ++j) {
      std::int64_t slots = 0;
      for (std::size_t k = j * kBlock, e = block_end(j); k < e; ++k) slots += grid.upper_candidates(Index(k));
      block_slot_[j + 1] = slots + kSweepPad;
    }
  });
  detail::counts_to_starts(ex, block_slot_);
  resize_with_slack(scratch_, std::size_t(block_slot_[blocks]));
  start_.resize(n + 1);
  start_[0] = 0;
  static const SweepKernel sweep = sweep_kernel_avx512() ? sweep_kernel_avx512() : sweep_kernel_portable();
  detail::for_ranges(by_block, blocks, [&](std::size_t j0, std::size_t j1) {
    for (std::size_t j = j0; j < j1; ++j)
      block_pairs_[j + 1] =
          sweep(grid, j * kBlock, block_end(j), scratch_.data() + block_slot_[j], start_.data() + j * kBlock + 1);
  });
  detail::counts_to_starts(ex, block_pairs_);
  const std::int64_t pairs = block_pairs_[blocks];
  // The same guard on the list itself (its ordered pairs, as the grid counts
  // candidates).
  if (2 * pairs > max_candidate_pairs(Index(n)))
    throw TooManyPairs("repulsion: the neighbour list would hold " + std::to_string(pairs) + " pairs (the limit is " +
                       std::to_string(max_candidate_pairs(Index(n)) / 2) +
                       "); many particles sit within repulsion_radius " + number_text(R) +
                       " (plus the skin) of one another: spread them out or lower repulsion_radius");
  resize_with_slack(partner_, std::size_t(pairs));
  resize_with_slack(owner_, std::size_t(pairs));
  detail::for_ranges(by_block, blocks, [&](std::size_t j0, std::size_t j1) {
    for (std::size_t j = j0; j < j1; ++j) {
      const Index first = Index(block_pairs_[j]);
      std::copy_n(scratch_.data() + block_slot_[j], block_pairs_[j + 1] - first, partner_.data() + first);
      // start_[k + 1] held k's count; now its end. Owners are written kOwnerRun
      // at a time, each run's excess overwritten by the next position's, except
      // near the block's end (the next block's entries are its own).
      const Index last = Index(block_pairs_[j + 1]);
      Index* owner = owner_.data();
      Index end = first;
      for (std::size_t k = j * kBlock, e = block_end(j); k < e; ++k) {
        const Index begin = end;
        end += start_[k + 1];
        start_[k + 1] = end;
        if (begin + kOwnerRun <= last && end <= begin + kOwnerRun) {
          for (Index q = 0; q < kOwnerRun; ++q) owner[begin + q] = Index(k);
        } else {
          std::fill(owner + begin, owner + end, Index(k));
        }
      }
    }
  });

  const Index bands = grid.bands();
  band_start_.resize(std::size_t(bands) + 1);
  for (Index b = 0; b <= bands; ++b) band_start_[std::size_t(b)] = grid.band_begin(b);

  sx_.resize(n), sy_.resize(n), bx_.resize(n), by_.resize(n), fs_.resize(n);
  const auto sorted = grid.sorted_x();
  detail::for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k) bx_[k] = sorted[k].x(), by_[k] = sorted[k].y();
  });
  R_ = R, skin_ = skin;
  valid_ = true;
  ++builds_;
}

}  // namespace psys::repulsion
