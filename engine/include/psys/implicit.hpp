// The implicit (backward) Euler step's linear algebra: the system matrix
//   A = M - h D - h^2 K
// in 2x2 block CSR, filled from the solver Jacobian blocks (JacobianMode::solver,
// so A is symmetric positive definite), a preconditioned conjugate gradient
// solver, its preconditioners (diagonal ones, and smoothed-aggregation algebraic
// multigrid in implicit/amg.hpp), and LinearSolver, the one seam between the
// integrator and all of this. Locked particles are removed by the constraint
// filter: their rows and columns act as the identity and their unknowns stay 0.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <span>
#include <string_view>
#include <vector>

#include "psys/block_csr.hpp"
#include "psys/execution.hpp"
#include "psys/forces.hpp"
#include "psys/scene.hpp"

namespace psys {

class Profiler;

// automatic: block-Jacobi while it is cheap, algebraic multigrid while it is not
// (kAutoProbeEvery below).
enum class Preconditioner { none, jacobi, block_jacobi, amg, automatic };
inline constexpr int kPreconditionerCount = 5;
std::string_view to_string(Preconditioner p);  // none, jacobi, block-jacobi, amg, auto

// A = M - h D - h^2 K. The pattern of the fixed topology (diagonal and the
// element kinds' couplings) is built once and its values refilled each step through precomputed
// slots; repulsion pairs, which change every step, form a second, off-diagonal
// matrix rebuilt each step from the pair list (their diagonal parts go into the
// fixed matrix's diagonal).
//
// Assembly is a row gather: row i adds, in a fixed order, its particle's diagonal
// terms and the blocks of every element (in the order of the force kinds' table)
// and pair it belongs to, writing only row i's slots; serial element kinds (drag
// springs) follow in index order. Rows run in parallel without conflicts, and the
// result does not depend on the thread count.
class SystemMatrix {
 public:
  // Over the force system's scene and element incidences (ForceSystem::incidence),
  // which it must outlive.
  explicit SystemMatrix(const ForceSystem& forces);
  ~SystemMatrix();
  SystemMatrix(SystemMatrix&&) noexcept;
  // assemble() calls it when the force system's topology changed (its
  // rebuild_topology() after a change of elements or particles) or a kind's
  // elements started to act.
  void rebuild_pattern();
  // Changes whenever rebuild_pattern() runs (the pairs' pattern is new every assemble).
  std::uint64_t pattern_version() const { return pattern_version_; }

  // A = M - h D - h^2 K with K from J and D from `damping` if given (else from J):
  // the Newton iterations take the damping blocks of the start of the step.
  void assemble(const Execution& ex, const JacobianBlocks& J, double h, const JacobianBlocks* damping = nullptr);

  // Single precision: multiply() uses float copies of the values (made by
  // assemble), 20 instead of 36 bytes per block, with double vectors and sums.
  // The operator is then the float-rounded matrix (relative change ~1e-7 per value).
  void set_single_precision(bool on) { single_ = on; }
  bool single_precision() const { return single_; }

  // y = A x with the constraint filter: rows of locked particles give 0. (Columns
  // need no filter while x is 0 at locked particles, as in CG.)
  void multiply(const Execution& ex, std::span<const Vec2> x, std::span<Vec2> y) const;
  // y = A x over rows [begin, end) and the sum of x_i . y_i over them (CG's p.Ap).
  double multiply_rows(std::span<const Vec2> x, std::span<Vec2> y, Index begin, Index end) const;
  // The same for this pattern with other, single-precision values, one per block
  // of fixed() and of pairs() (the AMG cycle's copy of A).
  double multiply_rows(std::span<const Eigen::Matrix2f> fixed_val, std::span<const Eigen::Matrix2f> pairs_val,
                       std::span<const Vec2> x, std::span<Vec2> y, Index begin, Index end) const;

  const BlockCsr& fixed() const { return fixed_; }
  const BlockCsr& pairs() const { return pairs_; }
  const Mat2& diagonal(Index i) const { return fixed_.val[diag_slot_[i]]; }
  bool locked(Index i) const { return scene_.particles.locked[i] != 0; }
  Index rows() const { return fixed_.rows; }
  // The filtered matrix, dense (tests and small systems): locked rows and columns
  // are the identity.
  Eigen::MatrixXd to_dense() const;

 private:
  const ForceSystem& forces_;
  const Scene& scene_;
  std::uint64_t pattern_version_ = 0;
  std::uint64_t topology_version_ = 0;  // forces_'s, when the pattern was built
  BlockCsr fixed_, pairs_;
  bool single_ = false;
  std::vector<Eigen::Matrix2f> fixed_f_, pairs_f_;  // float copies of the values (single precision)
  std::vector<Index> diag_slot_;                    // [particles] slot of block (i, i)
  // Per element kind in the pattern: the slot of every block it adds
  // (system_matrix.cpp).
  struct ElementSlots;
  std::unique_ptr<ElementSlots> slots_;
  ForceMask pattern_kinds_;  // the element kinds whose couplings the pattern holds
};

struct CgStats {
  int iterations = 0;
  double relative_residual = 0.0;  // |b - A x| / |b| (recursive residual) at the end
  bool converged = true;
  Preconditioner preconditioner = Preconditioner::block_jacobi;  // the one used (at the end, for automatic)
};

namespace detail {
class Amg;
}

// Preconditioned conjugate gradients on a SystemMatrix. All dot products are
// fixed-block sums added in order, so the iterates are bit-identical for any thread
// count. Scratch vectors are kept across solves.
class ConjugateGradient {
 public:
  ConjugateGradient();
  ~ConjugateGradient();
  // Solves A x = b to |r| <= tolerance |b| with a diagonal preconditioner (none,
  // jacobi, block-jacobi). x holds the initial guess (warm start) on entry; its
  // locked entries are set to 0, as are b's. Times the preconditioner and the
  // iterations into `profiler` (if any).
  CgStats solve(const Execution& ex, const SystemMatrix& A, Preconditioner pc, std::span<const Vec2> b,
                std::span<Vec2> x, double tolerance, int max_iterations, Profiler* profiler = nullptr);
  // The same with one cycle of `amg` (already refreshed for A) as the preconditioner.
  CgStats solve(const Execution& ex, const SystemMatrix& A, detail::Amg& amg, std::span<const Vec2> b,
                std::span<Vec2> x, double tolerance, int max_iterations, Profiler* profiler = nullptr);

 private:
  template <class Precondition>
  CgStats iterate(const Execution& ex, const SystemMatrix& A, std::span<const Vec2> b, std::span<Vec2> x,
                  double tolerance, int max_iterations, Profiler* profiler, Precondition&& precondition);
  std::vector<Vec2> r_, z_, p_, q_;
  std::vector<Mat2> inv_diag_;
};

// The implicit step's linear solve, A dv = b: everything between the integrator
// and the linear algebra (matrix storage, preconditioner, Krylov method) is behind
// this one interface, so another backend (a sparse direct solve, PETSc) plugs in
// here without touching the integrator.
class LinearSolver {
 public:
  virtual ~LinearSolver() = default;
  // Solves A x = b to |b - A x| <= tolerance |b|, starting from the guess in x.
  // A's values are new on every call; its pattern_version() says when the pattern is.
  virtual CgStats solve(const Execution& ex, const SystemMatrix& A, std::span<const Vec2> b, std::span<Vec2> x,
                        double tolerance, int max_iterations, Profiler* profiler) = 0;
  // Another solve within the same step (a Newton iteration), on a matrix of the
  // same pattern with new values: the preconditioner the last solve() used, kept
  // as it was built where that stays valid (AMG's hierarchy, only its finest
  // smoother refreshed), and no part in the automatic choice, which stays a
  // function of each step's first solve. By default, a solve like any other.
  virtual CgStats solve_again(const Execution& ex, const SystemMatrix& A, std::span<const Vec2> b, std::span<Vec2> x,
                              double tolerance, int max_iterations, Profiler* profiler) {
    return solve(ex, A, b, x, tolerance, max_iterations, profiler);
  }
  // Forgets everything built for earlier matrices and choices made on them.
  virtual void reset() = 0;
  // What a checkpoint must carry for a resumed run to continue bit for bit (the
  // automatic choice), and putting it back.
  virtual std::vector<double> carried_state() const { return {}; }
  virtual void restore_carried_state(std::span<const double> s) { (void)s; }
};

// The linearisation of one implicit Euler step at the scene's state (x0, v0) at
// time t with step h, as ImplicitEuler::step makes it: the smooth forces f0 and
// their solver blocks J at (x0, v0) and K v0; penalty plane contacts linearised at
// the predicted position x0 + h v0 (their forces contact_f go to the right-hand
// side, their blocks into J.particle_K). Right-hand side b = h (f0 + h K v0) + h f_c.
// Public so that the benchmarks' baselines solve the engine's own system.
struct ImplicitLinearisation {
  JacobianBlocks J, contact_J;
  std::vector<Vec2> f, Kv, predicted, contact_f;
  bool contacts = false;  // plane contacts are active

  // Over the forces in `active` (active_forces(scene), which the step has found).
  // `after_stage`, if set, is called after each of its four stages: the blocks,
  // the forces, K v0, the contacts (benchmarks time them).
  void compute(ForceSystem& forces, const Scene& scene, ForceMask active, double t, double h,
               const std::function<void()>& after_stage = {});
  // Row i of b (0 for a locked particle).
  Vec2 rhs(const Scene& scene, double h, std::size_t i) const {
    if (scene.particles.locked[i]) return Vec2::Zero();
    Vec2 b = Vec2(h * (f[i] + h * Kv[i]));
    if (contacts) b += h * contact_f[i];
    return b;
  }
};

// Preconditioner::automatic (linear_solver.cpp says how): each solve takes the
// method whose running average cost is lower; while on AMG, block-Jacobi is tried
// again every kAutoProbeEvery solves or up to four times as rarely.
inline constexpr int kAutoProbeEvery = 25;
// Its cost model, in block-Jacobi iterations (measured on the jelly at 50k, 2
// threads: one block-Jacobi iteration 0.56 ms, an AMG refresh 10 ms, a V-cycle
// 1.5 ms): an AMG solve of k iterations costs kAmgRefreshCost + kAmgIterationCost
// k, plus kAmgSetupCost when the matrix has repulsion pairs (a new pattern each
// solve, so AMG also sets up its hierarchy: gas at 20k, 100k and 200k, h =
// 0.05-0.1, 2 threads: 49, 24 and 37 block-Jacobi iterations); before any AMG
// solve, k is taken as kAmgIterationsGuess.
inline constexpr double kAmgRefreshCost = 18.0;
inline constexpr double kAmgSetupCost = 36.0;
inline constexpr double kAmgIterationCost = 3.7;
inline constexpr double kAmgIterationsGuess = 10.0;

// Preconditioned CG with the given preconditioner (automatic included). AMG
// visits each coarse level amg_coarse_visits times per visit of the level above:
// 2 is a W-cycle (psys's), 1 a V-cycle (for comparison in the benchmarks).
inline constexpr int kAmgCoarseVisits = 2;
std::unique_ptr<LinearSolver> make_linear_solver(Preconditioner pc, int amg_coarse_visits = kAmgCoarseVisits);

}  // namespace psys
