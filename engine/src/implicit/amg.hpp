// Smoothed-aggregation algebraic multigrid for the implicit step's 2x2 block
// system A = M - h D - h^2 K, used as a CG preconditioner (one W-cycle per
// iteration).
//
// The hierarchy, level 0 being the SystemMatrix itself:
//   - Aggregates: greedy standard aggregation (Vanek, Mandel & Brezina) on the
//     block graph of A: a node whose neighbours are all free seeds an aggregate
//     of itself and its neighbours; the rest join the neighbouring aggregate
//     they have the most connections to; what is still left forms aggregates of
//     its own. Every nonzero block is a strong connection (threshold 0), so the
//     aggregates depend only on A's pattern. Locked particles and nodes with no
//     neighbour belong to no aggregate (the smoother alone handles them).
//   - Tentative prolongator T from the near-null space of rigid translations:
//     T_ia = (w_i / |w_a|) I for i in aggregate a, where w is the translation's
//     weight (1 on level 0, |w_a| on the next): orthonormal columns.
//   - Smoothed prolongator P = (I - omega D^-1 A) T, omega = 4 / (3 lambda_p),
//     lambda_p an estimate of the top of the spectrum of D^-1 A (D: the 2x2
//     diagonal blocks) by power iteration.
//   - Coarse operator A_c = R A P with R = P^T (Galerkin), in block CSR.
//   - Below kCoarseRows rows: a dense Cholesky factor of the coarsest operator.
// The cycle smooths with a Chebyshev polynomial in D^-1 A over
// [kChebyshevLower lambda, lambda], the same before and after the coarse
// correction, lambda the smaller of two certain bounds of the spectrum of D^-1 A:
//   - Gershgorin's, max_i sum_j |D_i^-1 A_ij|_inf;
//   - the pairwise bound 1 + max_i lambda_max(D_i^-1 S_i), S_i = sum_{j != i} C_ij,
//     C_ij = |sym A_ij| + |skew A_ij| I (matrix absolute value). Since
//     2 x_i^T A_ij x_j <= x_i^T C_ij x_i + x_j^T C_ij x_j for every pair,
//     x^T A x <= sum_i x_i^T (D_i + S_i) x_i. On a spring network, whose
//     off-diagonal blocks are -(positive semi-definite) and sum to the diagonal
//     less the mass, this is below 2; Gershgorin's counts a diagonal spring's
//     block twice (its inf-norm), about 3.4 on the jelly against a true top of 2.0
//     and a pairwise 2.6.
// Such a polynomial smoother is self-adjoint in the A inner product and, since
// lambda certainly bounds the spectrum, contracting, so the cycle is a symmetric
// positive definite operator and PCG stays valid. A coarse operator that is
// merely SPD (not exact) keeps it SPD as well.
//
// The cycle visits each level coarse_visits times per visit of the one above (a
// W-cycle for 2, the default), but the coarsest, solved exactly, once: the second visit
// corrects what the first left of the coarse error.
//
// What is rebuilt when: setup() (aggregates, T, and the patterns of P, R, A P
// and every coarse operator) whenever A's pattern changes: after a topology
// change or a reorder, and on every solve with repulsion pairs, whose pattern
// is new each step. refresh() (P's values, the coarse operators, smoother
// bounds, the coarse factor) on every solve: the values of A change every step,
// and a hierarchy that is a function of the current matrix alone keeps a resumed
// run bit-identical to an uninterrupted one.
//
// The cycle reads single-precision copies of every operator it applies (the
// finest level's values, P, R and the coarse operators, made by refresh() from
// the double ones; 20 instead of 36 bytes a block) with double vectors and sums:
// the cycle streams these matrices, and a float product takes about 60 % of a
// double one's time (the landing 50k jelly). Rounding
// keeps every operator's symmetry (R stays P's transpose, each coarse operator
// its mirror), so the cycle is still a symmetric positive definite operator;
// CG's own products and the hierarchy's construction stay in double.
//
// Every loop writes disjoint rows with sums in a fixed order, and the cycle has
// no reductions: the preconditioner is bit-identical for any thread count.
#pragma once

#include <Eigen/Cholesky>
#include <cstdint>
#include <span>
#include <vector>

#include "psys/execution.hpp"
#include "psys/implicit.hpp"

namespace psys::detail {

using Mat2f = Eigen::Matrix2f;

// A block CSR matrix that need not be square (prolongators and restrictions).
struct BlockRows {
  Index rows = 0, cols = 0;
  std::vector<Index> start = {0};  // [rows + 1]
  std::vector<Index> col;          // increasing within a row
  std::vector<Mat2> val;
  std::vector<Mat2f> val_f;  // val in single precision, for the cycle (Amg::refresh)
  Index blocks() const { return Index(col.size()); }
  // The slot of (r, c), which must be in the pattern.
  Index slot(Index r, Index c) const;
};

class Amg {
 public:
  // Rows at or below which a level is the coarsest, solved by its Cholesky factor.
  static constexpr Index kCoarseRows = 64;
  // Coarsening stops if a level would keep more than this fraction of its rows.
  static constexpr double kMinCoarsening = 0.7;
  static constexpr int kMaxLevels = 16;
  // The Chebyshev smoother: its degree and the lower end of its interval. Degree 1
  // is damped block-Jacobi, weight 1 / (0.55 lambda). Degree 2 takes fewer
  // iterations (21 against 30 a step on the landing 50k jelly, h = 0.01) but two
  // more products per cycle: no faster.
  static constexpr int kChebyshevDegree = 1;
  static constexpr double kChebyshevLower = 0.1;
  // Visits of each coarse level per visit of the level above (by default 2, a
  // W-cycle; 1 is a V-cycle).
  explicit Amg(int coarse_visits = 2) : coarse_visits_(coarse_visits) {}
  // A coarsest level too large to factor (poor coarsening) is smoothed instead,
  // with a polynomial of this degree.
  static constexpr Index kDenseMaxRows = 1024;
  static constexpr int kCoarseSmootherDegree = 8;
  // The prolongator's omega = 4 / (3 lambda_p), lambda_p from power iterations on
  // D^-1 A times a margin (never above the Gershgorin bound). An estimate is not
  // safe for the smoother: from below, it can leave the polynomial's interval and
  // lose positive definiteness (measured: margin 1.0 diverged on a 65k jelly),
  // so the smoother uses the Gershgorin bound, which is certain. The prolongator is
  // free to be anything; an estimate is just better there (26 iterations against
  // 39 with Gershgorin's at 65k). Four iterations do as well as twelve.
  static constexpr int kPowerIterations = 4;
  static constexpr double kLambdaMargin = 1.1;

  // Brings the hierarchy up to date with A's values (and with its pattern, if that
  // changed). Times setup and refresh into `profiler` (if any).
  void update(const Execution& ex, const SystemMatrix& A, Profiler* profiler);
  // For another matrix of the same pattern (a Newton iteration of the same step):
  // only the finest level's smoother (D^-1 and its bound) and single-precision
  // copy are brought up to A's values; P and the coarse operators stay those of
  // the last update(), which keeps the cycle symmetric positive definite (any
  // SPD coarse operator does).
  // A changed pattern falls back to update().
  void update_finest(const Execution& ex, const SystemMatrix& A, Profiler* profiler);
  void reset();
  // z = B r: one cycle from z = 0. r must be 0 at locked particles; z is.
  void apply(const Execution& ex, std::span<const Vec2> r, std::span<Vec2> z);

  int levels() const { return int(levels_.size()); }
  // The smoother's bound of the spectrum of D^-1 A on a level (after an update).
  double smoother_bound(int level) const { return levels_[std::size_t(level)].lambda; }
  Index rows(int level) const { return levels_[std::size_t(level)].n; }
  // Blocks of every level's operator over those of level 0.
  double operator_complexity() const;

 private:
  struct Level {
    Index n = 0;
    BlockRows A;                   // levels >= 1; level 0 is the SystemMatrix
    std::vector<Index> diag_slot;  // levels >= 1: slot of (i, i) in A
    std::vector<Mat2> inv_diag;    // D^-1 (0 at locked particles)
    double lambda = 1.0;           // the smoother's: a certain bound of the spectrum of D^-1 A
    // Towards the next level (all but the coarsest):
    std::vector<Index> aggregate;  // [n] aggregate of row i, -1 for none
    std::vector<double> t;         // [n] T_i = t_i I in column aggregate[i]
    BlockRows P, R, AP;
    std::vector<Index> r_from_p;  // [R blocks] the slot of P that R's slot transposes
    // Where refresh() adds each term: T's block of row i (-1: none); per row (of P,
    // A P, the next level's A) the start of its terms, and each term's slot.
    std::vector<Index> p_diag, p_terms, p_slot, ap_terms, ap_slot, ac_terms, ac_slot;
    std::vector<Index> ac_mirror;  // [next level's A blocks] below its diagonal: the slot of the transpose
    // Cycle vectors (levels >= 1 own b and x; level 0 uses the caller's r and z;
    // levels visited again own the second visit's right-hand side and correction).
    std::vector<Vec2> b, x, res, d, q, again_b, again_x;
  };

  void setup(const SystemMatrix& A);
  void refresh(const Execution& ex);
  // Level l's D^-1 and smoother bound (lambda); returns the bound.
  double refresh_smoother(const Execution& ex, std::size_t l);
  void cycle(const Execution& ex, std::size_t l, std::span<const Vec2> b, std::span<Vec2> x);
  // Chebyshev smoothing of A_l x = b from x (0 if zero_guess). With
  // leave_residual, res holds b - A x on return.
  void smooth(const Execution& ex, std::size_t l, std::span<const Vec2> b, std::span<Vec2> x, bool zero_guess,
              int degree, bool leave_residual);
  double estimate_lambda(const Execution& ex, std::size_t l);
  // res -= A_l d.
  void subtract_product(const Execution& ex, std::size_t l);
  // fn(column, block) over row i's blocks of level l's operator (filtered: level 0
  // skips locked columns; locked rows have none).
  template <class Fn>
  void for_row(std::size_t l, Index i, Fn&& fn) const;
  // y_i = (A_l x)_i over rows [b, e).
  void multiply_rows(std::size_t l, std::span<const Vec2> x, std::span<Vec2> y, Index b, Index e) const;
  // The same with the single-precision operator (the cycle's).
  void multiply_rows_single(std::size_t l, std::span<const Vec2> x, std::span<Vec2> y, Index b, Index e) const;
  // The single-precision copy of level l's operator (level 0: of the
  // SystemMatrix's values). refresh() rounds P and R where it computes them.
  void round_operator(const Execution& ex, std::size_t l);
  bool locked(std::size_t l, Index i) const { return l == 0 && fine_->locked(i); }
  const Mat2& diagonal(std::size_t l, Index i) const {
    return l == 0 ? fine_->diagonal(i) : levels_[l].A.val[levels_[l].diag_slot[i]];
  }

  int coarse_visits_;
  const SystemMatrix* fine_ = nullptr;
  std::uint64_t pattern_version_ = ~std::uint64_t{0};
  bool had_pairs_ = false;
  std::vector<Level> levels_;
  Eigen::LLT<Eigen::MatrixXd> coarse_factor_;
  bool coarse_factored_ = false;
  Eigen::VectorXd coarse_rhs_;
  std::vector<Mat2f> fine_fixed_f_, fine_pairs_f_;  // the SystemMatrix's values in single precision
};

}  // namespace psys::detail
