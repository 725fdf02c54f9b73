// The uniform grid of the repulsion (grid.hpp) and what is built on it.
//
// GridPairs: the unordered pairs {i, j} the neighbour sweeps find over all sorted
//   positions are exactly the brute-force set |x_i - x_j| < R (r2 < R^2, the test the
//   engine and the all-pairs oracles use), on uniform, clustered and boundary-hugging
//   scenes, with a far-away particle that enlarges the cells, with non-finite
//   positions, all on one point, one particle and none, and pairs just inside R
//   whose rounded cell coordinates straddle cell boundaries; serial and always_parallel
//   builds (in an arena of 2 threads) must give the same grid, and every build must
//   satisfy the structural invariants (GridBuild).
// GridForceSystem: ForceSystem's repulsion forces, energy and pair blocks against
//   the all-pairs oracles of forces/repulsion.hpp, and pair_start / pair_entry
//   against detail::Incidence built from the pair list (what the engine did before
//   the grid).
// GridDeterminism: bit-identical results in arenas of 1 and 2 threads.
// GridTooManyPairs: the candidate-pair guard, which must stop a hopeless scene
//   before any quadratic work.
// GridCountsToStarts: detail::counts_to_starts on both of its paths.
#include <gtest/gtest.h>
#include <oneapi/tbb/info.h>
#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/task_arena.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <span>
#include <sstream>
#include <stdexcept>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "forces/neighbour_list.hpp"
#include "forces/repulsion.hpp"
#include "incidence.hpp"
#include "parallel.hpp"
#include "psys/execution.hpp"
#include "psys/forces.hpp"
#include "psys/grid.hpp"
#include "psys/presets.hpp"
#include "psys/scene.hpp"
#include "test_arena.hpp"
#include "test_draws.hpp"

namespace {

using psys::test::kRepulsion;

using namespace psys;
using namespace psys::test_support;

using Pair = std::pair<Index, Index>;
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// --- positions -------------------------------------------------------------------

double uni(std::mt19937_64& g, double a, double b) { return std::uniform_real_distribution<double>(a, b)(g); }

std::vector<Vec2> uniform_positions(std::size_t n, double half, std::uint64_t seed) {
  std::mt19937_64 g(seed);
  std::vector<Vec2> x(n);
  for (auto& p : x) p = Vec2(uni(g, -half, half), uni(g, -half, half));
  return x;
}

// n particles in `blobs` Gaussian blobs of standard deviation sigma.
std::vector<Vec2> clustered_positions(std::size_t n, int blobs, double sigma, std::uint64_t seed) {
  std::mt19937_64 g(seed);
  std::vector<Vec2> centre(static_cast<std::size_t>(blobs));
  for (auto& c : centre) c = Vec2(uni(g, -0.8, 0.8), uni(g, -0.8, 0.8));
  std::normal_distribution<double> normal(0.0, sigma);
  std::vector<Vec2> x(n);
  for (std::size_t i = 0; i < n; ++i) x[i] = centre[i % centre.size()] + Vec2(normal(g), normal(g));
  return x;
}

// Everything on the lines x = +-1 and y = +-1, and on cell boundaries: positions
// lo + k R (lo = (-1, -1) is the minimum), a lattice of them inside, the same one
// ulp either side, and pairs that straddle two cell boundaries at a distance just
// below R.
std::vector<Vec2> boundary_positions(double R, std::uint64_t seed) {
  std::mt19937_64 g(seed);
  std::vector<Vec2> x;
  const int k_max = int(std::floor(2.0 / R));
  for (int k = 0; k <= k_max; ++k) {
    const double t = -1.0 + k * R;
    for (const Vec2& p : {Vec2(t, -1.0), Vec2(t, 1.0), Vec2(-1.0, t), Vec2(1.0, t)}) x.push_back(p);
    if (k > 0) x.push_back(Vec2(std::nextafter(t, -2.0), -1.0));  // not below the minimum
    x.push_back(Vec2(std::nextafter(t, 2.0), 1.0));
    x.push_back(Vec2(-1.0, std::nextafter(t, 2.0)));
  }
  for (int q = 0; q < 200; ++q) {
    const double t = uni(g, -1.0, 1.0), side = (q & 1) ? 1.0 : -1.0;
    x.push_back((q & 2) ? Vec2(side, t) : Vec2(t, side));
  }
  for (int i = 0; i <= k_max; ++i)
    for (int j = 0; j <= k_max; ++j) {
      const Vec2 p(-1.0 + i * R, -1.0 + j * R);
      x.push_back(p);
      if ((i + j) % 3 == 0) x.push_back(Vec2(std::nextafter(p.x(), -2.0), std::nextafter(p.y(), 2.0)));
    }
  // Straddling pairs: a a few ulps below boundary k, b = a + (just under R), on the
  // row y = -1 + k R.
  for (int k = 1; k + 1 <= k_max; ++k) {
    double a = -1.0 + k * R;
    for (int u = 0; u < (k % 3) + 1; ++u) a = std::nextafter(a, -2.0);
    // Step down by the largest ulp involved (near 0, b's own ulp would take forever).
    auto ulp = [](double v) { return std::nextafter(std::abs(v), kInf) - std::abs(v); };
    double b = a + R;
    for (int guard = 0; b - a >= R && guard < 100; ++guard) b -= std::max({ulp(a), ulp(b), ulp(R)});
    const double y = -1.0 + k * R;
    x.push_back(Vec2(a, y));
    x.push_back(Vec2(b, y));
  }
  return x;
}

bool finite(const Vec2& p) { return std::isfinite(p.x()) && std::isfinite(p.y()); }

// --- brute force -----------------------------------------------------------------

bool is_pair(const Vec2& a, const Vec2& b, double R) { return (a - b).squaredNorm() < R * R; }

// All pairs i < j with |x_i - x_j|^2 < R^2, sorted. Finite particles are swept in
// order of x, stopping at |dx| >= R: then dx^2 >= R^2 after rounding too (rounding is
// monotonic) so no pair is skipped; pairs with a non-finite particle are tested one
// by one.
std::vector<Pair> brute_pairs(std::span<const Vec2> x, double R) {
  const Index n = Index(x.size());
  std::vector<Index> by_x, nonfinite;
  for (Index i = 0; i < n; ++i) (finite(x[i]) ? by_x : nonfinite).push_back(i);
  std::sort(by_x.begin(), by_x.end(), [&](Index a, Index b) { return x[a].x() < x[b].x(); });
  std::vector<Pair> pairs;
  for (std::size_t p = 0; p < by_x.size(); ++p)
    for (std::size_t q = p + 1; q < by_x.size() && x[by_x[q]].x() - x[by_x[p]].x() < R; ++q) {
      const Index i = by_x[p], j = by_x[q];
      if (is_pair(x[i], x[j], R)) pairs.push_back({std::min(i, j), std::max(i, j)});
    }
  for (Index i : nonfinite)
    for (Index j = 0; j < n; ++j)
      if (j != i && is_pair(x[i], x[j], R)) pairs.push_back({std::min(i, j), std::max(i, j)});
  std::sort(pairs.begin(), pairs.end());
  pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
  return pairs;
}

// The plain O(n^2) loop, to check brute_pairs itself on one scene.
std::vector<Pair> all_pairs_loop(std::span<const Vec2> x, double R) {
  std::vector<Pair> pairs;
  for (Index i = 0; i < Index(x.size()); ++i)
    for (Index j = i + 1; j < Index(x.size()); ++j)
      if (is_pair(x[i], x[j], R)) pairs.push_back({i, j});
  return pairs;
}

// --- the grid's pairs and invariants ----------------------------------------------

// The unordered pairs found by sweeping every sorted position, as particles (i < j).
// Checks on the way that every neighbour is reported once per sweep with the right
// d and r2, in increasing sorted position (the documented order), and that the
// relation is symmetric.
std::vector<Pair> grid_pairs(const UniformGrid& grid) {
  const auto order = grid.order();
  const auto sx = grid.sorted_x();
  const Index n = grid.particles();
  const double R2 = grid.radius() * grid.radius();
  std::vector<Pair> ordered;
  long bad_m = 0, bad_d = 0, bad_r2 = 0, out_of_order = 0;
  for (Index k = 0; k < n; ++k) {
    Index last = -1;
    grid.for_each_neighbour(k, [&](Index m, const Vec2& d, double r2) {
      if (m < 0 || m >= n || m == k) {
        ++bad_m;
        return;
      }
      const Vec2 want = sx[k] - sx[m];
      if (std::memcmp(d.data(), want.data(), sizeof(Vec2)) != 0) ++bad_d;
      if (!(r2 == d.squaredNorm() && r2 < R2)) ++bad_r2;
      if (m <= last) ++out_of_order;
      last = m;
      ordered.push_back({order[k], order[m]});
    });
  }
  EXPECT_EQ(bad_m, 0) << "neighbours outside [0, n) or the particle itself";
  EXPECT_EQ(bad_d, 0) << "neighbours whose d is not sorted_x[k] - sorted_x[m]";
  EXPECT_EQ(bad_r2, 0) << "neighbours whose r2 is not |d|^2 < R^2";
  EXPECT_EQ(out_of_order, 0) << "sweeps not in increasing sorted position (or a neighbour twice)";
  std::sort(ordered.begin(), ordered.end());
  EXPECT_EQ(std::adjacent_find(ordered.begin(), ordered.end()), ordered.end()) << "an ordered pair found twice";
  std::vector<Pair> lower, upper;
  for (const auto& [i, j] : ordered) (i < j ? lower : upper).push_back(i < j ? Pair{i, j} : Pair{j, i});
  std::sort(upper.begin(), upper.end());
  EXPECT_EQ(lower, upper) << "the neighbour relation is not symmetric";
  return lower;
}

std::string describe(const Pair& p, std::span<const Vec2> x) {
  std::ostringstream o;
  o.precision(17);
  const Vec2 a = x[p.first], b = x[p.second];
  o << "{" << p.first << ", " << p.second << "} at (" << a.x() << ", " << a.y() << ") and (" << b.x() << ", " << b.y()
    << "), r = " << (a - b).norm();
  return o.str();
}

void expect_same_pairs(const std::vector<Pair>& got, const std::vector<Pair>& want, std::span<const Vec2> x, double R,
                       const std::string& what) {
  std::vector<Pair> missed, extra;
  std::set_difference(want.begin(), want.end(), got.begin(), got.end(), std::back_inserter(missed));
  std::set_difference(got.begin(), got.end(), want.begin(), want.end(), std::back_inserter(extra));
  std::ostringstream o;
  o.precision(17);
  o << what << " (R = " << R << "): grid found " << got.size() << " pairs, brute force " << want.size() << "; "
    << missed.size() << " missed, " << extra.size() << " extra";
  if (!missed.empty()) o << "; first missed " << describe(missed[0], x);
  if (!extra.empty()) o << "; first extra " << describe(extra[0], x);
  EXPECT_TRUE(missed.empty() && extra.empty()) << o.str();
}

// How many cells either way a sweep reaches: 1 for cells of side >= R; a grid with
// smaller cells says how many through reach().
template <class Grid>
Index sweep_reach(const Grid& g) {
  if constexpr (requires { g.reach(); })
    return g.reach();
  else
    return 1;
}

// Structural invariants of a grid built at x with radius R.
void check_invariants(const UniformGrid& g, std::span<const Vec2> x, double R, const std::string& what) {
  SCOPED_TRACE(what);
  const Index n = Index(x.size());
  ASSERT_EQ(g.particles(), n);
  EXPECT_EQ(g.radius(), R);
  const Index reach = sweep_reach(g);
  EXPECT_GE(g.cell_size() * double(reach), R) << "a sweep of " << reach << " cells either way does not cover R";
  ASSERT_GE(g.cells_x(), 1);
  ASSERT_GE(g.cells_y(), 1);
  const std::int64_t cells = std::int64_t(g.cells_x()) * g.cells_y();
  EXPECT_LE(double(cells), UniformGrid::kMaxCellsPerParticle * double(n) + 16.0)
      << g.cells_x() << " x " << g.cells_y() << " cells for " << n << " particles";

  // The origin is the minimum of the finite coordinates.
  Vec2 lo(kInf, kInf);
  for (const Vec2& p : x)
    if (finite(p)) lo = lo.cwiseMin(p);
  if (std::isfinite(lo.x())) {
    EXPECT_EQ(g.origin().x(), lo.x());
    EXPECT_EQ(g.origin().y(), lo.y());
  }

  const auto order = g.order(), rank = g.rank(), start = g.cell_start();
  const auto sx = g.sorted_x();
  ASSERT_EQ(order.size(), std::size_t(n));
  ASSERT_EQ(rank.size(), std::size_t(n));
  ASSERT_EQ(sx.size(), std::size_t(n));
  ASSERT_EQ(start.size(), std::size_t(cells) + 1);

  // order is a permutation and rank its inverse.
  std::vector<int> seen(std::size_t(n), 0);
  for (Index k = 0; k < n; ++k) {
    ASSERT_TRUE(order[k] >= 0 && order[k] < n) << "order[" << k << "] = " << order[k];
    ++seen[std::size_t(order[k])];
  }
  EXPECT_EQ(std::count(seen.begin(), seen.end(), 1), n) << "order is not a permutation";
  long bad_rank = 0;
  for (Index k = 0; k < n; ++k) bad_rank += rank[order[k]] != k;
  EXPECT_EQ(bad_rank, 0) << "rank is not the inverse of order";

  // cell_start is a CSR start array over the cells.
  EXPECT_EQ(start.front(), 0);
  EXPECT_EQ(start.back(), n);
  EXPECT_TRUE(std::is_sorted(start.begin(), start.end())) << "cell_start decreases";

  // Every sorted position lies in its cell's range, holds its particle's position,
  // and its cell contains that position; within a cell, indices increase.
  const double cs = g.cell_size();
  const Vec2 o = g.origin();
  long bad_range = 0, bad_x = 0, bad_geometry = 0, bad_nonfinite = 0, unsorted = 0;
  std::string first_geometry;
  for (Index k = 0; k < n; ++k) {
    const Index c = g.cell_of_sorted(k), i = order[k];
    if (!(c >= 0 && c < cells && start[c] <= k && k < start[c + 1])) ++bad_range;
    if (std::memcmp(sx[k].data(), x[i].data(), sizeof(Vec2)) != 0) ++bad_x;
    if (k > start[c] && !(order[k - 1] < i)) ++unsorted;
    if (!finite(x[i])) {
      bad_nonfinite += c != 0;
      continue;
    }
    const Index cy = c / g.cells_x(), cx = c - cy * g.cells_x();
    const double tol_x = 1e-15 * (std::abs(o.x()) + std::abs(x[i].x()) + cs * double(cx + 1));
    const double tol_y = 1e-15 * (std::abs(o.y()) + std::abs(x[i].y()) + cs * double(cy + 1));
    const bool inside = o.x() + cs * double(cx) <= x[i].x() + tol_x && x[i].x() < o.x() + cs * double(cx + 1) + tol_x &&
                        o.y() + cs * double(cy) <= x[i].y() + tol_y && x[i].y() < o.y() + cs * double(cy + 1) + tol_y;
    if (!inside && bad_geometry++ == 0)
      first_geometry =
          "particle " + std::to_string(i) + " in cell (" + std::to_string(cx) + ", " + std::to_string(cy) + ")";
  }
  EXPECT_EQ(bad_range, 0) << "sorted positions outside their cell's range";
  EXPECT_EQ(bad_x, 0) << "sorted_x[k] != x[order[k]]";
  EXPECT_EQ(bad_geometry, 0) << "cells that do not contain their particles, first " << first_geometry;
  EXPECT_EQ(bad_nonfinite, 0) << "non-finite positions outside cell 0";
  EXPECT_EQ(unsorted, 0) << "particles not in increasing index within a cell";

  // candidate_pairs: (particles in the cell) x (particles in the block of cells
  // within reach of it: (2 reach + 1)^2 cells).
  std::int64_t candidates = 0;
  const Index nx = g.cells_x(), ny = g.cells_y();
  for (Index cy = 0; cy < ny; ++cy)
    for (Index cx = 0; cx < nx; ++cx) {
      std::int64_t block = 0;
      for (Index y = cy - reach; y <= cy + reach; ++y)
        for (Index xx = cx - reach; xx <= cx + reach; ++xx)
          if (y >= 0 && y < ny && xx >= 0 && xx < nx) block += start[y * nx + xx + 1] - start[y * nx + xx];
      candidates += std::int64_t(start[cy * nx + cx + 1] - start[cy * nx + cx]) * block;
    }
  EXPECT_EQ(g.candidate_pairs(), candidates);
}

void expect_same_grid(const UniformGrid& a, const UniformGrid& b, const std::string& what) {
  auto same = [](auto sa, auto sb) {
    return sa.size() == sb.size() && (sa.empty() || std::memcmp(sa.data(), sb.data(), sa.size_bytes()) == 0);
  };
  EXPECT_TRUE(same(a.order(), b.order())) << what << ": order()";
  EXPECT_TRUE(same(a.rank(), b.rank())) << what << ": rank()";
  EXPECT_TRUE(same(a.cell_start(), b.cell_start())) << what << ": cell_start()";
  EXPECT_TRUE(same(a.sorted_x(), b.sorted_x())) << what << ": sorted_x()";
  EXPECT_EQ(a.cells_x(), b.cells_x()) << what;
  EXPECT_EQ(a.cells_y(), b.cells_y()) << what;
  EXPECT_EQ(a.cell_size(), b.cell_size()) << what;
  EXPECT_EQ(a.candidate_pairs(), b.candidate_pairs()) << what;
  bool cells_same = a.particles() == b.particles();
  for (Index k = 0; cells_same && k < a.particles(); ++k) cells_same = a.cell_of_sorted(k) == b.cell_of_sorted(k);
  EXPECT_TRUE(cells_same) << what << ": cell_of_sorted()";
}

// Builds the grid serially (Execution{}) and with always_parallel() in an arena of
// 2 threads, checks both, and returns the brute-force pairs.
std::vector<Pair> check_scene(std::span<const Vec2> x, double R, const std::string& what) {
  SCOPED_TRACE(what);
  const std::vector<Pair> want = brute_pairs(x, R);
  UniformGrid serial, parallel;
  in_arena(2, [&] {
    serial.build(Execution{}, x, R);
    parallel.build(Execution::always_parallel(), x, R);
  });
  check_invariants(serial, x, R, what + " / Execution{}");
  check_invariants(parallel, x, R, what + " / always_parallel");
  expect_same_grid(serial, parallel, what + ": Execution{} vs always_parallel");
  expect_same_pairs(grid_pairs(serial), want, x, R, what + " / Execution{}");
  expect_same_pairs(grid_pairs(parallel), want, x, R, what + " / always_parallel");
  return want;
}

// --- GridPairs ---------------------------------------------------------------------

TEST(GridPairs, BruteForceMatchesThePlainLoop) {
  // The pruned brute force the other tests trust, against the O(n^2) loop.
  for (double R : {0.05, 0.3}) {
    const auto x = uniform_positions(1500, 1.0, 11);
    EXPECT_EQ(brute_pairs(x, R), all_pairs_loop(x, R));
    const auto b = boundary_positions(0.1, 3);
    EXPECT_EQ(brute_pairs(b, 0.1), all_pairs_loop(b, 0.1));
  }
}

TEST(GridPairs, UniformRandom) {
  struct Case {
    std::size_t n;
    double half, R;
  };
  // Small (serial build below the grain), medium, a large radius, and one above
  // Execution{}.serial_below so that the default execution splits too.
  for (const Case& c : {Case{37, 1.0, 0.3}, Case{2000, 1.0, 0.05}, Case{3000, 1.0, 0.2}, Case{1000, 0.05, 0.01},
                        Case{20000, 1.0, 0.015}}) {
    const auto x = uniform_positions(c.n, c.half, 1000 + c.n);
    const auto pairs = check_scene(x, c.R, "uniform n = " + std::to_string(c.n) + ", R = " + std::to_string(c.R));
    EXPECT_GT(pairs.size(), c.n / 4);  // not vacuous
  }
}

TEST(GridPairs, Clustered) {
  // Tight blobs: most particles of a blob within R of one another, cells packed.
  const double R = 0.05;
  for (double sigma : {0.2 * R, R, 3.0 * R}) {
    const auto x = clustered_positions(1500, 5, sigma, 7);
    const auto pairs = check_scene(x, R, "clustered sigma = " + std::to_string(sigma));
    EXPECT_GT(pairs.size(), 1500u);
  }
  // Blobs plus a uniform background.
  auto x = clustered_positions(800, 3, 0.3 * R, 8);
  const auto bg = uniform_positions(800, 1.0, 9);
  x.insert(x.end(), bg.begin(), bg.end());
  check_scene(x, R, "clustered + background");
}

TEST(GridPairs, BoundaryHugging) {
  // R = 0.25 and 0.2 make multiples of R exact or nearly so; 0.1, 1/3, 0.07 and 0.15
  // are not representable and their multiples round either way of the boundaries.
  for (double R : {0.25, 0.2, 0.1, 1.0 / 3.0, 0.07, 0.15, 0.3}) {
    const auto x = boundary_positions(R, 5);
    const auto pairs = check_scene(x, R, "boundary-hugging, R = " + std::to_string(R));
    EXPECT_GT(pairs.size(), x.size() / 2);
  }
  // A lattice at exact multiples of R from an arbitrary minimum.
  for (double R : {0.1, 0.037, 0.3}) {
    const Vec2 lo(-0.737, 0.2113);
    std::vector<Vec2> x;
    for (int i = 0; i <= 25; ++i)
      for (int j = 0; j <= 25; ++j) x.push_back(lo + Vec2(i * R, j * R));
    check_scene(x, R, "lattice from (-0.737, 0.2113), R = " + std::to_string(R));
  }
}

// Pairs just inside R whose positions, binned by (x - lo) / cell with rounding, can
// land further apart than a sweep reaches (reach + 1 cells apart):
// a = lo + k R rounded, moved a few ulps either way, and b the largest double with
// (b - a)^2 < R^2 or a little below. 30 particles at the minimum keep
// the cell cap away, so cells have their natural side. Cases found by a search like
// the random part below.
std::vector<Vec2> straddle_scene(double lo, double a, double b, bool along_y) {
  std::vector<Vec2> x(30, Vec2(lo, 0.0));
  x.push_back(Vec2(a, 0.0));
  x.push_back(Vec2(b, 0.0));
  if (along_y)
    for (Vec2& p : x) p = Vec2(p.y(), p.x());
  return x;
}

TEST(GridPairs, PairJustInsideRAcrossCellBoundariesIsFound) {
  struct Case {
    double R, lo, a, b;
  };
  for (const Case& c : {Case{0.0069281751375025163, -0.092386944462373721, 0.073889258837686669, 0.080817433975189173},
                        Case{0.24573855694863905, 0.37331609582410197, 4.5508715639509658, 4.7966101208996044},
                        Case{0.23093638351079121, -0.46740116836336854, 1.3800898997229611, 1.6110262832337523}})
    for (bool along_y : {false, true}) {
      const auto x = straddle_scene(c.lo, c.a, c.b, along_y);
      ASSERT_TRUE(is_pair(x[30], x[31], c.R));  // the pair is inside R
      std::ostringstream what;
      what.precision(17);
      what << "pair at " << c.a << ", " << c.b << " from " << c.lo << (along_y ? " along y" : " along x");
      check_scene(x, c.R, what.str());
    }

  // Random cases of the same construction.
  std::mt19937_64 g(123);
  int cases = 0, wrong = 0;
  std::string first;
  for (int t = 0; t < 3000; ++t) {
    const double R = std::exp(uni(g, std::log(1e-3), 0.0)), lo = uni(g, -2.0, 2.0);
    const int k = 1 + int(uni(g, 0.0, 50.0)), shift = int(uni(g, -4.0, 5.0));
    double a = lo + k * R;
    for (int u = 0; u < std::abs(shift); ++u) a = std::nextafter(a, shift < 0 ? -kInf : kInf);
    double b = a + R;
    for (int u = 0; u < 8 && (b - a) * (b - a) >= R * R; ++u) b = std::nextafter(b, -kInf);
    const auto x = straddle_scene(lo, a, b, t % 2 == 1);
    if (!is_pair(x[30], x[31], R)) continue;
    ++cases;
    UniformGrid grid;
    grid.build(Execution{}, x, R);
    if (grid_pairs(grid) != brute_pairs(x, R) && wrong++ == 0) {
      std::ostringstream o;
      o.precision(17);
      o << "R = " << R << ", lo = " << lo << ", a = " << a << ", b = " << b << (t % 2 ? " along y" : " along x")
        << ": cells " << grid.cell_of_sorted(grid.rank()[30]) << " and " << grid.cell_of_sorted(grid.rank()[31]);
      first = o.str();
    }
  }
  EXPECT_GT(cases, 1000);
  EXPECT_EQ(wrong, 0) << wrong << " of " << cases << " scenes with a pair just inside R missed it; first: " << first;
}

TEST(GridPairs, FarOutlierEnlargesCells) {
  const double R = 0.05;
  auto x = uniform_positions(1000, 1.0, 21);
  x.push_back(Vec2(90.0, -90.0));
  check_scene(x, R, "outlier at (90, -90)");
  UniformGrid g;
  g.build(Execution{}, x, R);
  EXPECT_GT(g.cell_size(), R) << "the cell cap did not engage: the test does not test it";
  // Two outliers on opposite sides, and a cluster near one of them.
  auto y = uniform_positions(500, 1.0, 22);
  y.push_back(Vec2(90.0, -90.0));
  y.push_back(Vec2(-1e4, 3e4));
  const auto c = clustered_positions(300, 1, 0.5 * R, 23);
  for (const Vec2& p : c) y.push_back(p + Vec2(89.0, -89.0));
  check_scene(y, R, "outliers at (90, -90) and (-1e4, 3e4), cluster near (90, -90)");
}

TEST(GridPairs, NonFinitePositionsHaveNoNeighbours) {
  const double R = 0.1;
  auto x = uniform_positions(600, 1.0, 31);
  const std::vector<Vec2> bad = {Vec2(kNaN, 0.0),   Vec2(0.0, kNaN), Vec2(kNaN, kNaN), Vec2(kInf, 0.0),
                                 Vec2(-kInf, 0.5),  Vec2(0.5, kInf), Vec2(kInf, kInf), Vec2(-kInf, -kInf),
                                 Vec2(kNaN, -kInf), Vec2(kInf, 0.0)};
  std::vector<Index> bad_index;
  for (std::size_t q = 0; q < bad.size(); ++q) {
    const std::size_t at = 37 * q + 5;  // spread among the finite ones
    x.insert(x.begin() + long(at), bad[q]);
  }
  for (Index i = 0; i < Index(x.size()); ++i)
    if (!finite(x[i])) bad_index.push_back(i);
  ASSERT_EQ(bad_index.size(), bad.size());
  check_scene(x, R, "finite + non-finite");
  for (const auto& ex : {Execution{}, Execution::always_parallel()}) {
    UniformGrid g;
    in_arena(2, [&] { g.build(ex, x, R); });
    for (Index i : bad_index) {
      long count = 0;
      g.for_each_neighbour(g.rank()[i], [&](Index, const Vec2&, double) { ++count; });
      EXPECT_EQ(count, 0) << "non-finite particle " << i << " has neighbours";
    }
  }
  // Nothing finite at all.
  check_scene(bad, R, "all non-finite");
  // One finite particle among non-finite ones, and the minimum next to a NaN.
  std::vector<Vec2> y = {Vec2(kNaN, kNaN), Vec2(0.0, 0.0), Vec2(kInf, -kInf), Vec2(0.05, 0.0), Vec2(kNaN, 0.0)};
  const auto pairs = check_scene(y, R, "two finite among non-finite");
  EXPECT_EQ(pairs, (std::vector<Pair>{{1, 3}}));
}

TEST(GridPairs, AllOnOnePoint) {
  const std::vector<Vec2> x(50, Vec2(0.3, -0.7));
  const auto pairs = check_scene(x, 0.1, "50 on one point");
  EXPECT_EQ(pairs.size(), 50u * 49u / 2u);
  // And 300 at the origin, with a few others around.
  std::vector<Vec2> y(300, Vec2::Zero());
  for (int k = 0; k < 20; ++k) y.push_back(Vec2(0.02 * k, -0.03 * k));
  check_scene(y, 0.1, "300 on one point + 20");
}

TEST(GridPairs, SingleParticleAndEmpty) {
  const std::vector<Vec2> one = {Vec2(0.25, -0.5)};
  EXPECT_TRUE(check_scene(one, 0.1, "one particle").empty());
  const std::vector<Vec2> none;
  EXPECT_TRUE(check_scene(none, 0.1, "no particle").empty());
  const std::vector<Vec2> two = {Vec2(0.0, 0.0), Vec2(0.1, 0.0)};  // at exactly R: not a pair
  EXPECT_TRUE(check_scene(two, 0.1, "two at exactly R").empty());
  const std::vector<Vec2> two_close = {Vec2(0.0, 0.0), Vec2(std::nextafter(0.1, 0.0), 0.0)};
  EXPECT_EQ(check_scene(two_close, 0.1, "two just inside R").size(), 1u);
}

// --- GridBuild ---------------------------------------------------------------------

TEST(GridBuild, RebuildMatchesFreshBuild) {
  // Buffers are reused between builds: a big build, then a small one, then a
  // different big one must each equal a grid built from scratch.
  const auto big = uniform_positions(3000, 1.0, 41);
  const auto small = clustered_positions(200, 2, 0.02, 42);
  auto big2 = uniform_positions(2500, 3.0, 43);
  big2.push_back(Vec2(kNaN, 1.0));
  for (const auto& ex : {Execution{}, Execution::always_parallel()}) {
    UniformGrid reused;
    in_arena(2, [&] {
      struct Step {
        const std::vector<Vec2>* x;
        double R;
      };
      for (const Step& s : {Step{&big, 0.05}, Step{&small, 0.1}, Step{&big2, 0.02}, Step{&small, 0.01}}) {
        reused.build(ex, *s.x, s.R);
        UniformGrid fresh;
        fresh.build(ex, *s.x, s.R);
        const std::string what = "rebuild with " + std::to_string(s.x->size()) + " particles";
        check_invariants(reused, *s.x, s.R, what);
        expect_same_grid(reused, fresh, what);
      }
    });
  }
}

TEST(GridBuild, RejectsBadRadius) {
  const auto x = uniform_positions(10, 1.0, 51);
  UniformGrid g;
  for (double R : {0.0, -0.0, -0.1, -kInf, kNaN, kInf})
    EXPECT_THROW(g.build(Execution{}, x, R), std::invalid_argument) << R;
  EXPECT_NO_THROW(g.build(Execution{}, x, 1e-300));
  EXPECT_NO_THROW(g.build(Execution{}, x, 0.1));
}

// --- GridForceSystem -----------------------------------------------------------------

Scene repulsion_scene(const std::vector<Vec2>& x, double R, double C = 1.0) {
  Scene s;
  s.name = "grid";
  s.params.repulsion_radius = R;
  s.params.repulsion_strength = C;
  s.toggles.external = ExternalForce::none;
  s.toggles.collisions = CollisionMode::none;
  s.toggles.repulsion = true;
  for (const Vec2& p : x) s.particles.add(p, Vec2::Zero(), 0.1, 0.01, false);
  return s;
}

// The larger of m and d, NaN if either is (std::max would drop a NaN d).
double nan_max(double m, double d) { return std::isnan(m) || std::isnan(d) ? kNaN : std::max(m, d); }
double max_abs(const Vec2& v) { return nan_max(std::abs(v.x()), std::abs(v.y())); }
double max_abs(const Mat2& K) { return nan_max(max_abs(Vec2(K.col(0))), max_abs(Vec2(K.col(1)))); }
double max_abs(const std::vector<Vec2>& a) {
  double m = 0.0;
  for (const Vec2& v : a) m = nan_max(m, max_abs(v));
  return m;
}
double max_abs_diff(const std::vector<Vec2>& a, const std::vector<Vec2>& b) {
  EXPECT_EQ(a.size(), b.size());
  double m = 0.0;
  for (std::size_t i = 0; i < std::min(a.size(), b.size()); ++i) m = nan_max(m, max_abs(Vec2(a[i] - b[i])));
  return m;
}

// ForceSystem (repulsion only) at x against the all-pairs oracles.
void check_against_oracle(ForceSystem& fs, const std::vector<Vec2>& x, const std::string& what) {
  SCOPED_TRACE(what);
  const Scene& scene = fs.scene();
  const Index n = Index(x.size());
  ASSERT_EQ(scene.particles.size(), n);
  const std::vector<Vec2> v(x.size(), Vec2::Zero());
  const ForceState s{0.0, x, v};
  const double R = scene.params.repulsion_radius;

  std::vector<Vec2> f(x.size(), Vec2(7.0, 7.0)), f_ref(x.size(), Vec2::Zero());
  fs.forces(s, f, kRepulsion);
  EXPECT_EQ(fs.neighbour_list().radius(), R) << "the neighbour list was not rebuilt with the current radius";
  repulsion::add_forces_all_pairs(scene, s, 0, n, f_ref.data());
  const double fmax = max_abs(f_ref);
  EXPECT_LE(max_abs_diff(f, f_ref), 1e-12 * fmax) << "forces: max |f| = " << fmax;

  const double u = fs.energy(s).potential[std::size_t(ForceKind::repulsion)];
  EXPECT_EQ(fs.grid().radius(), R);
  const double u_ref = repulsion::energy_all_pairs(scene, s, 0, n);
  EXPECT_LE(std::abs(u - u_ref), 1e-12 * std::abs(u_ref)) << "energy " << u << " vs " << u_ref;

  for (JacobianMode mode : {JacobianMode::exact, JacobianMode::solver}) {
    const std::string m = mode == JacobianMode::exact ? "exact" : "solver";
    JacobianBlocks J;
    fs.jacobians(s, J, kRepulsion, mode);
    std::vector<std::array<Index, 2>> ij;
    std::vector<Mat2> K;
    repulsion::pair_blocks_all_pairs(scene, s, mode, ij, K);
    EXPECT_TRUE(J.pair_ij == ij) << m << ": pair_ij differs (" << J.pair_ij.size() << " pairs vs " << ij.size() << ")";
    ASSERT_EQ(J.pair_K.size(), K.size()) << m;
    double kmax = 0.0, kdiff = 0.0;
    for (std::size_t p = 0; p < K.size(); ++p) {
      kmax = nan_max(kmax, max_abs(K[p]));
      kdiff = nan_max(kdiff, max_abs(Mat2(J.pair_K[p] - K[p])));
    }
    EXPECT_LE(kdiff, 1e-14 * kmax) << m << ": pair_K, max |K| = " << kmax;
    detail::Incidence inc;
    inc.build(n, ij);
    for (Index& e : inc.entry) e >>= 1;
    EXPECT_EQ(J.pair_start, inc.start) << m << ": pair_start";
    EXPECT_EQ(J.pair_entry, inc.entry) << m << ": pair_entry";
  }
}

void check_scene_against_oracle(const Scene& scene, const std::vector<Vec2>& x, const std::string& what) {
  for (const auto& ex : {Execution{}, Execution::always_parallel()})
    in_arena(2, [&] {
      ForceSystem fs(scene, ex);
      check_against_oracle(fs, x, what + (ex.serial_below == 0 ? " / always_parallel" : " / Execution{}"));
    });
}

TEST(GridForceSystem, GasMatchesAllPairsOracle) {
  for (Index n : {Index(30), Index(1200)}) {
    const Scene scene = make_gas(n);
    check_scene_against_oracle(scene, scene.particles.x, "gas " + std::to_string(n));
  }
}

// Uniform positions plus pairs below the clamp, coincident pairs and pairs just
// inside the cut-off.
std::vector<Vec2> random_with_close_pairs(std::size_t n, double R, std::uint64_t seed) {
  auto x = uniform_positions(n, 1.0, seed);
  std::mt19937_64 g(seed + 1);
  for (int k = 0; k < 30; ++k) {
    const Vec2 base = x[std::size_t(k) * 7];
    const double t = uni(g, 0.0, 6.283185307179586);
    const double r = k % 3 == 0 ? 0.003 * R : k % 3 == 1 ? 0.0 : 0.999 * R;
    x.push_back(base + r * Vec2(std::cos(t), std::sin(t)));
  }
  return x;
}

TEST(GridForceSystem, RandomMatchesAllPairsOracle) {
  const double R = 0.08;
  const auto x = random_with_close_pairs(1500, R, 61);
  check_scene_against_oracle(repulsion_scene(x, R, 1.7), x, "random");
}

TEST(GridForceSystem, ClusteredMatchesAllPairsOracle) {
  const double R = 0.06;
  auto x = clustered_positions(700, 4, 0.3 * R, 71);
  const auto bg = uniform_positions(300, 1.0, 72);
  x.insert(x.end(), bg.begin(), bg.end());
  check_scene_against_oracle(repulsion_scene(x, R, 0.6), x, "clustered");
}

TEST(GridForceSystem, BoundaryHuggingMatchesAllPairsOracle) {
  for (double R : {0.1, 0.25}) {
    const auto x = boundary_positions(R, 81);
    check_scene_against_oracle(repulsion_scene(x, R), x, "boundary-hugging R = " + std::to_string(R));
  }
}

TEST(GridForceSystem, PairJustInsideRMatchesAllPairsOracle) {
  // A pair at r just below R that the binning can put out of a sweep's reach (see
  // GridPairs.PairJustInsideRAcrossCellBoundariesIsFound): its force is almost 0,
  // but its block is phi'(r) n n^T with |phi'| = C R / r^2 = C / R, not small.
  const double R = 0.24573855694863905;
  const auto x = straddle_scene(0.37331609582410197, 4.5508715639509658, 4.7966101208996044, false);
  check_scene_against_oracle(repulsion_scene(x, R), x, "pair just inside R");
}

TEST(GridForceSystem, RadiusChangeRebuildsGrid) {
  // The same ForceSystem, with repulsion_radius changed between evaluations; each of
  // forces, jacobians and energy is the first call after some change.
  const auto x = random_with_close_pairs(1000, 0.05, 91);
  for (const auto& ex : {Execution{}, Execution::always_parallel()}) {
    Scene scene = repulsion_scene(x, 0.05);
    in_arena(2, [&] {
      ForceSystem fs(scene, ex);
      check_against_oracle(fs, x, "R = 0.05");
      const std::vector<Vec2> v(x.size(), Vec2::Zero());
      const ForceState s{0.0, x, v};
      for (double R : {0.125, 0.02, 0.3}) {
        scene.params.repulsion_radius = R;
        if (R == 0.125) {
          JacobianBlocks J;
          fs.jacobians(s, J, kRepulsion);
        } else if (R == 0.02) {
          (void)fs.energy(s);
        } else {
          std::vector<Vec2> f(x.size());
          fs.forces(s, f, kRepulsion);
        }
        // forces() and jacobians() leave the neighbour list's grid, at R (1 + skin)
        // (a margin above); energy() a grid at R.
        const double grid_R = R != 0.02 ? fs.grid().radius() : R;
        if (R != 0.02) {
          EXPECT_EQ(fs.neighbour_list().radius(), R);
          EXPECT_GT(grid_R, R * (1.0 + scene.params.repulsion_skin));
          EXPECT_LT(grid_R, R * (1.0 + scene.params.repulsion_skin) * (1.0 + 1e-8));
        }
        EXPECT_EQ(fs.grid().radius(), grid_R);
        check_invariants(fs.grid(), x, grid_R, "after the change to R = " + std::to_string(R));
        check_against_oracle(fs, x, "R changed to " + std::to_string(R));
      }
    });
  }
}

TEST(GridForceSystem, NonFiniteParticlesFeelAndExertNothing) {
  // grid.hpp: non-finite positions have no neighbours. The finite particles get
  // the forces of the finite ones alone; the others get none.
  const double R = 0.1;
  auto x = uniform_positions(400, 1.0, 101);
  x[17] = Vec2(kNaN, 0.2);
  x[230] = Vec2(kInf, -kInf);
  std::vector<Vec2> finite_x;
  std::vector<Index> finite_index;
  for (Index i = 0; i < Index(x.size()); ++i)
    if (finite(x[i])) {
      finite_x.push_back(x[i]);
      finite_index.push_back(i);
    }
  const Scene scene = repulsion_scene(x, R), finite_scene = repulsion_scene(finite_x, R);
  const std::vector<Vec2> v(x.size(), Vec2::Zero()), fv(finite_x.size(), Vec2::Zero());
  std::vector<Vec2> f_ref(finite_x.size(), Vec2::Zero());
  repulsion::add_forces_all_pairs(finite_scene, ForceState{0.0, finite_x, fv}, 0, Index(finite_x.size()), f_ref.data());
  for (const auto& ex : {Execution{}, Execution::always_parallel()})
    in_arena(2, [&] {
      ForceSystem fs(scene, ex);
      std::vector<Vec2> f(x.size());
      fs.forces(ForceState{0.0, x, v}, f, kRepulsion);
      EXPECT_EQ(f[17], Vec2::Zero());
      EXPECT_EQ(f[230], Vec2::Zero());
      std::vector<Vec2> f_finite;
      for (Index i : finite_index) f_finite.push_back(f[std::size_t(i)]);
      EXPECT_LE(max_abs_diff(f_finite, f_ref), 1e-12 * max_abs(f_ref));
      JacobianBlocks J;
      fs.jacobians(ForceState{0.0, x, v}, J, kRepulsion);
      for (const auto& p : J.pair_ij) EXPECT_TRUE(finite(x[p[0]]) && finite(x[p[1]]));
    });
}

TEST(GridForceSystem, OneAndNoParticle) {
  for (std::size_t n : {std::size_t(0), std::size_t(1)}) {
    const std::vector<Vec2> x(n, Vec2(0.5, 0.5)), v(n, Vec2::Zero());
    const Scene scene = repulsion_scene(x, 0.1);
    ForceSystem fs(scene);
    std::vector<Vec2> f(n, Vec2(1.0, 1.0));
    fs.forces(ForceState{0.0, x, v}, f, kRepulsion);
    for (const Vec2& fi : f) EXPECT_EQ(fi, Vec2::Zero());
    JacobianBlocks J;
    fs.jacobians(ForceState{0.0, x, v}, J, kRepulsion);
    EXPECT_TRUE(J.pair_ij.empty());
    EXPECT_EQ(J.pair_start, std::vector<Index>(n + 1, 0));
    EXPECT_EQ(fs.energy(ForceState{0.0, x, v}).potential[std::size_t(ForceKind::repulsion)], 0.0);
  }
}

// --- GridDeterminism -----------------------------------------------------------------

struct PairEvaluation {
  std::vector<Vec2> f;
  double energy = 0.0;
  JacobianBlocks exact, solver;
};

PairEvaluation evaluate(const Scene& scene, const std::vector<Vec2>& x, int threads, Execution ex) {
  PairEvaluation e;
  const std::vector<Vec2> v(x.size(), Vec2::Zero());
  const ForceState s{0.0, x, v};
  e.f.resize(x.size());
  in_arena(threads, [&] {
    ForceSystem fs(scene, ex);
    fs.forces(s, e.f, kRepulsion);
    e.energy = fs.energy(s).potential[std::size_t(ForceKind::repulsion)];
    fs.jacobians(s, e.exact, kRepulsion, JacobianMode::exact);
    fs.jacobians(s, e.solver, kRepulsion, JacobianMode::solver);
  });
  return e;
}

template <class T>
bool bit_identical(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

void expect_bit_identical(const PairEvaluation& a, const PairEvaluation& b, const std::string& what) {
  EXPECT_TRUE(bit_identical(a.f, b.f)) << what << ": forces";
  EXPECT_EQ(std::memcmp(&a.energy, &b.energy, sizeof(double)), 0) << what << ": energy";
  for (const auto& [ja, jb, m] :
       {std::tuple{&a.exact, &b.exact, "exact"}, std::tuple{&a.solver, &b.solver, "solver"}}) {
    EXPECT_TRUE(bit_identical(ja->pair_ij, jb->pair_ij)) << what << " " << m << ": pair_ij";
    EXPECT_TRUE(bit_identical(ja->pair_K, jb->pair_K)) << what << " " << m << ": pair_K";
    EXPECT_TRUE(bit_identical(ja->pair_start, jb->pair_start)) << what << " " << m << ": pair_start";
    EXPECT_TRUE(bit_identical(ja->pair_entry, jb->pair_entry)) << what << " " << m << ": pair_entry";
  }
}

TEST(GridDeterminism, ForcesAndJacobiansBitIdenticalInArenasOfOneAndTwo) {
  const Scene scene = make_gas(5000);
  const double R = scene.params.repulsion_radius;
  // Perturbed, with 200 particles pulled into a tight clump (crowded cells).
  std::vector<Vec2> x = scene.particles.x;
  std::mt19937_64 g(111);
  std::normal_distribution<double> normal(0.0, 0.2 * R);
  for (std::size_t i = 0; i < x.size(); ++i) x[i] += Vec2(uni(g, -0.1, 0.1), uni(g, -0.1, 0.1)) * R;
  for (std::size_t i = 0; i < x.size(); i += 25) x[i] = Vec2(0.1, -0.2) + Vec2(normal(g), normal(g));

  const PairEvaluation one = evaluate(scene, x, 1, Execution::always_parallel());
  const PairEvaluation two = evaluate(scene, x, 2, Execution::always_parallel());
  const PairEvaluation serial = evaluate(scene, x, 2, Execution{});
  ASSERT_GT(one.exact.pair_ij.size(), 5000u * 5u);  // not vacuous
  EXPECT_GT(max_abs(one.f), 0.0);
  expect_bit_identical(one, two, "always_parallel, 1 vs 2 threads");
  expect_bit_identical(one, serial, "always_parallel vs Execution{} (serial)");
}

// --- GridTooManyPairs ----------------------------------------------------------------

TEST(GridTooManyPairs, DenseSceneThrowsQuickly) {
  // 200000 particles on one point: a sweep would examine 4e10 candidate pairs. The
  // guard is known once the cells are counted, so the throw must come at once (a
  // build of 200000 particles takes milliseconds). Two threads, as a user's machine
  // would run it, with both awake when the call starts; how the threads' work
  // interleaves varies from run to run, so the call is timed a few times, with
  // both executions, and must be quick every time.
  constexpr std::size_t n = 200000;
  const std::vector<Vec2> x(n, Vec2(0.1, 0.2)), v(n, Vec2::Zero());
  const Scene scene = repulsion_scene(x, 0.05);
  std::vector<Vec2> f(n);
  const ForceState s{0.0, x, v};
  in_arena(2, [&] {
    for (int attempt = 0; attempt < 6; ++attempt) {
      const Execution ex = attempt % 2 ? Execution::always_parallel() : Execution{};
      const std::string what =
          std::string(attempt % 2 ? "always_parallel" : "Execution{}") + ", attempt " + std::to_string(attempt / 2 + 1);
      ForceSystem fs(scene, ex);
      keep_threads_busy(0.02);  // both threads awake, as after any parallel stage of a step
      const auto t0 = std::chrono::steady_clock::now();
      std::string message;
      try {
        fs.forces(s, f);  // the active kinds: the repulsion is on
        ADD_FAILURE() << what << ": forces did not throw TooManyPairs";
      } catch (const TooManyPairs& e) {
        message = e.what();
      }
      const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      EXPECT_NE(message.find("repulsion_radius"), std::string::npos) << message;
      EXPECT_EQ(fs.grid().candidate_pairs(), std::int64_t(n) * std::int64_t(n));
      if (seconds >= 1.0) {
        ADD_FAILURE() << what << ": TooManyPairs took " << seconds
                      << " s to come; it should be thrown before any quadratic work is done";
        break;  // once is enough
      }
    }
  });
}

TEST(GridTooManyPairs, EveryEntryPointThrows) {
  // 6000 on one point: 3.6e7 candidates, above the limit, small enough to be quick.
  constexpr std::size_t n = 6000;
  const std::vector<Vec2> x(n, Vec2(-0.5, 0.5)), v(n, Vec2::Zero());
  const Scene scene = repulsion_scene(x, 0.05);
  const ForceState s{0.0, x, v};
  for (const auto& ex : {Execution{}, Execution::always_parallel()})
    in_arena(2, [&] {
      ForceSystem fs(scene, ex);
      std::vector<Vec2> f(n);
      JacobianBlocks J;
      EXPECT_THROW(fs.forces(s, f), TooManyPairs);
      EXPECT_THROW(fs.forces(s, f, kRepulsion), TooManyPairs);
      EXPECT_THROW(fs.jacobians(s, J), TooManyPairs);
      EXPECT_THROW(fs.jacobians(s, J, kRepulsion, JacobianMode::solver), TooManyPairs);
      EXPECT_THROW((void)fs.energy(s), TooManyPairs);
      // Without the repulsion nothing is swept.
      EXPECT_NO_THROW(fs.forces(s, f, ForceMask::all().without(ForceKind::repulsion)));
      EXPECT_NO_THROW(fs.jacobians(s, J, ForceMask::all().without(ForceKind::repulsion)));
    });
}

TEST(GridTooManyPairs, LimitIsMaxCandidatePairs) {
  // All on one point, a full sweep examines n^2 candidates: n = 4160 is at the limit
  // 128 n + 2^24, n = 4161 above it.
  for (Index n : {Index(4160), Index(4161)}) {
    const std::int64_t n2 = std::int64_t(n) * n;
    const bool over = n2 > max_candidate_pairs(n);
    EXPECT_EQ(over, n == 4161) << n;
    const std::vector<Vec2> x(std::size_t(n), Vec2(-0.3, 0.4)), v(std::size_t(n), Vec2::Zero());
    const Scene scene = repulsion_scene(x, 0.05);
    ForceSystem fs(scene);
    std::vector<Vec2> f(std::size_t(n), Vec2(1.0, 1.0));
    if (over) {
      EXPECT_THROW(fs.forces(ForceState{0.0, x, v}, f, kRepulsion), TooManyPairs);
    } else {
      EXPECT_NO_THROW(fs.forces(ForceState{0.0, x, v}, f, kRepulsion));
      EXPECT_EQ(max_abs(f), 0.0);
    }
    EXPECT_EQ(fs.grid().candidate_pairs(), n2);
  }
}

TEST(GridTooManyPairs, FewCoincidentParticlesGiveZeroForces) {
  const std::vector<Vec2> x(50, Vec2(0.1, 0.2));
  const Scene scene = repulsion_scene(x, 0.05);
  for (const auto& ex : {Execution{}, Execution::always_parallel()})
    in_arena(2, [&] {
      ForceSystem fs(scene, ex);
      const std::vector<Vec2> v(x.size(), Vec2::Zero());
      std::vector<Vec2> f(x.size(), Vec2(1.0, 1.0));
      EXPECT_NO_THROW(fs.forces(ForceState{0.0, x, v}, f));
      for (const Vec2& fi : f) EXPECT_EQ(fi, Vec2::Zero());
      JacobianBlocks J;
      fs.jacobians(ForceState{0.0, x, v}, J, kRepulsion);
      EXPECT_EQ(J.pair_ij.size(), 50u * 49u / 2u);
      for (const Mat2& K : J.pair_K) EXPECT_EQ(K, Mat2::Zero());
      check_against_oracle(fs, x, "50 on one point");
    });
}

// --- GridCountsToStarts --------------------------------------------------------------

template <class Int>
void check_counts_to_starts(std::size_t size, std::uint64_t seed) {
  std::mt19937_64 g(seed);
  std::vector<Int> counts(size, 0);
  for (std::size_t k = 1; k < size; ++k) counts[k] = Int(g() % 50);
  std::vector<Int> want(size, 0);
  for (std::size_t k = 1; k < size; ++k) want[k] = want[k - 1] + counts[k];
  const Execution serial_always{4096, std::size_t(1) << 30};
  for (const auto& ex : {Execution{}, Execution::always_parallel(), serial_always}) {
    std::vector<Int> v = counts;
    in_arena(2, [&] { detail::counts_to_starts(ex, v); });
    EXPECT_EQ(v, want) << "size " << size << ", serial_below " << ex.serial_below;
  }
}

TEST(GridCountsToStarts, SerialAndParallelPathsGiveExclusivePrefixSum) {
  // The parallel path runs from 2 * 2^14 entries and above serial_below; sizes
  // around that, non-multiples of the block, and large.
  for (std::size_t size :
       {std::size_t(0), std::size_t(1), std::size_t(2), std::size_t(1000), std::size_t(32767), std::size_t(32768),
        std::size_t(32769), std::size_t(3 * 16384 + 1), std::size_t(100000), std::size_t(100001)}) {
    check_counts_to_starts<Index>(size, size);
    check_counts_to_starts<std::int64_t>(size, size + 1);
  }
}

}  // namespace
