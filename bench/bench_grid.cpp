// Fixed-radius neighbour search for the repulsion on the gas preset: psys's
// UniformGrid against the all-pairs oracle and a nanoflann k-d tree.
//
//   BM_GridBuild       UniformGrid::build (the parallel counting sort)
//   BM_GridPairs       build + a sweep counting every particle's neighbours
//   BM_GridForce       ForceSystem::forces with the repulsion only, its neighbour
//                      list valid (the positions do not move): the displacement
//                      check and the force sweep over the list
//   BM_ListBuild       the same with the list invalidated first: a rebuild (grid at
//                      R (1 + skin), the pairs) and the sweep
//   BM_ListAmortised   the engine's repulsion with a rebuild every
//                      --psys_lifetime evaluations (default 4, about what gas 100k
//                      lists last in a run, 3.2-3.9 steps, bench/results/README.md):
//                      the headline number
//   BM_GridSweepForce  no list: grid build at R and a half
//                      sweep of the cells at every evaluation (add_forces_grid)
//   BM_SqrtDivLimit    the compute floor: one square root and one division per
//                      item, vectorised as the pair loop is, over arrays in L1
//   BM_AllPairsForce   repulsion::add_forces_all_pairs, O(n^2): n <= 10000 only
//   BM_NanoflannBuild  KDTreeSingleIndexAdaptor::buildIndex (serial in nanoflann 1.4)
//   BM_NanoflannForce  build + one radiusSearch per particle (tbb::parallel_for),
//                      summing repulsion::force over the hits: what a nanoflann
//                      user would write each step
//
// Positions: make_gas(n), whose repulsion_radius R gives each particle ~15
// neighbours. Counters: items_per_second in particles, pairs_per_second in
// unordered pairs closer than R, neighbours = the mean per particle. The list
// benchmarks add listed_pairs (per particle, within R (1 + skin) at the build),
// lanes (per particle: 16 per listed cluster pair, what the force loop computes)
// and tsc_per_pair / tsc_per_listed_pair / tsc_per_lane: TSC ticks (2.096 GHz
// here, constant rate; the VM has no cycle counter) times threads, per pair
// within R / per listed pair / per lane, per evaluation; BM_SqrtDivLimit's
// tsc_per_item is the floor to compare a lane with.
//
// Every benchmark runs at 1 and 2 threads in a tbb::task_arena of that many
// threads. The engine's stages run serially below Execution::serial_below = 16384
// items: particles for the grid, pairs for the force sweeps and the list's
// candidate test (detail::for_cost): at 10k the sweeps split, the particle stages
// do not.
// Times are wall-clock (real_time); cpu_time is the whole process's.
//
// Before any benchmark, the forces of the grid, nanoflann and all-pairs paths are
// compared at n = 10000: beyond 1e-9 (max |diff| / max |f|), or if the searches
// find different pairs, the program prints why and exits 1 (so does the smoke test).
//
// Extra flags (mixed freely with the --benchmark_* ones):
//   --psys_sizes=1000,10000,100000,1000000   gas particle counts
//   --psys_threads=1,2                       thread counts
//   --psys_pin                               pin arena slot i to the i-th allowed CPU
//                                            (the engine's ThreadPinning)
//   --psys_leaf=20                           nanoflann leaf_max_size
//   --psys_lifetime=4                        BM_ListAmortised's evaluations per list
// Run: build/release/bench/psys_bench_grid --benchmark_filter=n:100000
#include <benchmark/benchmark.h>

#include "bench_arena.hpp"
#include "bench_flags.hpp"

#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/task_arena.h>
#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstdio>
#include <map>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include <x86intrin.h>

#ifdef PSYS_HAVE_NANOFLANN
#include <nanoflann.hpp>
#endif

#include "forces/neighbour_list.hpp"  // internal: the list the forces run over
#include "forces/repulsion.hpp"       // internal: the kernels and the all-pairs oracle
#include "parallel.hpp"               // internal: the engine's for_ranges
#include "psys/forces.hpp"
#include "psys/grid.hpp"
#include "psys/presets.hpp"
#include "thread_pinning.hpp"  // internal: the engine's arena pinning

namespace {

using namespace psys;

constexpr Index kVerifyParticles = 10000;
constexpr double kVerifyTolerance = 1e-9;
constexpr Index kMaxAllPairs = 10000;  // beyond this one all-pairs evaluation takes seconds
// Particles per task of the nanoflann and all-pairs loops: a radius query costs
// 0.2-0.5 us and an all-pairs row ~n ns, so even n = 1000 is worth splitting.
constexpr std::size_t kQueryGrain = 256;
constexpr Index kAllPairsGrain = 64;

std::vector<std::int64_t> g_sizes = {1000, 10000, 100000, 1000000};
std::vector<std::int64_t> g_threads = {1, 2};
bool g_pin = false;
// Leaf size 20 rather than nanoflann's default 10: measured at every size (1
// thread), 20 builds 15-45% faster and queries as fast, so BM_NanoflannForce is
// 2-5% faster.
std::size_t g_leaf = 20;
int g_lifetime = 4;

// make_gas(n), built once per size (a million particles take a while).
const Scene& gas(Index n) {
  static std::map<Index, std::unique_ptr<Scene>> cache;
  auto& s = cache[n];
  if (!s) s = std::make_unique<Scene>(make_gas(n));
  return *s;
}

ForceState at_rest(const Scene& s) { return ForceState{0.0, s.particles.x, s.particles.v}; }

// Ordered neighbour pairs (each unordered pair twice) over a built grid.
std::int64_t count_neighbours(const Execution& ex, const UniformGrid& grid) {
  std::atomic<std::int64_t> total{0};
  detail::for_ranges(ex, std::size_t(grid.particles()), [&](std::size_t b, std::size_t e) {
    std::int64_t count = 0;
    for (std::size_t k = b; k < e; ++k) grid.for_each_neighbour(Index(k), [&](Index, const Vec2&, double) { ++count; });
    total.fetch_add(count, std::memory_order_relaxed);
  });
  return total.load();
}

// The gas's ordered neighbour pairs, for the counters of the benchmarks that do not
// count them themselves.
std::int64_t gas_neighbours(Index n) {
  static std::map<Index, std::int64_t> cache;
  auto it = cache.find(n);
  if (it == cache.end()) {
    const Scene& s = gas(n);
    UniformGrid grid;
    grid.build(Execution{}, s.particles.x, s.params.repulsion_radius);
    it = cache.emplace(n, count_neighbours(Execution{}, grid)).first;
  }
  return it->second;
}

void set_counters(benchmark::State& state, Index n, std::int64_t neighbours) {
  state.SetItemsProcessed(std::int64_t(state.iterations()) * n);
  state.counters["pairs_per_second"] =
      benchmark::Counter(double(neighbours) / 2.0, benchmark::Counter::kIsIterationInvariantRate);
  state.counters["neighbours"] = double(neighbours) / double(n);
}

// f = the repulsion, all pairs, in parallel over particle ranges.
void all_pairs_forces(const Scene& s, std::span<Vec2> f) {
  tbb::parallel_for(tbb::blocked_range<Index>(0, s.particles.size(), kAllPairsGrain),
                    [&](const tbb::blocked_range<Index>& r) {
                      for (Index i = r.begin(); i < r.end(); ++i) f[std::size_t(i)].setZero();
                      repulsion::add_forces_all_pairs(s, at_rest(s), r.begin(), r.end(), f.data());
                    });
}

#ifdef PSYS_HAVE_NANOFLANN
// nanoflann's dataset interface over the positions.
struct PointCloud {
  std::span<const Vec2> x;
  std::size_t kdtree_get_point_count() const { return x.size(); }
  double kdtree_get_pt(std::size_t i, std::size_t dim) const { return x[i][Eigen::Index(dim)]; }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const {
    return false;  // let nanoflann compute it
  }
};
using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, PointCloud>, PointCloud, 2>;

// The k-d tree way to the repulsion: the index is kept and rebuilt each step
// (buildIndex, as nanoflann documents for moved points), then one radius query per
// particle. Hits unsorted: the force sum does not need them in distance order.
class NanoflannRepulsion {
 public:
  NanoflannRepulsion(std::span<const Vec2> x, std::size_t leaf)
      : cloud_{x},
        tree_(2, cloud_,
              nanoflann::KDTreeSingleIndexAdaptorParams(
                  leaf, nanoflann::KDTreeSingleIndexAdaptorFlags::SkipInitialBuildIndex)) {}

  void build() { tree_.buildIndex(); }

  // f = the repulsion from the last build; returns the unordered pairs found.
  std::int64_t forces(double C, double R, std::span<Vec2> f) const {
    const std::span<const Vec2> x = cloud_.x;
    const nanoflann::SearchParams unsorted(32, 0.0f, false);
    std::atomic<std::int64_t> found{0};
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, x.size(), kQueryGrain),
                      [&](const tbb::blocked_range<std::size_t>& r) {
                        std::vector<std::pair<std::uint32_t, double>> hits;  // reused by the whole range
                        hits.reserve(64);
                        std::int64_t count = 0;
                        for (std::size_t i = r.begin(); i < r.end(); ++i) {
                          tree_.radiusSearch(x[i].data(), R * R, hits, unsorted);  // L2_Simple: squared radius
                          Vec2 fi = Vec2::Zero();
                          for (const auto& hit : hits) {
                            if (hit.first == i) continue;
                            fi += repulsion::force(x[i] - x[hit.first], C, R);
                            ++count;
                          }
                          f[i] = fi;
                        }
                        found.fetch_add(count, std::memory_order_relaxed);
                      });
    return found.load() / 2;
  }

 private:
  PointCloud cloud_;  // before tree_, which keeps a reference to it
  KdTree tree_;
};
#endif

// ---------------------------------------------------------------------------------
// Args: n, threads.

void BM_GridBuild(benchmark::State& state) {
  const Index n = Index(state.range(0));
  const Scene& s = gas(n);
  UniformGrid grid;
  bench::Arena(int(state.range(1)), g_pin).run([&] {
    grid.build(Execution{}, s.particles.x, s.params.repulsion_radius);  // buffers grown outside timing
    for (auto _ : state) {
      grid.build(Execution{}, s.particles.x, s.params.repulsion_radius);
      benchmark::DoNotOptimize(grid.order().data());
    }
  });
  state.SetItemsProcessed(std::int64_t(state.iterations()) * n);
}

void BM_GridPairs(benchmark::State& state) {
  const Index n = Index(state.range(0));
  const Scene& s = gas(n);
  UniformGrid grid;
  std::int64_t neighbours = 0;
  bench::Arena(int(state.range(1)), g_pin).run([&] {
    grid.build(Execution{}, s.particles.x, s.params.repulsion_radius);
    for (auto _ : state) {
      grid.build(Execution{}, s.particles.x, s.params.repulsion_radius);
      neighbours = count_neighbours(Execution{}, grid);
      benchmark::DoNotOptimize(neighbours);
    }
  });
  set_counters(state, n, neighbours);
}

// TSC ticks per pair (within R) and per listed pair, per evaluation, over all threads.
void set_tsc_counters(benchmark::State& state, std::uint64_t ticks, Index n, const ForceSystem& fs) {
  const double per_eval = double(ticks) * double(state.range(1)) / double(state.iterations());
  const double pairs = double(gas_neighbours(n)) / 2.0;
  const double lanes = double(fs.neighbour_list().lanes()), listed = double(fs.neighbour_list().pairs());
  state.counters["tsc_per_pair"] = per_eval / pairs;
  state.counters["tsc_per_listed_pair"] = per_eval / listed;
  state.counters["tsc_per_lane"] = per_eval / lanes;
  state.counters["listed_pairs"] = listed / double(n);
  state.counters["lanes"] = lanes / double(n);
}

// The repulsion's forces through ForceSystem on gas(n), timed in TSC ticks too;
// before_each(k) runs ahead of the k-th timed evaluation (k from 1). The list is
// built once outside timing.
template <class BeforeEach>
void time_list_forces(benchmark::State& state, BeforeEach&& before_each) {
  const Index n = Index(state.range(0));
  const Scene& s = gas(n);
  ForceSystem fs(s);
  std::vector<Vec2> f(static_cast<std::size_t>(n));
  std::uint64_t ticks = 0;
  bench::Arena(int(state.range(1)), g_pin).run([&] {
    fs.forces(at_rest(s), f, ForceMask::only(ForceKind::repulsion));
    std::int64_t k = 0;
    const std::uint64_t t0 = __rdtsc();
    for (auto _ : state) {
      before_each(fs, ++k);
      fs.forces(at_rest(s), f, ForceMask::only(ForceKind::repulsion));
      benchmark::DoNotOptimize(f.data());
    }
    ticks = __rdtsc() - t0;
  });
  set_counters(state, n, gas_neighbours(n));
  set_tsc_counters(state, ticks, n, fs);
}

// The list as built: check + force.
void BM_GridForce(benchmark::State& state) {
  time_list_forces(state, [](ForceSystem&, std::int64_t) {});
}

// A rebuild before every evaluation.
void BM_ListBuild(benchmark::State& state) {
  time_list_forces(state, [](ForceSystem& fs, std::int64_t) { fs.invalidate_neighbour_list(); });
}

// A rebuild every g_lifetime evaluations.
void BM_ListAmortised(benchmark::State& state) {
  time_list_forces(state, [](ForceSystem& fs, std::int64_t k) {
    if (k % g_lifetime == 0) fs.invalidate_neighbour_list();
  });
  state.counters["lifetime"] = g_lifetime;
}

void BM_GridSweepForce(benchmark::State& state) {
  const Index n = Index(state.range(0));
  const Scene& s = gas(n);
  UniformGrid grid;
  std::vector<Vec2> f(static_cast<std::size_t>(n)), fs;
  bench::Arena(int(state.range(1)), g_pin).run([&] {
    const Execution ex{};
    auto once = [&] {
      grid.build(ex, s.particles.x, s.params.repulsion_radius);
      detail::for_ranges(ex, f.size(), [&](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) f[i].setZero();
      });
      repulsion::add_forces_grid(ex, s, grid, fs, f.data());
    };
    once();
    for (auto _ : state) {
      once();
      benchmark::DoNotOptimize(f.data());
    }
  });
  set_counters(state, n, gas_neighbours(n));
}

// The arithmetic the pair loop cannot avoid, one square root and one division per
// item, in the same clones as the pair loop (repulsion.cpp), over 2048 items that
// stay in L1.
__attribute__((target_clones("avx512f", "avx2", "default"))) void sqrt_div(const double* __restrict a,
                                                                           double* __restrict out, int count) {
  for (int q = 0; q < count; ++q) out[q] = 1.0 / (std::sqrt(a[q]) + 1.0);
}

void BM_SqrtDivLimit(benchmark::State& state) {
  constexpr int kItems = 2048;
  std::vector<double> a(kItems), out(kItems);
  for (int q = 0; q < kItems; ++q) a[std::size_t(q)] = 1.0 + 1e-3 * q;
  const std::uint64_t t0 = __rdtsc();
  for (auto _ : state) {
    sqrt_div(a.data(), out.data(), kItems);
    benchmark::DoNotOptimize(out.data());
    benchmark::ClobberMemory();
  }
  const std::uint64_t ticks = __rdtsc() - t0;
  state.counters["tsc_per_item"] = double(ticks) / (double(state.iterations()) * kItems);
  state.SetItemsProcessed(std::int64_t(state.iterations()) * kItems);
}

void BM_AllPairsForce(benchmark::State& state) {
  const Index n = Index(state.range(0));
  const Scene& s = gas(n);
  std::vector<Vec2> f(static_cast<std::size_t>(n));
  bench::Arena(int(state.range(1)), g_pin).run([&] {
    for (auto _ : state) {
      all_pairs_forces(s, f);
      benchmark::DoNotOptimize(f.data());
    }
  });
  set_counters(state, n, gas_neighbours(n));
}

#ifdef PSYS_HAVE_NANOFLANN
void BM_NanoflannBuild(benchmark::State& state) {
  const Index n = Index(state.range(0));
  const Scene& s = gas(n);
  NanoflannRepulsion nf(s.particles.x, g_leaf);
  bench::Arena(int(state.range(1)), g_pin).run([&] {
    for (auto _ : state) nf.build();
  });
  state.SetItemsProcessed(std::int64_t(state.iterations()) * n);
}

void BM_NanoflannForce(benchmark::State& state) {
  const Index n = Index(state.range(0));
  const Scene& s = gas(n);
  NanoflannRepulsion nf(s.particles.x, g_leaf);
  std::vector<Vec2> f(static_cast<std::size_t>(n));
  std::int64_t pairs = 0;
  bench::Arena(int(state.range(1)), g_pin).run([&] {
    for (auto _ : state) {
      nf.build();
      pairs = nf.forces(s.params.repulsion_strength, s.params.repulsion_radius, f);
      benchmark::DoNotOptimize(f.data());
    }
  });
  set_counters(state, n, 2 * pairs);
}
#endif

// ---------------------------------------------------------------------------------
// The start-up check: the three paths give the same forces and find the same pairs.

double max_norm(std::span<const Vec2> v) {
  double m = 0.0;
  for (const Vec2& a : v) m = std::max(m, a.norm());
  return m;
}
double max_diff(std::span<const Vec2> a, std::span<const Vec2> b) {
  double m = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) m = std::max(m, (a[i] - b[i]).norm());
  return m;
}

// Unordered pairs closer than R by brute force (the oracle's own test, r2 < R^2).
std::int64_t all_pairs_count(const Scene& s) {
  const auto& x = s.particles.x;
  const double R2 = s.params.repulsion_radius * s.params.repulsion_radius;
  std::atomic<std::int64_t> total{0};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, x.size(), std::size_t(kAllPairsGrain)),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      std::int64_t count = 0;
                      for (std::size_t i = r.begin(); i < r.end(); ++i)
                        for (std::size_t j = i + 1; j < x.size(); ++j) count += (x[i] - x[j]).squaredNorm() < R2;
                      total.fetch_add(count, std::memory_order_relaxed);
                    });
  return total.load();
}

// Prints the comparison to stderr (stdout may be JSON); false on a mismatch.
bool verify(std::string& summary) {
  const Scene& s = gas(kVerifyParticles);
  const std::size_t n = s.particles.x.size();
  std::vector<Vec2> f_grid(n), f_all(n);
  std::int64_t pairs_grid = 0, pairs_all = 0;
  bool ok = true;
  char line[256];
  const int threads = int(*std::max_element(g_threads.begin(), g_threads.end()));
  bench::Arena(threads, g_pin).run([&] {
    ForceSystem fs(s);
    fs.forces(at_rest(s), f_grid, ForceMask::only(ForceKind::repulsion));
    UniformGrid grid;  // fs.grid() is the list's, at R (1 + skin)
    grid.build(Execution{}, s.particles.x, s.params.repulsion_radius);
    pairs_grid = count_neighbours(Execution{}, grid) / 2;
    all_pairs_forces(s, f_all);
    pairs_all = all_pairs_count(s);
  });
  const double scale = max_norm(f_all);
  const double grid_diff = max_diff(f_grid, f_all) / scale;
  ok = ok && grid_diff <= kVerifyTolerance && pairs_grid == pairs_all;
  std::snprintf(line, sizeof line, "grid %.3g (%lld pairs)", grid_diff, static_cast<long long>(pairs_grid));
  summary = line;
#ifdef PSYS_HAVE_NANOFLANN
  std::vector<Vec2> f_nf(n);
  std::int64_t pairs_nf = 0;
  bench::Arena(threads, g_pin).run([&] {
    NanoflannRepulsion nf(s.particles.x, g_leaf);
    nf.build();
    pairs_nf = nf.forces(s.params.repulsion_strength, s.params.repulsion_radius, f_nf);
  });
  const double nf_diff = max_diff(f_nf, f_all) / scale;
  ok = ok && nf_diff <= kVerifyTolerance && pairs_nf == pairs_all;
  std::snprintf(line, sizeof line, ", nanoflann %.3g (%lld pairs)", nf_diff, static_cast<long long>(pairs_nf));
  summary += line;
#endif
  std::snprintf(line, sizeof line, " vs all-pairs (%lld pairs), max |f| %.6g, n=%d, %d threads",
                static_cast<long long>(pairs_all), scale, int(n), threads);
  summary += line;
  std::fprintf(stderr, "%s: max |f - f_all_pairs| / max |f_all_pairs|: %s (tolerance %g)\n",
               ok ? "verify ok" : "VERIFY FAILED", summary.c_str(), kVerifyTolerance);
  return ok;
}

// ---------------------------------------------------------------------------------

void register_all() {
  using Fn = void (*)(benchmark::State&);
  auto sized = [&](const char* name, Fn fn, std::int64_t max_n) {
    for (std::int64_t n : g_sizes) {
      if (n > max_n) continue;
      for (std::int64_t t : g_threads)
        benchmark::RegisterBenchmark(name, fn)
            ->Args({n, t})
            ->ArgNames({"n", "threads"})
            ->Unit(benchmark::kMicrosecond)
            ->UseRealTime()
            ->MeasureProcessCPUTime();
    }
  };
  constexpr std::int64_t kAny = INT64_MAX;
  sized("BM_GridBuild", BM_GridBuild, kAny);
  sized("BM_GridPairs", BM_GridPairs, kAny);
  sized("BM_GridForce", BM_GridForce, kAny);
  sized("BM_ListBuild", BM_ListBuild, kAny);
  sized("BM_ListAmortised", BM_ListAmortised, kAny);
  sized("BM_GridSweepForce", BM_GridSweepForce, kAny);
  sized("BM_AllPairsForce", BM_AllPairsForce, kMaxAllPairs);
  benchmark::RegisterBenchmark("BM_SqrtDivLimit", BM_SqrtDivLimit)->Unit(benchmark::kNanosecond);
#ifdef PSYS_HAVE_NANOFLANN
  sized("BM_NanoflannBuild", BM_NanoflannBuild, kAny);
  sized("BM_NanoflannForce", BM_NanoflannForce, kAny);
#endif
}

}  // namespace

int main(int argc, char** argv) {
  const bool flags_ok = psys::bench::initialize(argc, argv, g_sizes, g_threads, g_pin, [](std::string_view a) {
    if (auto l = psys::bench::flag_value(a, "--psys_leaf=")) {
      g_leaf = std::size_t(std::stoull(std::string(*l)));
      return true;
    }
    if (auto l = psys::bench::flag_value(a, "--psys_lifetime=")) {
      g_lifetime = std::max(1, std::stoi(std::string(*l)));
      return true;
    }
    return false;
  });
  if (!flags_ok) return 1;

  std::string summary;
  if (!verify(summary)) return 1;
  register_all();
  benchmark::AddCustomContext("psys_verify", summary);
  benchmark::AddCustomContext("psys_pinning", g_pin ? "on (arena slot i -> i-th allowed CPU)" : "off");
  benchmark::AddCustomContext("psys_cpus", std::to_string(std::thread::hardware_concurrency()));
#ifdef PSYS_HAVE_NANOFLANN
  benchmark::AddCustomContext("psys_nanoflann", std::to_string(NANOFLANN_VERSION >> 8) + "." +
                                                    std::to_string((NANOFLANN_VERSION >> 4) & 0xf) + "." +
                                                    std::to_string(NANOFLANN_VERSION & 0xf) + ", leaf_max_size " +
                                                    std::to_string(g_leaf));
#else
  benchmark::AddCustomContext("psys_nanoflann", "not found: no nanoflann baselines");
#endif
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
