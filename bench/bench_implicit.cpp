// The implicit Euler step's linear algebra on the jelly preset, against two Eigen
// baselines, with a STREAM-style triad for the machine's memory bandwidth.
//
//   psys:      assembly (solver Jacobians + SystemMatrix::assemble, and assemble
//              alone), SpMV, one block-Jacobi PCG iteration, the whole step
//              (Simulation::step), with the engine's phase timers as ms_<phase> counters.
//   Eigen (a): "straightforward": every step, triplets of M - h D - h^2 K from the
//              same psys solver blocks, setFromTriplets into a RowMajor
//              SparseMatrix, Eigen::ConjugateGradient<..., Lower|Upper> with its
//              default diagonal preconditioner, OpenMP SpMV.
//   Eigen (b): "careful": the pattern built once, values refilled each step with
//              coeffRef, the same CG.
// Both baselines use psys's ForceSystem for forces, Jacobian blocks and K v (in a
// task arena of the same thread count), the same right-hand side h (f0 + h K v0)
// (penalty plane contacts linearised at x0 + h v0, as ImplicitEuler::step does),
// the same relative tolerance (scene cg_tolerance) and iteration cap, and warm
// start from the previous dv, so only the linear algebra differs. BM_Verify checks
// once per size, outside timing, that all three solve the same system to the
// tolerance (and that this file's copy of the step is bit-identical to
// Simulation::step).
//
// The state: make_jelly(n) after 20 implicit steps (falling, moving). Whole-step
// benchmarks let the state evolve and restart from that state every 40 steps.
//
// Every parallel benchmark runs at 1 and 2 threads: psys in a tbb::task_arena of
// that many threads (Simulation: SimulationOptions::threads), Eigen with
// Eigen::setNbThreads. Times are wall-clock (real_time); cpu_time is the whole
// process's CPU time, so cpu/real ~ 2 means both threads were busy.
//
// Extra flags (before the --benchmark_* ones or mixed with them):
//   --psys_sizes=1000,10000,50000,200000   jelly particle counts
//   --psys_threads=1,2                     thread counts
//   --psys_triad_mib=64                    size of each triad array
//   --psys_pin                             pin threads to CPUs (TBB slot i and OpenMP
//                                          thread i on CPU i mod #CPUs)
// Run: build/release/bench/psys_bench_implicit --benchmark_filter=n:50000
#include <benchmark/benchmark.h>

#include <omp.h>
#include <pthread.h>
#include <sched.h>
#include "bench_flags.hpp"

#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/partitioner.h>
#include <oneapi/tbb/task_arena.h>
#include <oneapi/tbb/task_scheduler_observer.h>
#include <Eigen/IterativeLinearSolvers>
#include <Eigen/SparseCore>
#include <algorithm>
#include <atomic>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "psys/implicit.hpp"
#include "psys/presets.hpp"
#include "psys/simulation.hpp"

namespace {

using namespace psys;
using SpMat = Eigen::SparseMatrix<double, Eigen::RowMajor>;
using EigenCg = Eigen::ConjugateGradient<SpMat, Eigen::Lower | Eigen::Upper>;  // DiagonalPreconditioner
using Clock = std::chrono::steady_clock;

constexpr int kPrepSteps = 20;     // implicit steps from the initial state to the benchmarked one
constexpr int kRestartEvery = 40;  // whole-step benchmarks go back to the prepared state this often
constexpr int kCgIterations = 50;  // iterations of the fixed-count solves

std::vector<std::int64_t> g_sizes = {1000, 10000, 50000, 200000};
std::vector<std::int64_t> g_threads = {1, 2};
std::size_t g_triad_mib = 64;
bool g_pin = false;
int g_cpus = 1;
bool g_verify_failed = false;

double seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

// ---------------------------------------------------------------------------------
// Thread pinning (--psys_pin). An affinity mask is a property of the OS thread, so
// once TBB's workers and OpenMP's threads are pinned they stay pinned in every
// arena and parallel region, including Simulation's own arena.

thread_local bool t_pinned = false;

void pin_current_thread(int cpu) {
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  if (pthread_setaffinity_np(pthread_self(), sizeof set, &set) == 0) t_pinned = true;
}

class PinObserver final : public tbb::task_scheduler_observer {
 public:
  explicit PinObserver(tbb::task_arena& a) : tbb::task_scheduler_observer(a) { observe(true); }
  ~PinObserver() override { observe(false); }
  void on_scheduler_entry(bool) override {
    if (!t_pinned) pin_current_thread(tbb::this_task_arena::current_thread_index() % g_cpus);
  }
};

// A task arena of `threads` threads; with --psys_pin, threads entering it are pinned.
class Arena {
 public:
  explicit Arena(int threads) : arena_(threads) {
    arena_.initialize();
    if (g_pin) observer_.emplace(arena_);
  }
  template <class F>
  void run(F&& f) {
    arena_.execute(std::forward<F>(f));
  }

 private:
  tbb::task_arena arena_;
  std::optional<PinObserver> observer_;  // destroyed before the arena
};

// Pins the main thread, every TBB worker and every OpenMP thread once at start-up.
void pin_all_threads() {
  static Arena all(g_cpus);  // kept alive: it keeps TBB's workers (and their masks) alive
  std::atomic<int> arrived{0};
  all.run([&] {
    tbb::parallel_for(0, g_cpus, 1, [&](int) {
      ++arrived;  // wait (at most 1 s) until every thread has taken a task, so each has entered
      const auto t0 = Clock::now();
      while (arrived.load() < g_cpus && seconds(t0, Clock::now()) < 1.0) std::this_thread::yield();
    });
  });
#pragma omp parallel num_threads(g_cpus)
  pin_current_thread(omp_get_thread_num() % g_cpus);
}

// Which CPUs and threads ran a parallel loop (bit masks).
struct Seen {
  std::atomic<std::uint64_t> cpus{0}, threads{0};
  void mark(int thread) {
    cpus.fetch_or(std::uint64_t{1} << (sched_getcpu() & 63), std::memory_order_relaxed);
    threads.fetch_or(std::uint64_t{1} << (thread & 63), std::memory_order_relaxed);
  }
  void report(benchmark::State& state) const {
    state.counters["cpus_seen"] = double(std::popcount(cpus.load()));
    state.counters["threads_seen"] = double(std::popcount(threads.load()));
  }
};

// The engine's split rule (parallel.hpp, which is internal): serial below
// Execution::serial_below items, tbb::parallel_for in grains above.
template <class Fn>
void for_ranges(const Execution& ex, std::size_t n, Fn&& fn) {
  if (n < ex.serial_below) {
    fn(std::size_t{0}, n);
    return;
  }
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, ex.grain),
                    [&](const tbb::blocked_range<std::size_t>& r) { fn(r.begin(), r.end()); });
}

// ---------------------------------------------------------------------------------
// The psys implicit step through the public API: ImplicitEuler::step with its
// defaults (block Jacobi, one linear solve) but warm-started from the previous dv
// like the Eigen baselines, with its phases timed.
// BM_Verify checks that it is bit-identical to Simulation::step.

struct Phases {
  double jacobians = 0, forces = 0, apply = 0, contacts = 0, rhs = 0, build = 0, precond = 0, cg = 0, update = 0;
  std::int64_t cg_iterations = 0, unconverged = 0, steps = 0;
  double total() const { return jacobians + forces + apply + contacts + rhs + build + precond + cg + update; }
};

// The linearisation of ImplicitEuler::step, shared by all three steps: the smooth
// forces and their solver blocks at (x0, v0); penalty plane contacts at the
// predicted position x0 + h v0 (their forces go to the right-hand side, their
// blocks into particle_K). Right-hand side b = h (f0 + h K v0) + h f_c.
struct Linearisation {
  JacobianBlocks J, contact_J;
  std::vector<Vec2> f, Kv, predicted, contact_f;
  bool contacts = false;

  void compute(ForceSystem& fs, const Scene& sc, double t, Phases* ph) {
    const auto& p = sc.particles;
    const std::size_t n = p.x.size();
    const double h = sc.params.time_step;
    const Execution& ex = fs.execution();
    const ForceMask active = active_forces(sc);
    const ForceMask smooth = active.without(ForceKind::plane);
    contacts = active.has(ForceKind::plane);
    f.resize(n);
    Kv.resize(n);
    const ForceState s0{t, p.x, p.v};
    const auto t0 = Clock::now();
    fs.jacobians(s0, J, smooth, JacobianMode::solver);
    const auto t1 = Clock::now();
    fs.forces(s0, f, smooth);
    const auto t2 = Clock::now();
    fs.apply(J, ForceSystem::Part::K, p.v, Kv);
    const auto t3 = Clock::now();
    if (contacts) {
      predicted.resize(n);
      contact_f.resize(n);
      for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) predicted[i] = p.x[i] + h * p.v[i];
      });
      const ForceState sp{t + h, predicted, p.v};
      fs.forces(sp, contact_f, ForceMask::only(ForceKind::plane));
      fs.jacobians(sp, contact_J, ForceMask::only(ForceKind::plane), JacobianMode::solver);
      for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) J.particle_K[i] += contact_J.particle_K[i];
      });
    }
    const auto t4 = Clock::now();
    if (ph) {
      ph->jacobians += seconds(t0, t1);
      ph->forces += seconds(t1, t2);
      ph->apply += seconds(t2, t3);
      ph->contacts += seconds(t3, t4);
    }
  }
  // Row i of the right-hand side, with the engine's arithmetic.
  Vec2 rhs(const Scene& sc, std::size_t i) const {
    if (sc.particles.locked[i]) return Vec2::Zero();
    const double h = sc.params.time_step;
    Vec2 b = Vec2(h * (f[i] + h * Kv[i]));
    if (contacts) b += h * contact_f[i];
    return b;
  }
};

class PsysStepper {
 public:
  PsysStepper(const Scene& s, const std::vector<Vec2>& dv)
      : scene_(s),
        fs_(scene_),
        A_(scene_),
        dv_(dv.empty() ? std::vector<Vec2>(s.particles.x.size(), Vec2::Zero()) : dv) {
    b_.resize(scene_.particles.x.size());
  }

  void step(Phases& ph) {
    auto& p = scene_.particles;
    const std::size_t n = p.x.size();
    const double h = scene_.params.time_step;
    const Execution& ex = fs_.execution();
    lin_.compute(fs_, scene_, double(steps_) * h, &ph);
    const auto t3 = Clock::now();
    for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) b_[i] = lin_.rhs(scene_, i);
    });
    const auto t4 = Clock::now();
    A_.assemble(ex, lin_.J, h);
    const auto t5 = Clock::now();
    const CgStats st = cg_.solve(ex, A_, Preconditioner::block_jacobi, b_, dv_, scene_.params.cg_tolerance,
                                 int(scene_.params.cg_max_iterations));
    const auto t6 = Clock::now();
    for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i)
        if (!p.locked[i]) {
          p.v[i] += dv_[i];
          p.x[i] += h * p.v[i];
        }
    });
    const auto t7 = Clock::now();
    ++steps_;
    ph.rhs += seconds(t3, t4);
    ph.build += seconds(t4, t5);
    ph.cg += seconds(t5, t6);  // includes the block-Jacobi inverses and the initial residual
    ph.update += seconds(t6, t7);
    ph.cg_iterations += st.iterations;
    ph.unconverged += st.converged ? 0 : 1;
    ++ph.steps;
  }

  const Scene& scene() const { return scene_; }
  const std::vector<Vec2>& dv() const { return dv_; }

 private:
  Scene scene_;
  ForceSystem fs_;
  SystemMatrix A_;
  ConjugateGradient cg_;
  Linearisation lin_;
  std::vector<Vec2> b_, dv_;
  std::int64_t steps_ = 0;
};

// ---------------------------------------------------------------------------------
// Prepared states, one per size, shared by all benchmarks.

struct Prepared {
  Scene scene;              // make_jelly(n) after kPrepSteps implicit steps
  std::vector<Vec2> dv;     // the last of those steps' dv: the next step's warm start
  double prep_seconds = 0;  // how long preparing took (2 threads)
};

const Prepared& prepared(Index n) {
  static std::map<Index, std::unique_ptr<Prepared>> cache;
  auto& p = cache[n];
  if (!p) {
    const auto t0 = Clock::now();
    auto stepper = std::make_unique<PsysStepper>(make_jelly(n), std::vector<Vec2>{});
    Phases ph;
    Arena(g_cpus).run([&] {  // the result does not depend on the thread count
      for (int s = 0; s < kPrepSteps; ++s) stepper->step(ph);
    });
    p = std::make_unique<Prepared>(Prepared{stepper->scene(), stepper->dv(), seconds(t0, Clock::now())});
  }
  return *p;
}

// Vec2 arrays as flat Eigen vectors [x0, y0, x1, y1, ...].
Eigen::Map<const Eigen::VectorXd> flat(const std::vector<Vec2>& v) {
  return {v.data()->data(), Eigen::Index(2 * v.size())};
}
Eigen::Map<Eigen::VectorXd> flat(std::vector<Vec2>& v) { return {v.data()->data(), Eigen::Index(2 * v.size())}; }

// ---------------------------------------------------------------------------------
// The Eigen baselines.

// Every scalar entry of A = M - h D - h^2 K from the solver blocks, element by
// element (duplicates summed by the consumer), the way a course framework writes it.
template <class Emit>
void for_each_entry(const Scene& sc, const JacobianBlocks& J, double h, Emit&& emit) {
  const double h2 = h * h;
  auto block = [&](Index r, Index c, const Mat2& B) {
    for (int a = 0; a < 2; ++a)
      for (int b = 0; b < 2; ++b) emit(2 * r + a, 2 * c + b, B(a, b));
  };
  const auto& P = sc.particles;
  for (Index i = 0; i < P.size(); ++i)
    block(i, i,
          P.mass[std::size_t(i)] * Mat2::Identity() - h * J.particle_D[std::size_t(i)] -
              h2 * J.particle_K[std::size_t(i)]);
  for (std::size_t s = 0; s < J.spring_K.size(); ++s) {
    const auto [i, j] = sc.springs.ij[s];
    const Mat2 B = -h2 * J.spring_K[s] - h * J.spring_D[s];
    block(i, i, B);
    block(j, j, B);
    block(i, j, -B);
    block(j, i, -B);
  }
  for (std::size_t t = 0; t < J.triangle_K.size(); ++t) {
    const auto& c = sc.triangles.ijk[t];
    for (std::size_t a = 0; a < 3; ++a)
      for (std::size_t b = 0; b < 3; ++b) block(c[a], c[b], -h2 * J.triangle_K[t][3 * a + b]);
  }
  for (std::size_t d = 0; d < J.drag_K.size(); ++d) {
    const Index i = sc.drags.particle[d];
    block(i, i, -h2 * J.drag_K[d] - h * J.drag_D[d]);
  }
  for (std::size_t q = 0; q < J.pair_K.size(); ++q) {
    const auto [i, j] = J.pair_ij[q];
    const Mat2 B = -h2 * J.pair_K[q];
    block(i, i, B);
    block(j, j, B);
    block(i, j, -B);
    block(j, i, -B);
  }
}

void build_triplets(const Scene& sc, const JacobianBlocks& J, double h, std::vector<Eigen::Triplet<double>>& t,
                    SpMat& A) {
  t.clear();
  for_each_entry(sc, J, h, [&](Index r, Index c, double v) { t.emplace_back(r, c, v); });
  const Eigen::Index n2 = 2 * Eigen::Index(sc.particles.size());
  A.resize(n2, n2);
  A.setFromTriplets(t.begin(), t.end());
}

// A's pattern (built once, e.g. by build_triplets) is kept; only values change.
void refill(const Scene& sc, const JacobianBlocks& J, double h, SpMat& A) {
  A.coeffs().setZero();
  for_each_entry(sc, J, h, [&](Index r, Index c, double v) { A.coeffRef(r, c) += v; });
}

enum class EigenMode { triplets, refill };

// One whole implicit step the Eigen way (forces and blocks from psys).
class EigenStepper {
 public:
  EigenStepper(const Scene& s, const std::vector<Vec2>& dv, EigenMode mode) : scene_(s), fs_(scene_), mode_(mode) {
    const std::size_t n = scene_.particles.x.size();
    const auto& locked = scene_.particles.locked;
    if (std::any_of(locked.begin(), locked.end(), [](std::uint8_t l) { return l != 0; }))
      throw std::invalid_argument("the Eigen baselines do not filter locked particles");
    b_.resize(Eigen::Index(2 * n));
    dv_ = dv.empty() ? Eigen::VectorXd::Zero(Eigen::Index(2 * n)) : Eigen::VectorXd(flat(dv));
    if (mode_ == EigenMode::refill) {  // the pattern, once
      lin_.compute(fs_, scene_, 0.0, nullptr);
      build_triplets(scene_, lin_.J, scene_.params.time_step, triplets_, A_);
      triplets_ = {};
      triplets_.shrink_to_fit();
    }
  }

  void step(Phases& ph) {
    auto& p = scene_.particles;
    const std::size_t n = p.x.size();
    const double h = scene_.params.time_step;
    lin_.compute(fs_, scene_, double(steps_) * h, &ph);
    const auto t3 = Clock::now();
    for (std::size_t i = 0; i < n; ++i) b_.segment<2>(2 * Eigen::Index(i)) = lin_.rhs(scene_, i);
    const auto t4 = Clock::now();
    if (mode_ == EigenMode::triplets)
      build_triplets(scene_, lin_.J, h, triplets_, A_);
    else
      refill(scene_, lin_.J, h, A_);
    const auto t5 = Clock::now();
    cg_.setTolerance(scene_.params.cg_tolerance);
    cg_.setMaxIterations(Eigen::Index(scene_.params.cg_max_iterations));
    cg_.compute(A_);  // the diagonal preconditioner (and the reference to A_'s arrays)
    const auto t6 = Clock::now();
    dv_ = cg_.solveWithGuess(b_, dv_);
    const auto t7 = Clock::now();
    for (std::size_t i = 0; i < n; ++i) {  // no locked particles (checked in the constructor)
      p.v[i] += dv_.segment<2>(2 * Eigen::Index(i));
      p.x[i] += h * p.v[i];
    }
    const auto t8 = Clock::now();
    ++steps_;
    ph.rhs += seconds(t3, t4);
    ph.build += seconds(t4, t5);
    ph.precond += seconds(t5, t6);
    ph.cg += seconds(t6, t7);
    ph.update += seconds(t7, t8);
    ph.cg_iterations += cg_.iterations();
    ph.unconverged += cg_.info() == Eigen::Success ? 0 : 1;
    ++ph.steps;
  }

  const Scene& scene() const { return scene_; }
  const SpMat& matrix() const { return A_; }

 private:
  Scene scene_;
  ForceSystem fs_;
  EigenMode mode_;
  Linearisation lin_;
  std::vector<Eigen::Triplet<double>> triplets_;
  SpMat A_;
  EigenCg cg_;
  Eigen::VectorXd b_, dv_;
  std::int64_t steps_ = 0;
};

// ---------------------------------------------------------------------------------
// Byte models (compulsory traffic, each array touched once).

// psys BCSR y = A x: per block 32 B values + 4 B column; per row 4 B row start,
// 16 B of x, 16 B of y.
double psys_spmv_bytes(const SystemMatrix& A) {
  const double blocks = double(A.fixed().blocks()) + double(A.pairs().col.size());
  return 36.0 * blocks + 36.0 * double(A.rows());
}
// Eigen scalar CSR: per nonzero 8 B value + 4 B column; per scalar row 4 B outer
// index, 8 B of x, 8 B of y.
double eigen_spmv_bytes(const SpMat& A) { return 12.0 * double(A.nonZeros()) + 20.0 * double(A.rows()); }
// One psys PCG iteration: the SpMV (p -> q) plus, per particle, pass 2 (reads x, p,
// r, q, P^-1; writes x, r, z: 144 B) and pass 3 (reads z, p; writes p: 48 B).
double psys_cg_iteration_bytes(const SystemMatrix& A) { return psys_spmv_bytes(A) + 192.0 * double(A.rows()); }
// One Eigen CG iteration: the SpMV plus, per scalar row, p.q (16), x += a p (24),
// r -= a q (24), |r|^2 (8), z = P^-1 r (24), r.z (16), p = z + b p (24).
double eigen_cg_iteration_bytes(const SpMat& A) { return eigen_spmv_bytes(A) + 136.0 * double(A.rows()); }

void set_eigen_threads(int threads) {
  omp_set_num_threads(threads);
  Eigen::setNbThreads(threads);
}

void per_step_counters(benchmark::State& state, const Phases& ph) {
  const double steps = double(std::max<std::int64_t>(1, ph.steps));
  auto ms = [&](const char* name, double s) { state.counters[name] = 1e3 * s / steps; };
  state.counters["cg_iters"] = double(ph.cg_iterations) / steps;
  state.counters["unconverged"] = double(ph.unconverged);
  ms("ms_jacobians", ph.jacobians);
  ms("ms_forces", ph.forces);
  ms("ms_applyK", ph.apply);
  ms("ms_contacts", ph.contacts);
  ms("ms_rhs", ph.rhs);
  ms("ms_matrix", ph.build);
  if (ph.precond > 0) ms("ms_cg_compute", ph.precond);
  ms("ms_cg", ph.cg);
  ms("ms_update", ph.update);
}

// A scene's matrix and blocks at the prepared state, for the component benchmarks.
struct PsysSystem {
  explicit PsysSystem(Index n) : scene(prepared(n).scene), fs(scene), A(scene) {
    lin.compute(fs, scene, 0.0, nullptr);
    b.resize(scene.particles.x.size());
    for (std::size_t i = 0; i < b.size(); ++i) b[i] = lin.rhs(scene, i);
    J = lin.J;
    A.assemble(fs.execution(), J, scene.params.time_step);
  }
  Scene scene;
  ForceSystem fs;
  SystemMatrix A;
  Linearisation lin;
  JacobianBlocks J;  // the step's blocks (lin.J); BM_PsysJacobiansAssemble overwrites it
  std::vector<Vec2> b;
};

struct EigenSystem {
  explicit EigenSystem(const PsysSystem& s) {
    build_triplets(s.scene, s.J, s.scene.params.time_step, triplets, A);
    b = flat(s.b);
  }
  std::vector<Eigen::Triplet<double>> triplets;
  SpMat A;
  Eigen::VectorXd b;
};

void common(benchmark::State& state, Index n) {
  state.SetItemsProcessed(std::int64_t(state.iterations()) * n);
  state.SetLabel("jelly n=" + std::to_string(n));
}

// ---------------------------------------------------------------------------------
// psys benchmarks. Args: n, threads.

void BM_PsysJacobiansAssemble(benchmark::State& state) {
  PsysSystem s(Index(state.range(0)));
  Arena(int(state.range(1))).run([&] {
    const double h = s.scene.params.time_step;
    const ForceState st{0.0, s.scene.particles.x, s.scene.particles.v};
    for (auto _ : state) {
      s.fs.jacobians(st, s.J, JacobianMode::solver);
      s.A.assemble(s.fs.execution(), s.J, h);
      benchmark::ClobberMemory();
    }
  });
  common(state, s.A.rows());
}

void BM_PsysAssemble(benchmark::State& state) {
  PsysSystem s(Index(state.range(0)));
  Arena(int(state.range(1))).run([&] {
    for (auto _ : state) {
      s.A.assemble(s.fs.execution(), s.J, s.scene.params.time_step);
      benchmark::ClobberMemory();
    }
  });
  common(state, s.A.rows());
  state.counters["blocks_per_row"] =
      (double(s.A.fixed().blocks()) + double(s.A.pairs().col.size())) / double(s.A.rows());
}

void BM_PsysSpMV(benchmark::State& state) {
  PsysSystem s(Index(state.range(0)));
  std::vector<Vec2> y(s.b.size());
  const std::vector<Vec2>& x = s.scene.particles.v;
  Arena(int(state.range(1))).run([&] {
    for (auto _ : state) {
      s.A.multiply(s.fs.execution(), x, y);
      benchmark::DoNotOptimize(y.data());
      benchmark::ClobberMemory();
    }
  });
  common(state, s.A.rows());
  const double bytes = psys_spmv_bytes(s.A);
  state.SetBytesProcessed(std::int64_t(double(state.iterations()) * bytes));
  state.counters["bytes_per_spmv"] = bytes;
  state.counters["blocks_per_row"] =
      (double(s.A.fixed().blocks()) + double(s.A.pairs().col.size())) / double(s.A.rows());
}

// Block-Jacobi PCG with tolerance 0 for exactly kCgIterations iterations from x = 0;
// per-iteration counters divide by that count (the setup, one SpMV and the 2x2
// inverses, is included: about 1/kCgIterations of a solve).
void BM_PsysCgIteration(benchmark::State& state) {
  PsysSystem s(Index(state.range(0)));
  ConjugateGradient cg;
  std::vector<Vec2> x(s.b.size());
  int iterations = 0;
  Arena(int(state.range(1))).run([&] {
    for (auto _ : state) {
      std::fill(x.begin(), x.end(), Vec2::Zero());
      iterations = cg.solve(s.fs.execution(), s.A, Preconditioner::block_jacobi, s.b, x, 0.0, kCgIterations).iterations;
      benchmark::DoNotOptimize(x.data());
    }
  });
  if (iterations != kCgIterations) state.SkipWithError("the fixed-count solve stopped early");
  const double per_solve = double(kCgIterations);
  state.SetItemsProcessed(std::int64_t(state.iterations()) * s.A.rows() * kCgIterations);
  state.SetBytesProcessed(std::int64_t(double(state.iterations()) * per_solve * psys_cg_iteration_bytes(s.A)));
  state.SetLabel("jelly n=" + std::to_string(s.A.rows()) + ", items = particle-iterations");
  state.counters["s_per_cg_iter"] =
      benchmark::Counter(per_solve, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["spmv_share_bytes"] = psys_spmv_bytes(s.A) / psys_cg_iteration_bytes(s.A);
}

// The whole step: Simulation::step with implicit Euler (block Jacobi). Warm start
// from the previous dv, as the Eigen baselines do (BM_PsysStep: the same linear
// algebra problem), or psys's default linear extrapolation of the last two dv
// (BM_PsysStepExtrapolated: what psys run does).
template <ImplicitSettings::WarmStart Warm>
void BM_PsysStep(benchmark::State& state) {
  const Index n = Index(state.range(0));
  const Prepared& prep = prepared(n);
  SimulationOptions opts{IntegratorKind::implicit_euler};
  opts.implicit.warm_start = Warm;
  opts.threads = int(state.range(1));
  opts.keep_last_good = false;
  std::unique_ptr<Simulation> sim;
  auto restart = [&] {  // the prepared state, and one untimed step to warm CG's start
    sim = std::make_unique<Simulation>(prep.scene, opts);
    sim->step();
  };
  restart();
  // The engine's own phase timers (profile.hpp): ms_<phase> per step.
  Profiler profiler;
  sim->set_profiler(&profiler);
  std::int64_t cg = 0, steps = 0, since = 0;
  for (auto _ : state) {
    if (since == kRestartEvery) {
      state.PauseTiming();
      restart();
      sim->set_profiler(&profiler);
      since = 0;
      state.ResumeTiming();
    }
    const std::int64_t before = sim->solver_summary().cg_iterations;
    if (!sim->step()) state.SkipWithError("blow-up");
    cg += sim->solver_summary().cg_iterations - before;
    ++steps;
    ++since;
  }
  common(state, sim->scene().particles.size());
  state.counters["cg_iters"] = double(cg) / double(std::max<std::int64_t>(1, steps));
  state.counters["unconverged"] = double(sim->solver_summary().unconverged_steps);
  for (int k = 0; k < kPhaseCount; ++k)
    if (profiler.calls(Phase(k)) > 0)
      state.counters["ms_" + std::string(to_string(Phase(k)))] =
          1e3 * profiler.seconds(Phase(k)) / double(std::max<std::int64_t>(1, profiler.steps()));
}

// Times stepper->step(ph) once per iteration in an arena of `threads`, starting
// from make() (the prepared state and its warm start, plus one untimed step for the
// allocations) and starting over every kRestartEvery steps. Returns the stepper.
template <class Make>
auto run_steps_with_restarts(benchmark::State& state, int threads, Make&& make, Phases& ph) {
  decltype(make()) st;
  Phases untimed;
  Arena(threads).run([&] {
    auto restart = [&] {
      st = make();
      st->step(untimed);
    };
    restart();
    std::int64_t since = 0;
    for (auto _ : state) {
      if (since == kRestartEvery) {
        state.PauseTiming();
        restart();
        since = 0;
        state.ResumeTiming();
      }
      st->step(ph);
      ++since;
    }
  });
  return st;
}

// ---------------------------------------------------------------------------------
// Eigen benchmarks. Args: n, threads.

template <EigenMode Mode>
void BM_EigenStep(benchmark::State& state) {
  const Index n = Index(state.range(0));
  const int threads = int(state.range(1));
  const Prepared& prep = prepared(n);
  set_eigen_threads(threads);
  Phases ph;
  const auto st = run_steps_with_restarts(
      state, threads, [&] { return std::make_unique<EigenStepper>(prep.scene, prep.dv, Mode); }, ph);
  common(state, st->scene().particles.size());
  per_step_counters(state, ph);
  state.counters["nnz_per_row"] = double(st->matrix().nonZeros()) / double(st->matrix().rows());
}

// Assembly alone: triplets pushed from the blocks + setFromTriplets (baseline a). Serial.
void BM_EigenTriplets(benchmark::State& state) {
  PsysSystem s(Index(state.range(0)));
  EigenSystem e(s);
  for (auto _ : state) {
    build_triplets(s.scene, s.J, s.scene.params.time_step, e.triplets, e.A);
    benchmark::ClobberMemory();
  }
  common(state, s.A.rows());
  state.counters["nnz_per_row"] = double(e.A.nonZeros()) / double(e.A.rows());
  state.counters["triplets_per_particle"] = double(e.triplets.size()) / double(s.A.rows());
}

// Assembly alone: zero the values and coeffRef += every entry (baseline b). Serial.
void BM_EigenRefill(benchmark::State& state) {
  PsysSystem s(Index(state.range(0)));
  EigenSystem e(s);
  for (auto _ : state) {
    refill(s.scene, s.J, s.scene.params.time_step, e.A);
    benchmark::ClobberMemory();
  }
  common(state, s.A.rows());
}

void BM_EigenSpMV(benchmark::State& state) {
  PsysSystem s(Index(state.range(0)));
  EigenSystem e(s);
  set_eigen_threads(int(state.range(1)));
  const Eigen::VectorXd x = flat(s.scene.particles.v);
  Eigen::VectorXd y(x.size());
  for (auto _ : state) {
    y.noalias() = e.A * x;
    benchmark::DoNotOptimize(y.data());
    benchmark::ClobberMemory();
  }
  common(state, s.A.rows());
  const double bytes = eigen_spmv_bytes(e.A);
  state.SetBytesProcessed(std::int64_t(double(state.iterations()) * bytes));
  state.counters["bytes_per_spmv"] = bytes;
  state.counters["nnz_per_row"] = double(e.A.nonZeros()) / double(e.A.rows());
}

// Eigen's CG (diagonal preconditioner) with tolerance 0 for exactly kCgIterations
// iterations from x = 0.
void BM_EigenCgIteration(benchmark::State& state) {
  PsysSystem s(Index(state.range(0)));
  EigenSystem e(s);
  set_eigen_threads(int(state.range(1)));
  EigenCg cg;
  cg.setTolerance(0.0);
  cg.setMaxIterations(kCgIterations);
  cg.compute(e.A);
  Eigen::VectorXd x(e.b.size());
  for (auto _ : state) {
    x = cg.solve(e.b);
    benchmark::DoNotOptimize(x.data());
  }
  if (cg.iterations() != kCgIterations) state.SkipWithError("the fixed-count solve stopped early");
  const double per_solve = double(kCgIterations);
  state.SetItemsProcessed(std::int64_t(state.iterations()) * s.A.rows() * kCgIterations);
  state.SetBytesProcessed(std::int64_t(double(state.iterations()) * per_solve * eigen_cg_iteration_bytes(e.A)));
  state.SetLabel("jelly n=" + std::to_string(s.A.rows()) + ", items = particle-iterations");
  state.counters["s_per_cg_iter"] =
      benchmark::Counter(per_solve, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}

// ---------------------------------------------------------------------------------
// STREAM triad a = b + s c over arrays of --psys_triad_mib MiB each; 24 B per element.

struct TriadArrays {
  std::vector<double> a, b, c;
};
TriadArrays& triad_arrays() {
  static TriadArrays t = [] {
    const std::size_t n = g_triad_mib * 1024 * 1024 / sizeof(double);
    TriadArrays r{std::vector<double>(n, 0.0), std::vector<double>(n, 1.0), std::vector<double>(n, 2.0)};
    return r;
  }();
  return t;
}

void BM_TriadTBB(benchmark::State& state) {
  auto& t = triad_arrays();
  const std::size_t n = t.a.size();
  const double s = 3.0;
  Seen seen;
  Arena(int(state.range(0))).run([&] {
    for (auto _ : state) {
      tbb::parallel_for(
          tbb::blocked_range<std::size_t>(0, n, 1 << 16),
          [&](const tbb::blocked_range<std::size_t>& r) {
            seen.mark(tbb::this_task_arena::current_thread_index());
            double* __restrict a = t.a.data();
            const double* __restrict b = t.b.data();
            const double* __restrict c = t.c.data();
            const std::size_t end = r.end();
            for (std::size_t i = r.begin(); i < end; ++i) a[i] = b[i] + s * c[i];
          },
          tbb::static_partitioner());
      benchmark::ClobberMemory();
    }
  });
  state.SetBytesProcessed(std::int64_t(state.iterations()) * std::int64_t(24 * n));
  seen.report(state);
}

void BM_TriadOMP(benchmark::State& state) {
  auto& t = triad_arrays();
  const std::int64_t n = std::int64_t(t.a.size());
  const double s = 3.0;
  const int threads = int(state.range(0));
  Seen seen;
  double* __restrict a = t.a.data();
  const double* __restrict b = t.b.data();
  const double* __restrict c = t.c.data();
  for (auto _ : state) {
#pragma omp parallel num_threads(threads)
    {
      seen.mark(omp_get_thread_num());
#pragma omp for schedule(static)
      for (std::int64_t i = 0; i < n; ++i) a[i] = b[i] + s * c[i];
    }
    benchmark::ClobberMemory();
  }
  state.SetBytesProcessed(state.iterations() * 24 * n);
  seen.report(state);
}

// ---------------------------------------------------------------------------------
// Once per size, outside timing: the three ways solve the same system to the
// tolerance, and this file's psys step is Simulation::step. Counters:
//   matrix_rel_diff   max |A_eigen - A_psys| / max |A| (a's triplets vs psys's BCSR)
//   refill_rel_diff   the same for b's refilled matrix vs a's
//   res_psys/a/b      true relative residuals |b - A x| / |b| (A: a's matrix)
//   dx_a, dx_b        |x_eigen - x_psys| / |x_psys|
//   step_bitwise      1 if PsysStepper's step equals Simulation::step bit for bit
//   step_dv_a         |dv_eigen(a) - dv_sim| / |dv_sim| over one whole step
//   ..._contact       the same from the state moved onto the floor (plane contacts)
void BM_Verify(benchmark::State& state) {
  const Index n = Index(state.range(0));
  const Prepared& prep = prepared(n);
  const double tol = prep.scene.params.cg_tolerance;
  const int max_it = int(prep.scene.params.cg_max_iterations);
  set_eigen_threads(g_cpus);
  for (auto _ : state) {
    Arena(g_cpus).run([&] {
      PsysSystem s(n);
      EigenSystem e(s);
      const double Amax = e.A.coeffs().abs().maxCoeff();
      const SpMat psysA = s.A.fixed().to_eigen() + s.A.pairs().to_eigen();
      const double matrix_diff = SpMat(e.A - psysA).coeffs().abs().maxCoeff() / Amax;
      SpMat Ab = e.A;
      refill(s.scene, s.J, s.scene.params.time_step, Ab);
      const double refill_diff = SpMat(Ab - e.A).coeffs().abs().maxCoeff() / Amax;

      std::vector<Vec2> xp(s.b.size(), Vec2::Zero());
      ConjugateGradient cg;
      const CgStats ps = cg.solve(s.fs.execution(), s.A, Preconditioner::block_jacobi, s.b, xp, tol, max_it);
      EigenCg ecg;
      ecg.setTolerance(tol);
      ecg.setMaxIterations(max_it);
      ecg.compute(e.A);
      const Eigen::VectorXd xa = ecg.solve(e.b);
      const Eigen::Index ita = ecg.iterations();
      ecg.compute(Ab);
      const Eigen::VectorXd xb = ecg.solve(e.b);
      const Eigen::VectorXd xpsys = flat(xp);
      auto res = [&](const Eigen::VectorXd& x) { return (e.b - e.A * x).norm() / e.b.norm(); };
      const double rp = res(xpsys), ra = res(xa), rb = res(xb);
      const double dxa = (xa - xpsys).norm() / xpsys.norm(), dxb = (xb - xpsys).norm() / xpsys.norm();

      // One whole step with a cold start, three ways: from the prepared state, and
      // from it moved down so that its bottom row presses into the floor (contacts).
      struct StepCheck {
        bool bitwise;
        double dv_a;
      };
      auto check_step = [&](const Scene& from) {
        SimulationOptions opts{IntegratorKind::implicit_euler};
        opts.threads = g_cpus;
        opts.keep_last_good = false;
        Simulation sim(from, opts);
        sim.step();
        PsysStepper mine(from, {});
        Phases ph;
        mine.step(ph);
        EigenStepper ea(from, {}, EigenMode::triplets);
        Phases eph;
        ea.step(eph);
        const Eigen::VectorXd v0 = flat(from.particles.v);
        const Eigen::VectorXd dv_sim = flat(sim.scene().particles.v) - v0;
        const Eigen::VectorXd dv_a = flat(ea.scene().particles.v) - v0;
        return StepCheck{
            sim.scene().particles.x == mine.scene().particles.x && sim.scene().particles.v == mine.scene().particles.v,
            (dv_a - dv_sim).norm() / dv_sim.norm()};
      };
      const StepCheck free_fall = check_step(prep.scene);
      Scene pressed = prep.scene;
      double bottom = 1e300;
      for (std::size_t i = 0; i < pressed.particles.x.size(); ++i)
        bottom = std::min(bottom, pressed.particles.x[i].y() - pressed.particles.radius[i]);
      for (Vec2& x : pressed.particles.x) x.y() += -1.0 - bottom - 0.5 * pressed.particles.radius[0];
      const StepCheck contact = check_step(pressed);
      const bool bitwise = free_fall.bitwise && contact.bitwise;
      const double step_dv = std::max(free_fall.dv_a, contact.dv_a);

      state.counters["matrix_rel_diff"] = matrix_diff;
      state.counters["refill_rel_diff"] = refill_diff;
      state.counters["res_psys"] = rp;
      state.counters["res_a"] = ra;
      state.counters["res_b"] = rb;
      state.counters["dx_a"] = dxa;
      state.counters["dx_b"] = dxb;
      state.counters["cg_iters_psys"] = ps.iterations;
      state.counters["cg_iters_eigen"] = double(ita);
      state.counters["step_bitwise"] = bitwise ? 1 : 0;
      state.counters["step_dv_a"] = free_fall.dv_a;
      state.counters["step_bitwise_contact"] = contact.bitwise ? 1 : 0;
      state.counters["step_dv_a_contact"] = contact.dv_a;
      state.counters["prep_s"] = prep.prep_seconds;
      const bool ok = matrix_diff < 1e-12 && refill_diff < 1e-12 && rp < 2 * tol && ra < 2 * tol && rb < 2 * tol &&
                      dxa < 1e3 * tol && dxb < 1e3 * tol && bitwise && step_dv < 1e3 * tol && ps.converged &&
                      ecg.info() == Eigen::Success;
      if (!ok) {
        g_verify_failed = true;
        state.SkipWithError("psys and Eigen disagree (see the counters)");
      }
    });
  }
  state.SetLabel("jelly n=" + std::to_string(prep.scene.particles.size()));
}

// ---------------------------------------------------------------------------------

void register_all() {
  using Fn = void (*)(benchmark::State&);
  // Whole steps at the largest sizes run a fixed count; the rest run for the usual min time.
  auto step_iterations = [](std::int64_t n, bool eigen) -> std::int64_t {
    if (n >= 150000) return eigen ? 2 : 3;
    return 0;
  };
  auto sized = [&](const char* name, Fn fn, bool parallel, int step_kind) {
    for (std::int64_t n : g_sizes)
      for (std::int64_t t : g_threads) {
        if (!parallel && t != g_threads.front()) continue;
        auto* b = benchmark::RegisterBenchmark(name, fn)->Args({n, t})->ArgNames({"n", "threads"});
        b->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();
        if (step_kind) {
          if (const std::int64_t it = step_iterations(n, step_kind == 2)) b->Iterations(it);
        }
      }
  };
  for (std::int64_t n : g_sizes)
    benchmark::RegisterBenchmark("BM_Verify", BM_Verify)
        ->Arg(n)
        ->ArgName("n")
        ->Iterations(1)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
  for (std::int64_t t : g_threads) {
    benchmark::RegisterBenchmark("BM_TriadTBB", BM_TriadTBB)
        ->Arg(t)
        ->ArgName("threads")
        ->UseRealTime()
        ->MeasureProcessCPUTime()
        ->Unit(benchmark::kMillisecond);
    benchmark::RegisterBenchmark("BM_TriadOMP", BM_TriadOMP)
        ->Arg(t)
        ->ArgName("threads")
        ->UseRealTime()
        ->MeasureProcessCPUTime()
        ->Unit(benchmark::kMillisecond);
  }
  sized("BM_PsysJacobiansAssemble", BM_PsysJacobiansAssemble, true, 0);
  sized("BM_PsysAssemble", BM_PsysAssemble, true, 0);
  sized("BM_EigenTriplets", BM_EigenTriplets, false, 0);
  sized("BM_EigenRefill", BM_EigenRefill, false, 0);
  sized("BM_PsysSpMV", BM_PsysSpMV, true, 0);
  sized("BM_EigenSpMV", BM_EigenSpMV, true, 0);
  sized("BM_PsysCgIteration", BM_PsysCgIteration, true, 0);
  sized("BM_EigenCgIteration", BM_EigenCgIteration, true, 0);
  sized("BM_PsysStep", BM_PsysStep<ImplicitSettings::WarmStart::previous>, true, 1);
  sized("BM_PsysStepExtrapolated", BM_PsysStep<ImplicitSettings::WarmStart::extrapolated>, true, 1);
  sized("BM_EigenStepTriplets", BM_EigenStep<EigenMode::triplets>, true, 2);
  sized("BM_EigenStepRefill", BM_EigenStep<EigenMode::refill>, true, 2);
}

}  // namespace

int main(int argc, char** argv) {
  g_cpus = std::max(1, int(std::thread::hardware_concurrency()));
  const bool flags_ok = psys::bench::initialize(argc, argv, g_sizes, g_threads, g_pin, [](std::string_view a) {
    if (auto m = psys::bench::flag_value(a, "--psys_triad_mib=")) {
      g_triad_mib = std::size_t(std::stoull(std::string(*m)));
      return true;
    }
    return false;
  });
  if (!flags_ok) return 1;
  if (g_pin) pin_all_threads();
  register_all();
  benchmark::AddCustomContext("psys_pinning", g_pin ? "on (TBB slot / OpenMP thread i -> CPU i)" : "off");
  benchmark::AddCustomContext("psys_cpus", std::to_string(g_cpus));
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  if (g_verify_failed) {
    std::fprintf(stderr, "BM_Verify: psys and Eigen disagree\n");
    return 1;
  }
  return 0;
}
