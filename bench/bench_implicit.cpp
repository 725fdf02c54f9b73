// The implicit Euler step on the jelly preset at the step sizes users pick it for,
// psys's preconditioners against Eigen and PETSc baselines, plus the step's linear
// algebra in pieces and a STREAM-style triad for the machine's memory bandwidth.
//
// The state: make_jelly(n) with params.time_step = h, after 20 implicit steps of
// that h (psys, automatic preconditioner; with --psys_prep_time=T, at time T as
// psys's default converged step reaches it): one prepared state per (n, h), shared by
// every benchmark. After those 20 steps (0.02 s at h = 0.001, 0.2 s at 0.01) the
// jelly is still falling; at h = 0.05 (1 s) it has landed on the floor (plane
// contacts in the system).
//
// Whole steps (names .../pc:<preconditioner>/h:<h>/n:<n>/threads:<t>):
//   BM_PsysStep           Simulation::step, implicit Euler, pc: block-jacobi, amg,
//                         auto (ImplicitSettings::preconditioner), warm start from
//                         the previous dv (as every baseline).
//   BM_PsysStepExtrapolated  the same with psys's default warm start (linear
//                         extrapolation of the last two dv), pc: block-jacobi (the
//                         old default) and auto (the default): what psys run does.
//   BM_EigenStepTriplets  Eigen (a), "straightforward": every step, triplets of
//                         M - h D - h^2 K from the same psys solver blocks,
//                         setFromTriplets into a RowMajor SparseMatrix,
//                         Eigen::ConjugateGradient<..., Lower|Upper> with its
//                         default diagonal preconditioner (pc:jacobi), OpenMP SpMV.
//   BM_EigenStepRefill    Eigen (b), "careful": the pattern built once, values
//                         refilled each step with coeffRef, the same CG.
//   BM_PetscStep          PETSc (if CMake found it): psys's SystemMatrix (assembled
//                         as in psys's step) copied into a MATSEQAIJ of block size 2
//                         (MatSetValuesBlocked), KSPCG + PCGAMG (near-null space:
//                         the two translations), unpreconditioned residual norm,
//                         KSPSetInitialGuessNonzero; pc:gamg sets GAMG up for every
//                         step's matrix, pc:gamg-reuse once per restart
//                         (KSPSetReusePreconditioner). bench_petsc.hpp; it is a
//                         psys LinearSolver (bench::PetscSolver), run by the same
//                         stepper as psys's own solvers: the seam a backend uses.
// All baselines use psys's ForceSystem for forces, Jacobian blocks and K v (in a
// task arena of the same thread count), the same right-hand side h (f0 + h K v0)
// (penalty plane contacts linearised at x0 + h v0, as ImplicitEuler::step does),
// the same relative tolerance (scene cg_tolerance, 1e-6) and iteration cap
// (cg_max_iterations, 1000), and warm start from the previous dv, so only the
// linear algebra differs. A solve that reaches the cap is counted (unconverged),
// not an error: Eigen's diagonal CG at h = 0.05 needs ~800-950 iterations at 10k
// and is not expected to converge at 50k and 200k.
// Every step benchmark starts from the prepared state and its warm start, takes
// one untimed step (allocations, one-off setups such as AMG's aggregation or the
// reused GAMG), and then times one step per iteration, letting the state evolve
// and restarting the same way every 40 steps (run_steps_with_restarts, shared).
// Counters, per timed step:
//   cg_iters        CG iterations (psys: from Simulation::solver_summary())
//   unconverged     timed steps whose solve missed the tolerance (a count)
//   ms_step         the step's wall time (psys: the profiler's step time)
//   ms_<phase>      psys: the engine's phase timers (profile.hpp: ms_assembly,
//                   ms_preconditioner, ms_amg_setup, ms_amg_refresh, ms_amg_cycle,
//                   ms_cg, ms_force/spring, ...); the baselines: ms_jacobians,
//                   ms_forces, ms_applyK, ms_contacts, ms_rhs, ms_matrix (Eigen's
//                   triplets or refill; PETSc: psys's SystemMatrix::assemble),
//                   ms_petsc_copy (MatSetValuesBlocked + MatAssembly), ms_pc_setup
//                   (Eigen's cg.compute, PETSc's KSPSetUp + PCSetUp: GAMG's
//                   setup), ms_cg, ms_update
//   used_amg        pc:auto: the fraction of timed steps that used AMG (1 or 0
//                   unless auto switched during the run)
//   ms_first_step   the untimed first step after a restart (mean over restarts);
//                   psys also first_ms_amg_setup (AMG's setup happens there: the
//                   jelly's pattern never changes)
//   petsc_levels    GAMG's levels
// PETSc's linear algebra is serial (one MPI process, no mpirun; Open MPI starts
// an idle orted beside it): at threads:2 only psys's forces, Jacobians and
// assembly use the second thread.
//
// Pieces, on the state prepared at the first --psys_dts value (their cost does not
// depend on h): BM_PsysJacobiansAssemble, BM_PsysAssemble, BM_EigenTriplets,
// BM_EigenRefill, BM_PsysSpMV, BM_EigenSpMV, and one block-Jacobi PCG iteration
// (BM_PsysCgIteration) against Eigen's diagonal CG (BM_EigenCgIteration).
//
// BM_Verify/h:<h>/n:<n>, once per (n, h), outside timing (the run exits 1 if one
// fails): the ways solve the same system to the tolerance, and this file's copy of
// the step is bit-identical to Simulation::step. Counters:
//   matrix_rel_diff   max |A_eigen - A_psys| / max |A| (a's triplets vs psys's BCSR)
//   refill_rel_diff   the same for b's refilled matrix vs a's
//   petsc_spmv_diff   |A_petsc v - A_psys v| / |A_psys v| (the PETSc copy)
//   cond_bound        an upper bound of cond(A): Gershgorin's max row sum over the
//                     smallest mass (-h D - h^2 K is positive semidefinite)
//   it_/res_/dx_/conv_{bj,amg,eigen,petsc}  one solve from x = 0 each: iterations,
//                     true relative residual |b - A x| / |b|, |x - x_ref| / |x_ref|
//                     (x_ref: psys with AMG, or the first that converged), converged.
//                     A converged solve must have res <= 2 tol and dx <= 4 tol
//                     cond_bound (what two such residuals allow); one that did not
//                     converge is reported, not failed.
//   step_bitwise      1 if PsysStepper's step equals Simulation::step bit for bit
//                     (pc:auto, cold start)
//   step_dv_eigen/petsc   |dv - dv_sim| / |dv_sim| over that one whole step (Eigen
//                     (a) and PETSc (pc:gamg)), bounded as dx
//   ..._contact       the same from the state moved onto the floor (plane contacts)
//   prep_s, prep_cg_iters, prep_used_amg   preparing the state: seconds, mean CG
//                     iterations per step, fraction of steps that used AMG
//
// Every parallel benchmark runs at each --psys_threads count: psys in a
// tbb::task_arena of that many threads (Simulation: SimulationOptions::threads),
// Eigen with Eigen::setNbThreads. Times are wall-clock (real_time); cpu_time is
// the whole process's CPU time, so cpu/real ~ 2 means both threads were busy.
//
// Extra flags (before the --benchmark_* ones or mixed with them; --help lists them):
//   --psys_sizes=10000,50000,200000   jelly particle counts
//   --psys_dts=0.001,0.01,0.05        step sizes h
//   --psys_threads=1,2                thread counts
//   --psys_triad_mib=64               size of each triad array
//   --psys_cg_max_iterations=1000     the timed steps' CG cap (the scene's by default)
//   --psys_pin                        pin threads to CPUs (TBB arena slot i on the
//                                     i-th allowed CPU, OpenMP thread i on CPU i
//                                     mod #CPUs)
// Run: build/release/bench/psys_bench_implicit --benchmark_filter='Step.*/h:0.01/n:50000/'
#include <benchmark/benchmark.h>

#include <omp.h>
#include <pthread.h>
#include <sched.h>
#include "bench_arena.hpp"
#include "bench_flags.hpp"
#ifdef PSYS_HAVE_PETSC
#include "bench_petsc.hpp"
#endif

#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/parallel_for.h>
#include <oneapi/tbb/partitioner.h>
#include <oneapi/tbb/task_arena.h>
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
#include <exception>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include "parallel.hpp"  // internal engine header (engine/src): for_ranges
#include "psys/implicit.hpp"
#include "psys/presets.hpp"
#include "psys/profile.hpp"
#include "psys/simulation.hpp"

namespace {

using namespace psys;
using bench::Arena;
using SpMat = Eigen::SparseMatrix<double, Eigen::RowMajor>;
using EigenCg = Eigen::ConjugateGradient<SpMat, Eigen::Lower | Eigen::Upper>;  // DiagonalPreconditioner
using Clock = std::chrono::steady_clock;

constexpr int kPrepSteps = 20;     // implicit steps from the initial state to the benchmarked one (default)
constexpr int kRestartEvery = 40;  // whole-step benchmarks go back to the prepared state this often
constexpr int kCgIterations = 50;  // iterations of the fixed-count solves

std::vector<std::int64_t> g_sizes = {10000, 50000, 200000};
std::vector<double> g_dts = {0.001, 0.01, 0.05};
std::vector<std::int64_t> g_threads = {1, 2};
std::size_t g_triad_mib = 64;
bool g_pin = false;
double g_prep_time = 0.0;   // --psys_prep_time: prepare to this time instead of kPrepSteps steps
std::int64_t g_cg_cap = 0;  // --psys_cg_max_iterations: the timed steps' CG cap (0: the scene's)
int g_cpus = 1;
bool g_verify_failed = false;

double seconds(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

// "0.001", "0.05": h as it appears in benchmark names and labels.
std::string format_h(double h) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", h);
  return buf;
}

// ---------------------------------------------------------------------------------
// Thread pinning (--psys_pin): TBB's threads by the suite's arenas (bench_arena.hpp:
// arena slot i on the i-th allowed CPU) and Simulation's own (pin_threads);
// OpenMP's (Eigen's SpMV) here, once at start-up: an affinity mask is a property
// of the OS thread, and OpenMP keeps its threads.
void pin_openmp_threads() {
#pragma omp parallel num_threads(g_cpus)
  {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(omp_get_thread_num() % g_cpus, &set);
    pthread_setaffinity_np(pthread_self(), sizeof set, &set);
  }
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

// ---------------------------------------------------------------------------------
// What the steppers below record. Every stepper has step(Phases&): one whole step,
// its phases' times and its solve's outcome added to the Phases.

struct Phases {
  // SimStepper: the engine's own timers go to this profiler (null: none), not to
  // the fields below.
  Profiler* profiler = nullptr;
  double jacobians = 0, forces = 0, apply = 0, contacts = 0, rhs = 0, build = 0, copy = 0, precond = 0, cg = 0,
         update = 0;
  std::int64_t cg_iterations = 0, unconverged = 0, amg_steps = 0, blow_ups = 0, steps = 0;
  // SimStepper with Newton iterations: their counts, and the largest rise of the
  // total energy across a step (outside the step's timers).
  std::int64_t linear_solves = 0, line_search = 0, newton_unconverged = 0;
  double energy_rise_max = -std::numeric_limits<double>::infinity();
  double total() const { return jacobians + forces + apply + contacts + rhs + build + copy + precond + cg + update; }
};

// The engine's linearisation of the implicit step (ImplicitLinearisation, what
// ImplicitEuler::step solves), shared by all steps of this file; with `ph`, its
// four stages timed into ph's jacobians, forces, apply and contacts.
void linearise(ImplicitLinearisation& lin, ForceSystem& fs, const Scene& sc, double t, Phases* ph) {
  if (!ph) {
    lin.compute(fs, sc, active_forces(sc), t, sc.params.time_step);
    return;
  }
  double* const stages[] = {&ph->jacobians, &ph->forces, &ph->apply, &ph->contacts};
  int k = 0;
  auto t0 = Clock::now();
  lin.compute(fs, sc, active_forces(sc), t, sc.params.time_step, [&] {
    const auto t1 = Clock::now();
    *stages[k++] += seconds(t0, t1);
    t0 = t1;
  });
}

// ---------------------------------------------------------------------------------
// The psys implicit step through the public API: ImplicitEuler::step with one
// linear solve through make_linear_solver(pc), warm-started from the previous dv.
// It prepares the states; BM_Verify checks that it is bit-identical to
// Simulation::step. Its linearisation, and so the baselines' systems, is the
// engine's own (ImplicitLinearisation).

// Any LinearSolver: psys's (make_linear_solver) or PETSc's (bench::PetscSolver).
class PsysStepper {
 public:
  PsysStepper(const Scene& s, const std::vector<Vec2>& dv, std::unique_ptr<LinearSolver> solver)
      : scene_(s),
        fs_(scene_),
        A_(fs_),
        solver_(std::move(solver)),
        dv_(dv.empty() ? std::vector<Vec2>(s.particles.x.size(), Vec2::Zero()) : dv) {
    b_.resize(scene_.particles.x.size());
  }
  PsysStepper(const Scene& s, const std::vector<Vec2>& dv, Preconditioner pc)
      : PsysStepper(s, dv, make_linear_solver(pc)) {}

  void step(Phases& ph) {
    auto& p = scene_.particles;
    const std::size_t n = p.x.size();
    const double h = scene_.params.time_step;
    const Execution& ex = fs_.execution();
    linearise(lin_, fs_, scene_, double(steps_) * h, &ph);
    const auto t3 = Clock::now();
    detail::for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
      for (std::size_t i = b; i < e; ++i) b_[i] = lin_.rhs(scene_, h, i);
    });
    const auto t4 = Clock::now();
    A_.assemble(ex, lin_.J, h);
    const auto t5 = Clock::now();
#ifdef PSYS_HAVE_PETSC
    auto* petsc = dynamic_cast<bench::PetscSolver*>(solver_.get());
    const double copy0 = petsc ? petsc->copy_seconds : 0.0, setup0 = petsc ? petsc->setup_seconds : 0.0;
#endif
    const CgStats st =
        solver_->solve(ex, A_, b_, dv_, scene_.params.cg_tolerance, int(scene_.params.cg_max_iterations), nullptr);
    const auto t6 = Clock::now();
#ifdef PSYS_HAVE_PETSC
    if (petsc) {  // the copy into PETSc's matrix and GAMG's set-up, apart from CG
      ph.copy += petsc->copy_seconds - copy0;
      ph.precond += petsc->setup_seconds - setup0;
      ph.cg -= (petsc->copy_seconds - copy0) + (petsc->setup_seconds - setup0);
    }
#endif
    detail::for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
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
    ph.cg += seconds(t5, t6);  // includes the preconditioner's set-up and the initial residual
    ph.update += seconds(t6, t7);
    ph.cg_iterations += st.iterations;
    ph.unconverged += st.converged ? 0 : 1;
    ph.amg_steps += st.preconditioner == Preconditioner::amg ? 1 : 0;
    ++ph.steps;
  }

  const Scene& scene() const { return scene_; }
  const std::vector<Vec2>& dv() const { return dv_; }
  const LinearSolver& solver() const { return *solver_; }

 private:
  Scene scene_;
  ForceSystem fs_;
  SystemMatrix A_;
  std::unique_ptr<LinearSolver> solver_;
  ImplicitLinearisation lin_;
  std::vector<Vec2> b_, dv_;
  std::int64_t steps_ = 0;
};

// Simulation::step as a stepper (the engine's phases go to ph.profiler).
class SimStepper {
 public:
  SimStepper(const Scene& s, const SimulationOptions& o)
      : sim_(s, o), track_newton_(o.implicit.newton_iterations != 1) {}

  void step(Phases& ph) {
    sim_.set_profiler(ph.profiler);
    const std::int64_t before = sim_.solver_summary().cg_iterations;
    const double e0 = track_newton_ ? sim_.energy().total() : 0.0;
    const bool ok = sim_.step();
    ph.cg_iterations += sim_.solver_summary().cg_iterations - before;
    if (const SolveReport* r = sim_.last_solve()) {
      ph.unconverged += r->converged ? 0 : 1;
      ph.amg_steps += r->preconditioner == Preconditioner::amg ? 1 : 0;
      if (track_newton_) {
        ph.linear_solves += r->newton_iterations;
        ph.line_search += r->line_search_evaluations;
        ph.newton_unconverged += r->newton_converged ? 0 : 1;
        ph.energy_rise_max = std::max(ph.energy_rise_max, sim_.energy().total() - e0);
      }
    }
    ph.blow_ups += ok ? 0 : 1;
    ++ph.steps;
  }

  const Scene& scene() const { return sim_.scene(); }

 private:
  Simulation sim_;
  bool track_newton_;
};

// ---------------------------------------------------------------------------------
// Prepared states, one per (n, h), shared by all benchmarks.

struct Prepared {
  Scene scene;              // make_jelly(n) at time step h after kPrepSteps implicit steps
  std::vector<Vec2> dv;     // the last of those steps' dv: the next step's warm start
  double prep_seconds = 0;  // how long preparing took (all CPUs)
  Phases prep;              // those steps' solves
};

const Prepared& prepared(Index n, double h) {
  static std::map<std::pair<Index, double>, std::unique_ptr<Prepared>> cache;
  auto& p = cache[{n, h}];
  if (!p) {
    const auto t0 = Clock::now();
    Scene scene = make_jelly(n);
    scene.params.time_step = h;
    Phases ph;
    if (g_prep_time > 0) {
      // As a default run reaches time T (the converged step): a state of the
      // run users start, not one the linearised step's energy gain has deformed.
      SimStepper sim(scene, SimulationOptions{IntegratorKind::implicit_euler, g_cpus});
      const int steps = int(std::lround(g_prep_time / h));
      for (int s = 0; s + 1 < steps; ++s) sim.step(ph);
      const std::vector<Vec2> v_before = sim.scene().particles.v;
      sim.step(ph);
      std::vector<Vec2> dv(v_before.size());
      for (std::size_t i = 0; i < dv.size(); ++i) dv[i] = sim.scene().particles.v[i] - v_before[i];
      p = std::make_unique<Prepared>(Prepared{sim.scene(), std::move(dv), seconds(t0, Clock::now()), ph});
      if (g_cg_cap > 0) p->scene.params.cg_max_iterations = double(g_cg_cap);
      return *p;
    }
    auto stepper = std::make_unique<PsysStepper>(scene, std::vector<Vec2>{}, Preconditioner::automatic);
    Arena(g_cpus, g_pin).run([&] {  // the result does not depend on the thread count
      for (int s = 0; s < kPrepSteps; ++s) stepper->step(ph);
    });
    p = std::make_unique<Prepared>(Prepared{stepper->scene(), stepper->dv(), seconds(t0, Clock::now()), ph});
    if (g_cg_cap > 0) p->scene.params.cg_max_iterations = double(g_cg_cap);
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
  for (std::size_t s = 0; s < J.of(ForceKind::spring).K.size(); ++s) {
    const auto [i, j] = sc.springs.ij[s];
    const Mat2 B = -h2 * J.of(ForceKind::spring).K[s] - h * J.of(ForceKind::spring).D[s];
    block(i, i, B);
    block(j, j, B);
    block(i, j, -B);
    block(j, i, -B);
  }
  for (std::size_t t = 0; t < J.of(ForceKind::area).K.size() / 9; ++t) {
    const auto& c = sc.triangles.ijk[t];
    for (std::size_t a = 0; a < 3; ++a)
      for (std::size_t b = 0; b < 3; ++b) block(c[a], c[b], -h2 * J.of(ForceKind::area).K[9 * t + 3 * a + b]);
  }
  for (std::size_t d = 0; d < J.of(ForceKind::drag).K.size(); ++d) {
    const Index i = sc.drags.particle[d];
    block(i, i, -h2 * J.of(ForceKind::drag).K[d] - h * J.of(ForceKind::drag).D[d]);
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
      linearise(lin_, fs_, scene_, 0.0, nullptr);
      build_triplets(scene_, lin_.J, scene_.params.time_step, triplets_, A_);
      triplets_ = {};
      triplets_.shrink_to_fit();
    }
  }

  void step(Phases& ph) {
    auto& p = scene_.particles;
    const std::size_t n = p.x.size();
    const double h = scene_.params.time_step;
    linearise(lin_, fs_, scene_, double(steps_) * h, &ph);
    const auto t3 = Clock::now();
    for (std::size_t i = 0; i < n; ++i) b_.segment<2>(2 * Eigen::Index(i)) = lin_.rhs(scene_, h, i);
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
  ImplicitLinearisation lin_;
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

// A scene's matrix and blocks at the prepared state, for the component benchmarks.
struct PsysSystem {
  PsysSystem(Index n, double h) : scene(prepared(n, h).scene), fs(scene), A(fs) {
    linearise(lin, fs, scene, 0.0, nullptr);
    b.resize(scene.particles.x.size());
    for (std::size_t i = 0; i < b.size(); ++i) b[i] = lin.rhs(scene, scene.params.time_step, i);
    J = lin.J;
    A.assemble(fs.execution(), J, scene.params.time_step);
  }
  Scene scene;
  ForceSystem fs;
  SystemMatrix A;
  ImplicitLinearisation lin;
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

void common(benchmark::State& state, Index n, double h) {
  state.SetItemsProcessed(std::int64_t(state.iterations()) * n);
  state.SetLabel("jelly n=" + std::to_string(n) + " h=" + format_h(h));
}

// ---------------------------------------------------------------------------------
// psys pieces. Args: n, threads.

void BM_PsysJacobiansAssemble(benchmark::State& state, double h) {
  PsysSystem s(Index(state.range(0)), h);
  Arena(int(state.range(1)), g_pin).run([&] {
    const ForceState st{0.0, s.scene.particles.x, s.scene.particles.v};
    for (auto _ : state) {
      s.fs.jacobians(st, s.J, JacobianMode::solver);
      s.A.assemble(s.fs.execution(), s.J, h);
      benchmark::ClobberMemory();
    }
  });
  common(state, s.A.rows(), h);
}

void BM_PsysAssemble(benchmark::State& state, double h) {
  PsysSystem s(Index(state.range(0)), h);
  Arena(int(state.range(1)), g_pin).run([&] {
    for (auto _ : state) {
      s.A.assemble(s.fs.execution(), s.J, h);
      benchmark::ClobberMemory();
    }
  });
  common(state, s.A.rows(), h);
  state.counters["blocks_per_row"] =
      (double(s.A.fixed().blocks()) + double(s.A.pairs().col.size())) / double(s.A.rows());
}

void BM_PsysSpMV(benchmark::State& state, double h) {
  PsysSystem s(Index(state.range(0)), h);
  std::vector<Vec2> y(s.b.size());
  const std::vector<Vec2>& x = s.scene.particles.v;
  Arena(int(state.range(1)), g_pin).run([&] {
    for (auto _ : state) {
      s.A.multiply(s.fs.execution(), x, y);
      benchmark::DoNotOptimize(y.data());
      benchmark::ClobberMemory();
    }
  });
  common(state, s.A.rows(), h);
  const double bytes = psys_spmv_bytes(s.A);
  state.SetBytesProcessed(std::int64_t(double(state.iterations()) * bytes));
  state.counters["bytes_per_spmv"] = bytes;
  state.counters["blocks_per_row"] =
      (double(s.A.fixed().blocks()) + double(s.A.pairs().col.size())) / double(s.A.rows());
}

// Block-Jacobi PCG with tolerance 0 for exactly kCgIterations iterations from x = 0;
// per-iteration counters divide by that count (the setup, one SpMV and the 2x2
// inverses, is included: about 1/kCgIterations of a solve).
void BM_PsysCgIteration(benchmark::State& state, double h) {
  PsysSystem s(Index(state.range(0)), h);
  ConjugateGradient cg;
  std::vector<Vec2> x(s.b.size());
  int iterations = 0;
  Arena(int(state.range(1)), g_pin).run([&] {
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
  state.SetLabel("jelly n=" + std::to_string(s.A.rows()) + " h=" + format_h(h) + ", items = particle-iterations");
  state.counters["s_per_cg_iter"] =
      benchmark::Counter(per_solve, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
  state.counters["spmv_share_bytes"] = psys_spmv_bytes(s.A) / psys_cg_iteration_bytes(s.A);
}

// One AMG-preconditioned solve of the prepared state's linearised system, from the
// prepared warm start to cg_tolerance, the hierarchy refreshed for it (set up once
// before timing): what a step's solve costs, with AMG's cycle visiting each coarse
// level `visits` times (1: a V-cycle, 2: psys's W-cycle).
void BM_PsysAmgSolve(benchmark::State& state, double h, int visits) {
  PsysSystem s(Index(state.range(0)), h);
  const Prepared& prep = prepared(Index(state.range(0)), h);
  const std::unique_ptr<LinearSolver> solver = make_linear_solver(Preconditioner::amg, visits);
  std::vector<Vec2> x(s.b.size());
  const double tol = s.scene.params.cg_tolerance;
  const int cap = int(s.scene.params.cg_max_iterations);
  CgStats st;
  Profiler prof;
  Arena(int(state.range(1)), g_pin).run([&] {
    auto start = [&] { std::copy(prep.dv.begin(), prep.dv.end(), x.begin()); };
    start();
    solver->solve(s.fs.execution(), s.A, s.b, x, tol, cap, nullptr);  // the hierarchy's setup
    for (auto _ : state) {
      start();
      st = solver->solve(s.fs.execution(), s.A, s.b, x, tol, cap, &prof);
      benchmark::DoNotOptimize(x.data());
    }
  });
  if (!st.converged) state.SkipWithError("the solve did not converge");
  common(state, s.A.rows(), h);
  state.counters["cg_iters"] = st.iterations;
  const double solves = double(std::max<benchmark::IterationCount>(1, state.iterations()));
  for (Phase p : {Phase::amg_refresh, Phase::amg_cycle, Phase::cg})
    state.counters["ms_" + std::string(to_string(p))] = 1e3 * prof.seconds(p) / solves;
}
void BM_PsysAmgSolveV(benchmark::State& state, double h) { BM_PsysAmgSolve(state, h, 1); }
void BM_PsysAmgSolveW(benchmark::State& state, double h) { BM_PsysAmgSolve(state, h, 2); }

// ---------------------------------------------------------------------------------
// Eigen pieces. Args: n, threads.

// Assembly alone: triplets pushed from the blocks + setFromTriplets (baseline a). Serial.
void BM_EigenTriplets(benchmark::State& state, double h) {
  PsysSystem s(Index(state.range(0)), h);
  EigenSystem e(s);
  for (auto _ : state) {
    build_triplets(s.scene, s.J, h, e.triplets, e.A);
    benchmark::ClobberMemory();
  }
  common(state, s.A.rows(), h);
  state.counters["nnz_per_row"] = double(e.A.nonZeros()) / double(e.A.rows());
  state.counters["triplets_per_particle"] = double(e.triplets.size()) / double(s.A.rows());
}

// Assembly alone: zero the values and coeffRef += every entry (baseline b). Serial.
void BM_EigenRefill(benchmark::State& state, double h) {
  PsysSystem s(Index(state.range(0)), h);
  EigenSystem e(s);
  for (auto _ : state) {
    refill(s.scene, s.J, h, e.A);
    benchmark::ClobberMemory();
  }
  common(state, s.A.rows(), h);
}

void BM_EigenSpMV(benchmark::State& state, double h) {
  PsysSystem s(Index(state.range(0)), h);
  EigenSystem e(s);
  set_eigen_threads(int(state.range(1)));
  const Eigen::VectorXd x = flat(s.scene.particles.v);
  Eigen::VectorXd y(x.size());
  for (auto _ : state) {
    y.noalias() = e.A * x;
    benchmark::DoNotOptimize(y.data());
    benchmark::ClobberMemory();
  }
  common(state, s.A.rows(), h);
  const double bytes = eigen_spmv_bytes(e.A);
  state.SetBytesProcessed(std::int64_t(double(state.iterations()) * bytes));
  state.counters["bytes_per_spmv"] = bytes;
  state.counters["nnz_per_row"] = double(e.A.nonZeros()) / double(e.A.rows());
}

// Eigen's CG (diagonal preconditioner) with tolerance 0 for exactly kCgIterations
// iterations from x = 0.
void BM_EigenCgIteration(benchmark::State& state, double h) {
  PsysSystem s(Index(state.range(0)), h);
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
  state.SetLabel("jelly n=" + std::to_string(s.A.rows()) + " h=" + format_h(h) + ", items = particle-iterations");
  state.counters["s_per_cg_iter"] =
      benchmark::Counter(per_solve, benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}

// ---------------------------------------------------------------------------------
// Whole steps. Args: n, threads.

// Times st->step(ph) once per iteration, starting from make() (a stepper at the
// prepared state with its warm start) and one untimed step into `first`
// (allocations, one-off setups), and starting over the same way every
// kRestartEvery steps. arena_threads: the task arena the steps run in (0: none,
// for Simulation, which has its own). Returns the last stepper.
template <class Make>
auto run_steps_with_restarts(benchmark::State& state, int arena_threads, Make&& make, Phases& ph, Phases& first) {
  decltype(make()) st;
  auto loop = [&] {
    auto restart = [&] {
      st.reset();  // the old one first: one state in memory at a time
      st = make();
      st->step(first);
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
  };
  if (arena_threads > 0)
    Arena(arena_threads, g_pin).run(loop);
  else
    loop();
  if (ph.blow_ups + first.blow_ups > 0) state.SkipWithError("blow-up");
  return st;
}

// The counters of a whole-step benchmark (see the file's comment).
void step_counters(benchmark::State& state, const Phases& ph, const Phases& first) {
  const double steps = double(std::max<std::int64_t>(1, ph.steps));
  const double firsts = double(std::max<std::int64_t>(1, first.steps));
  state.counters["cg_iters"] = double(ph.cg_iterations) / steps;
  state.counters["unconverged"] = double(ph.unconverged);
  if (ph.profiler) {  // Simulation: the engine's phase timers
    const Profiler& p = *ph.profiler;
    state.counters["ms_step"] = 1e3 * p.step_seconds() / steps;
    for (int k = 0; k < kPhaseCount; ++k) {
      const Phase phase = Phase(k);
      const bool always = phase == Phase::assembly || phase == Phase::preconditioner || phase == Phase::amg_setup ||
                          phase == Phase::amg_refresh || phase == Phase::amg_cycle || phase == Phase::cg;
      if (always || p.calls(phase) > 0)
        state.counters["ms_" + std::string(to_string(phase))] = 1e3 * p.seconds(phase) / steps;
    }
    state.counters["ms_first_step"] = 1e3 * first.profiler->step_seconds() / firsts;
    state.counters["first_ms_amg_setup"] = 1e3 * first.profiler->seconds(Phase::amg_setup) / firsts;
    return;
  }
  auto ms = [&](const char* name, double s) { state.counters[name] = 1e3 * s / steps; };
  ms("ms_step", ph.total());
  ms("ms_jacobians", ph.jacobians);
  ms("ms_forces", ph.forces);
  ms("ms_applyK", ph.apply);
  ms("ms_contacts", ph.contacts);
  ms("ms_rhs", ph.rhs);
  ms("ms_matrix", ph.build);
  if (ph.copy > 0) ms("ms_petsc_copy", ph.copy);
  if (ph.precond > 0) ms("ms_pc_setup", ph.precond);
  ms("ms_cg", ph.cg);
  ms("ms_update", ph.update);
  state.counters["ms_first_step"] = 1e3 * first.total() / firsts;
}

// Simulation::step, implicit Euler with preconditioner pc, warm start `warm` and
// `newton` linear solves a step (1: the linearised step the baselines take;
// kNewtonAuto: the converged step, psys run's default).
void BM_PsysStep(benchmark::State& state, Preconditioner pc, ImplicitSettings::WarmStart warm, double h,
                 int newton = 1) {
  const Index n = Index(state.range(0));
  const Prepared& prep = prepared(n, h);
  SimulationOptions opts{IntegratorKind::implicit_euler};
  opts.implicit.preconditioner = pc;
  opts.implicit.warm_start = warm;
  opts.implicit.newton_iterations = newton;
  opts.threads = int(state.range(1));
  opts.keep_last_good = false;
  opts.pin_threads = g_pin;
  Profiler timed, untimed;
  Phases ph, first;
  ph.profiler = &timed;
  first.profiler = &untimed;
  const auto st = run_steps_with_restarts(
      state, 0, [&] { return std::make_unique<SimStepper>(prep.scene, opts); }, ph, first);
  common(state, st->scene().particles.size(), h);
  step_counters(state, ph, first);
  if (pc == Preconditioner::automatic)
    state.counters["used_amg"] = double(ph.amg_steps) / double(std::max<std::int64_t>(1, ph.steps));
  if (newton != 1) {
    const double steps = double(std::max<std::int64_t>(1, ph.steps));
    state.counters["linear_solves"] = double(ph.linear_solves) / steps;
    state.counters["line_search"] = double(ph.line_search) / steps;
    state.counters["newton_unconverged"] = double(ph.newton_unconverged);
    state.counters["dE_max"] = ph.energy_rise_max;
  }
}

void BM_EigenStep(benchmark::State& state, EigenMode mode, double h) {
  const Index n = Index(state.range(0));
  const int threads = int(state.range(1));
  const Prepared& prep = prepared(n, h);
  set_eigen_threads(threads);
  Phases ph, first;
  const auto st = run_steps_with_restarts(
      state, threads, [&] { return std::make_unique<EigenStepper>(prep.scene, prep.dv, mode); }, ph, first);
  common(state, st->scene().particles.size(), h);
  step_counters(state, ph, first);
  state.counters["nnz_per_row"] = double(st->matrix().nonZeros()) / double(st->matrix().rows());
}

#ifdef PSYS_HAVE_PETSC
void BM_PetscStep(benchmark::State& state, bool reuse_preconditioner, double h) {
  const Index n = Index(state.range(0));
  const Prepared& prep = prepared(n, h);
  bench::petsc_initialize();  // here, on the main thread
  Phases ph, first;
  try {
    const auto st = run_steps_with_restarts(
        state, int(state.range(1)),
        [&] {
          return std::make_unique<PsysStepper>(prep.scene, prep.dv,
                                               std::make_unique<bench::PetscSolver>(reuse_preconditioner));
        },
        ph, first);
    common(state, st->scene().particles.size(), h);
    step_counters(state, ph, first);
    state.counters["petsc_levels"] = dynamic_cast<const bench::PetscSolver&>(st->solver()).levels();
  } catch (const std::exception& e) {
    state.SkipWithError(e.what());
  }
}
#endif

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
  Arena(int(state.range(0)), g_pin).run([&] {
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
// BM_Verify (see the file's comment). Arg: n.

// An upper bound of A's condition number: Gershgorin's bound of its largest
// eigenvalue over a lower bound of its smallest (A = M - h D - h^2 K with the
// solver blocks' -h D - h^2 K positive semidefinite, so lambda_min >= min mass).
double condition_bound(const SpMat& A, const Scene& sc) {
  double row_max = 0.0;
  for (Eigen::Index r = 0; r < A.outerSize(); ++r) {
    double s = 0.0;
    for (SpMat::InnerIterator it(A, r); it; ++it) s += std::abs(it.value());
    row_max = std::max(row_max, s);
  }
  const auto& m = sc.particles.mass;
  return row_max / *std::min_element(m.begin(), m.end());
}

void BM_Verify(benchmark::State& state, double h) {
  const Index n = Index(state.range(0));
  const Prepared& prep = prepared(n, h);
  const double tol = prep.scene.params.cg_tolerance;
  const int max_it = int(prep.scene.params.cg_max_iterations);
  set_eigen_threads(g_cpus);
#ifdef PSYS_HAVE_PETSC
  bench::petsc_initialize();
#endif
  std::string notes;
  bool failed = false;
  for (auto _ : state) {
    try {
      Arena(g_cpus, g_pin).run([&] {
        PsysSystem s(n, h);
        EigenSystem e(s);
        const Execution& ex = s.fs.execution();
        const double Amax = e.A.coeffs().abs().maxCoeff();
        const SpMat psysA = s.A.fixed().to_eigen() + s.A.pairs().to_eigen();
        const double matrix_diff = SpMat(e.A - psysA).coeffs().abs().maxCoeff() / Amax;
        SpMat Ab = e.A;
        refill(s.scene, s.J, h, Ab);
        const double refill_diff = SpMat(Ab - e.A).coeffs().abs().maxCoeff() / Amax;
        const double cond = condition_bound(e.A, s.scene);
        bool ok = matrix_diff < 1e-12 && refill_diff < 1e-12;

        // One solve of the prepared step's system from x = 0 each way.
        struct Solve {
          const char* name;
          std::vector<Vec2> x;
          int iterations = 0;
          bool converged = false;
        };
        std::vector<Solve> solves;
        auto zero = [&] { return std::vector<Vec2>(s.b.size(), Vec2::Zero()); };
        {
          Solve amg{"amg", zero()};
          const CgStats st = make_linear_solver(Preconditioner::amg)->solve(ex, s.A, s.b, amg.x, tol, max_it, nullptr);
          amg.iterations = st.iterations;
          amg.converged = st.converged;
          solves.push_back(std::move(amg));
          Solve bj{"bj", zero()};
          ConjugateGradient cg;
          const CgStats sb = cg.solve(ex, s.A, Preconditioner::block_jacobi, s.b, bj.x, tol, max_it);
          bj.iterations = sb.iterations;
          bj.converged = sb.converged;
          solves.push_back(std::move(bj));
        }
        {
          EigenCg ecg;
          ecg.setTolerance(tol);
          ecg.setMaxIterations(max_it);
          ecg.compute(e.A);
          Solve ea{"eigen", zero()};
          flat(ea.x) = ecg.solve(e.b);
          ea.iterations = int(ecg.iterations());
          ea.converged = ecg.info() == Eigen::Success;
          solves.push_back(std::move(ea));
        }
#ifdef PSYS_HAVE_PETSC
        {
          bench::GamgCg ksp(false);
          ksp.set_matrix(s.A);
          ksp.setup();
          std::vector<Vec2> y_petsc(s.b.size()), y_psys(s.b.size());
          ksp.multiply(s.scene.particles.v, y_petsc);
          s.A.multiply(ex, s.scene.particles.v, y_psys);
          const double spmv_diff = (flat(y_petsc) - flat(y_psys)).norm() / flat(y_psys).norm();
          state.counters["petsc_spmv_diff"] = spmv_diff;
          ok = ok && spmv_diff < 1e-12;
          Solve pe{"petsc", zero()};
          const bench::PetscSolve st = ksp.solve(s.b, pe.x, tol, max_it);
          pe.iterations = st.iterations;
          pe.converged = st.converged;
          solves.push_back(std::move(pe));
        }
#endif
        const auto ref = std::find_if(solves.begin(), solves.end(), [](const Solve& v) { return v.converged; });
        if (ref == solves.end()) {
          ok = false;
          notes += "; no solver converged";
        }
        auto res = [&](const std::vector<Vec2>& x) { return (e.b - e.A * flat(x)).norm() / e.b.norm(); };
        for (const Solve& v : solves) {
          const std::string k = v.name;
          const double r = res(v.x);
          state.counters["it_" + k] = v.iterations;
          state.counters["conv_" + k] = v.converged ? 1 : 0;
          state.counters["res_" + k] = r;
          if (ref == solves.end()) continue;
          const double dx = (flat(v.x) - flat(ref->x)).norm() / flat(ref->x).norm();
          state.counters["dx_" + k] = dx;
          if (!v.converged)
            notes += "; " + k + " did not converge in " + std::to_string(max_it);
          else if (!(r <= 2 * tol && dx <= 4 * tol * cond)) {
            ok = false;
            notes += "; " + k + " disagrees";
          }
        }

        // One whole step with a cold start, each way: from the prepared state, and
        // from it moved down so that its bottom row presses into the floor (contacts).
        auto check_step = [&](const Scene& from, const std::string& suffix) {
          SimulationOptions opts{IntegratorKind::implicit_euler};
          opts.implicit.newton_iterations = 1;  // the linearised step, as every baseline
          opts.threads = g_cpus;
          opts.keep_last_good = false;
          opts.implicit.preconditioner = Preconditioner::automatic;
          Simulation sim(from, opts);
          sim.step();
          PsysStepper mine(from, {}, Preconditioner::automatic);
          Phases ph;
          mine.step(ph);
          const bool bitwise = sim.scene().particles.x == mine.scene().particles.x &&
                               sim.scene().particles.v == mine.scene().particles.v;
          state.counters["step_bitwise" + suffix] = bitwise ? 1 : 0;
          ok = ok && bitwise;
          const Eigen::VectorXd v0 = flat(from.particles.v);
          const Eigen::VectorXd dv_sim = flat(sim.scene().particles.v) - v0;
          EigenStepper ea(from, {}, EigenMode::triplets);
          Phases eph;
          ea.step(eph);
          const double step_cond = condition_bound(ea.matrix(), from);
          auto compare = [&](const std::string& name, const Scene& sc, const Phases& p) {
            const double d = (flat(sc.particles.v) - v0 - dv_sim).norm() / dv_sim.norm();
            state.counters["step_dv_" + name + suffix] = d;
            if (p.unconverged > 0 || !sim.last_solve()->converged)
              notes += "; step" + suffix + ": " + name + " or psys did not converge";
            else if (!(d <= 4 * tol * step_cond)) {
              ok = false;
              notes += "; step" + suffix + ": " + name + " disagrees";
            }
          };
          compare("eigen", ea.scene(), eph);
#ifdef PSYS_HAVE_PETSC
          PsysStepper pe(from, {}, std::make_unique<bench::PetscSolver>(false));
          Phases pph;
          pe.step(pph);
          compare("petsc", pe.scene(), pph);
#endif
        };
        check_step(prep.scene, "");
        Scene pressed = prep.scene;
        double bottom = 1e300;
        for (std::size_t i = 0; i < pressed.particles.x.size(); ++i)
          bottom = std::min(bottom, pressed.particles.x[i].y() - pressed.particles.radius[i]);
        for (Vec2& x : pressed.particles.x) x.y() += -1.0 - bottom - 0.5 * pressed.particles.radius[0];
        check_step(pressed, "_contact");

        state.counters["matrix_rel_diff"] = matrix_diff;
        state.counters["refill_rel_diff"] = refill_diff;
        state.counters["cond_bound"] = cond;
        state.counters["prep_s"] = prep.prep_seconds;
        const double prep_steps = double(std::max<std::int64_t>(1, prep.prep.steps));
        state.counters["prep_cg_iters"] = double(prep.prep.cg_iterations) / prep_steps;
        state.counters["prep_used_amg"] = double(prep.prep.amg_steps) / prep_steps;
        failed = !ok;
      });
    } catch (const std::exception& e) {
      failed = true;
      notes += std::string("; ") + e.what();
    }
  }
  state.SetLabel("jelly n=" + std::to_string(prep.scene.particles.size()) + " h=" + format_h(h) + notes);
  if (failed) {
    g_verify_failed = true;
    state.SkipWithError(("psys and a baseline disagree (see the counters)" + notes).c_str());
  }
}

// ---------------------------------------------------------------------------------

void register_all() {
  using benchmark::RegisterBenchmark;
  auto timing = [](benchmark::internal::Benchmark* b) {
    b->Unit(benchmark::kMillisecond)->UseRealTime()->MeasureProcessCPUTime();
  };
  auto args = [&](benchmark::internal::Benchmark* b, std::int64_t n, std::int64_t t) {
    b->Args({n, t})->ArgNames({"n", "threads"});
    timing(b);
  };
  // Whole steps at the largest sizes run a fixed count; the rest run for the usual min time.
  auto step_iterations = [](benchmark::internal::Benchmark* b, std::int64_t n, bool eigen) {
    if (n >= 150000) b->Iterations(eigen ? 2 : 3);
  };

  for (double h : g_dts)
    for (std::int64_t n : g_sizes)
      RegisterBenchmark(("BM_Verify/h:" + format_h(h)).c_str(), [h](benchmark::State& s) { BM_Verify(s, h); })
          ->Arg(n)
          ->ArgName("n")
          ->Iterations(1)
          ->Unit(benchmark::kMillisecond)
          ->UseRealTime();
  for (std::int64_t t : g_threads) {
    timing(RegisterBenchmark("BM_TriadTBB", BM_TriadTBB)->Arg(t)->ArgName("threads"));
    timing(RegisterBenchmark("BM_TriadOMP", BM_TriadOMP)->Arg(t)->ArgName("threads"));
  }

  // The pieces, at the first h.
  const double h0 = g_dts.front();
  using Piece = void (*)(benchmark::State&, double);
  auto piece = [&](const char* name, Piece fn, bool parallel) {
    for (std::int64_t n : g_sizes)
      for (std::int64_t t : g_threads) {
        if (!parallel && t != g_threads.front()) continue;
        args(RegisterBenchmark((std::string(name) + "/h:" + format_h(h0)).c_str(),
                               [fn, h0](benchmark::State& s) { fn(s, h0); }),
             n, t);
      }
  };
  piece("BM_PsysJacobiansAssemble", BM_PsysJacobiansAssemble, true);
  piece("BM_PsysAssemble", BM_PsysAssemble, true);
  piece("BM_EigenTriplets", BM_EigenTriplets, false);
  piece("BM_EigenRefill", BM_EigenRefill, false);
  piece("BM_PsysSpMV", BM_PsysSpMV, true);
  piece("BM_EigenSpMV", BM_EigenSpMV, true);
  piece("BM_PsysCgIteration", BM_PsysCgIteration, true);
  piece("BM_EigenCgIteration", BM_EigenCgIteration, true);
  piece("BM_PsysAmgSolve/cycle:V", BM_PsysAmgSolveV, true);
  piece("BM_PsysAmgSolve/cycle:W", BM_PsysAmgSolveW, true);

  // Whole steps, grouped by (h, n) so that one (h, n)'s ways sit together.
  struct Way {
    std::string name;  // up to the h
    std::function<void(benchmark::State&, double)> fn;
    bool eigen;  // fewer fixed iterations at the largest sizes
  };
  using WS = ImplicitSettings::WarmStart;
  std::vector<Way> ways;
  for (Preconditioner pc : {Preconditioner::block_jacobi, Preconditioner::amg, Preconditioner::automatic})
    ways.push_back({"BM_PsysStep/pc:" + std::string(to_string(pc)),
                    [pc](benchmark::State& s, double h) { BM_PsysStep(s, pc, WS::previous, h); }, false});
  for (Preconditioner pc : {Preconditioner::block_jacobi, Preconditioner::automatic})
    ways.push_back({"BM_PsysStepExtrapolated/pc:" + std::string(to_string(pc)),
                    [pc](benchmark::State& s, double h) { BM_PsysStep(s, pc, WS::extrapolated, h); }, false});
  ways.push_back({"BM_PsysStepConverged/pc:auto",
                  [](benchmark::State& s, double h) {
                    BM_PsysStep(s, Preconditioner::automatic, WS::extrapolated, h, kNewtonAuto);
                  },
                  false});
  ways.push_back({"BM_EigenStepTriplets/pc:jacobi",
                  [](benchmark::State& s, double h) { BM_EigenStep(s, EigenMode::triplets, h); }, true});
  ways.push_back({"BM_EigenStepRefill/pc:jacobi",
                  [](benchmark::State& s, double h) { BM_EigenStep(s, EigenMode::refill, h); }, true});
#ifdef PSYS_HAVE_PETSC
  ways.push_back({"BM_PetscStep/pc:gamg", [](benchmark::State& s, double h) { BM_PetscStep(s, false, h); }, false});
  ways.push_back(
      {"BM_PetscStep/pc:gamg-reuse", [](benchmark::State& s, double h) { BM_PetscStep(s, true, h); }, false});
#endif
  for (double h : g_dts)
    for (std::int64_t n : g_sizes)
      for (const Way& w : ways)
        for (std::int64_t t : g_threads) {
          auto* b = RegisterBenchmark((w.name + "/h:" + format_h(h)).c_str(),
                                      [fn = w.fn, h](benchmark::State& s) { fn(s, h); });
          args(b, n, t);
          step_iterations(b, n, w.eigen);
        }
}

// "0.001,0.01" -> {0.001, 0.01}; false on anything else than positive finite numbers.
bool parse_dts(std::string_view s, std::vector<double>& out) {
  out.clear();
  while (!s.empty()) {
    const auto comma = s.find(',');
    const std::string item(s.substr(0, comma));
    char* end = nullptr;
    const double h = std::strtod(item.c_str(), &end);
    if (item.empty() || *end != '\0' || !std::isfinite(h) || h <= 0) return false;
    out.push_back(h);
    s = comma == std::string_view::npos ? std::string_view{} : s.substr(comma + 1);
  }
  return !out.empty();
}

constexpr const char* kPsysHelp =
    "psys_bench_implicit: the implicit step on jelly against Eigen and PETSc baselines.\n"
    "  --psys_sizes=10000,50000,200000   jelly particle counts\n"
    "  --psys_dts=0.001,0.01,0.05        step sizes h\n"
    "  --psys_threads=1,2                thread counts\n"
    "  --psys_triad_mib=64               size of each triad array [MiB]\n"
    "  --psys_pin                        pin threads to CPUs\n"
    "  --psys_prep_time=T                benchmark from the jelly at time T (0.4: landing), reached\n"
    "                                    by psys's default (converged) step, instead of after 20\n"
    "                                    linearised steps\n"
    "  --psys_cg_max_iterations=N        the timed steps' CG iteration cap (default: the scene's,\n"
    "                                    1000): lets a baseline that stops at 1000 converge\n"
#ifdef PSYS_HAVE_PETSC
    "PETSc baseline: on (BM_PetscStep; PETSC_OPTIONS reaches KSPSetFromOptions)\n"
#else
    "PETSc baseline: off (PETSc was not found when this was built)\n"
#endif
    "Google Benchmark's flags:\n";

}  // namespace

int main(int argc, char** argv) {
  g_cpus = std::max(1, int(std::thread::hardware_concurrency()));
  bool dts_ok = true;
  const bool flags_ok = psys::bench::initialize(argc, argv, g_sizes, g_threads, g_pin, [&](std::string_view a) {
    if (auto m = psys::bench::flag_value(a, "--psys_prep_time=")) {
      g_prep_time = std::stod(std::string(*m));
      return true;
    }
    if (auto m = psys::bench::flag_value(a, "--psys_cg_max_iterations=")) {
      g_cg_cap = std::stoll(std::string(*m));
      return g_cg_cap > 0;
    }
    if (auto m = psys::bench::flag_value(a, "--psys_triad_mib=")) {
      g_triad_mib = std::size_t(std::stoull(std::string(*m)));
      return true;
    }
    if (auto d = psys::bench::flag_value(a, "--psys_dts=")) {
      if (!parse_dts(*d, g_dts)) {
        std::fprintf(stderr, "--psys_dts: expected positive numbers separated by commas, got '%.*s'\n", int(d->size()),
                     d->data());
        dts_ok = false;
      }
      return true;
    }
    if (a == "--help") std::fputs(kPsysHelp, stdout);  // then Google Benchmark's help, which exits
    return false;
  });
  if (!flags_ok || !dts_ok) return 1;
  if (g_pin) pin_openmp_threads();
  register_all();
  benchmark::AddCustomContext("psys_pinning",
                              g_pin ? "on (TBB arena slot i -> i-th allowed CPU, OpenMP thread i -> CPU i)" : "off");
  benchmark::AddCustomContext("psys_cpus", std::to_string(g_cpus));
#ifdef PSYS_HAVE_PETSC
  benchmark::AddCustomContext("psys_petsc", "PETSc " + std::to_string(PETSC_VERSION_MAJOR) + "." +
                                                std::to_string(PETSC_VERSION_MINOR) + "." +
                                                std::to_string(PETSC_VERSION_SUBMINOR) + " (KSPCG + PCGAMG, serial)");
#else
  benchmark::AddCustomContext("psys_petsc", "not built (PETSc not found)");
#endif
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
#ifdef PSYS_HAVE_PETSC
  psys::bench::petsc_finalize();
#endif
  if (g_verify_failed) {
    std::fprintf(stderr, "BM_Verify: psys and a baseline disagree\n");
    return 1;
  }
  return 0;
}
