// Preconditioned conjugate gradients (Hestenes-Stiefel with a symmetric
// preconditioner P ~ A^-1), three passes per iteration:
//   1. q = A p and p.q                        (one row gather)
//   2. x += a p, r -= a q, z = P r, r.r, r.z  (one fused streaming pass)
//   3. p = z + b p
// Every reduction is a fixed-block sum, so the iterates do not depend on threads.
#include <Eigen/LU>  // Matrix2d::inverse
#include <cmath>
#include <optional>

#include "parallel.hpp"
#include "psys/implicit.hpp"
#include "psys/profile.hpp"

namespace psys {

std::string_view to_string(Preconditioner p) {
  switch (p) {
    case Preconditioner::none: return "none";
    case Preconditioner::jacobi: return "jacobi";
    case Preconditioner::block_jacobi: return "block-jacobi";
  }
  return "?";
}

CgStats ConjugateGradient::solve(const Execution& stage_ex, const SystemMatrix& A, Preconditioner pc,
                                 std::span<const Vec2> b, std::span<Vec2> x, double tolerance, int max_iterations,
                                 Profiler* profiler) {
  // A CG pass moves about 4x the bytes per row that a force stage moves per
  // particle (the SpMV reads ~9 blocks of 36 B a row), so it pays for a fork-join
  // from a quarter of the stages' threshold (4096 rows by default).
  Execution ex = stage_ex;
  ex.serial_below = stage_ex.serial_below / 4;
  const std::size_t n = std::size_t(A.rows());
  r_.resize(n);
  z_.resize(n);
  p_.resize(n);
  q_.resize(n);
  inv_diag_.resize(n);

  // Preconditioner (0 for locked particles: that keeps r, z and p at 0 there),
  // the filtered initial residual r = b - A x, z = P r, p = z.
  std::optional<PhaseScope> timed(std::in_place, profiler, Phase::preconditioner);
  detail::for_ranges(ex, n, [&](std::size_t bgn, std::size_t end) {
    for (std::size_t i = bgn; i < end; ++i) {
      if (A.locked(Index(i))) {
        inv_diag_[i].setZero();
        x[i].setZero();
        continue;
      }
      const Mat2& d = A.diagonal(Index(i));
      switch (pc) {
        case Preconditioner::none: inv_diag_[i].setIdentity(); break;
        case Preconditioner::jacobi: inv_diag_[i] = Vec2(1.0 / d(0, 0), 1.0 / d(1, 1)).asDiagonal(); break;
        case Preconditioner::block_jacobi: inv_diag_[i] = d.inverse(); break;
      }
    }
  });
  timed.emplace(profiler, Phase::cg);
  A.multiply(ex, x, q_);
  const Eigen::Array3d init = detail::deterministic_sum(ex, n, [&](std::size_t bgn, std::size_t end) {
    Eigen::Array3d s = Eigen::Array3d::Zero();  // b.b, r.r, r.z
    for (std::size_t i = bgn; i < end; ++i) {
      if (A.locked(Index(i))) {
        r_[i].setZero();
        z_[i].setZero();
        p_[i].setZero();
        continue;
      }
      r_[i] = b[i] - q_[i];
      z_[i] = inv_diag_[i] * r_[i];
      p_[i] = z_[i];
      s += Eigen::Array3d(b[i].squaredNorm(), r_[i].squaredNorm(), r_[i].dot(z_[i]));
    }
    return s;
  });
  const double b_norm = std::sqrt(init[0]);
  if (b_norm == 0.0) {  // A x = 0 has the solution 0
    for (std::size_t i = 0; i < n; ++i) x[i].setZero();
    return {0, 0.0, true};
  }
  const double target = tolerance * b_norm;
  double rr = init[1], rz = init[2];
  CgStats st;
  while (st.iterations < max_iterations && std::sqrt(rr) > target) {
    const double pq = detail::deterministic_sum(
        ex, n, [&](std::size_t bgn, std::size_t end) { return A.multiply_rows(p_, q_, Index(bgn), Index(end)); });
    if (!(pq > 0.0)) break;  // A is not positive definite along p (or NaN): give up, unconverged
    const double alpha = rz / pq;
    const Eigen::Array2d sums = detail::deterministic_sum(ex, n, [&](std::size_t bgn, std::size_t end) {
      Eigen::Array2d s = Eigen::Array2d::Zero();  // r.r, r.z
      for (std::size_t i = bgn; i < end; ++i) {
        x[i] += alpha * p_[i];
        r_[i] -= alpha * q_[i];
        z_[i] = inv_diag_[i] * r_[i];
        s += Eigen::Array2d(r_[i].squaredNorm(), r_[i].dot(z_[i]));
      }
      return s;
    });
    ++st.iterations;
    rr = sums[0];
    if (std::sqrt(rr) <= target) break;
    const double beta = sums[1] / rz;
    rz = sums[1];
    detail::for_ranges(ex, n, [&](std::size_t bgn, std::size_t end) {
      for (std::size_t i = bgn; i < end; ++i) p_[i] = z_[i] + beta * p_[i];
    });
  }
  st.relative_residual = std::sqrt(rr) / b_norm;
  st.converged = std::sqrt(rr) <= target;
  return st;
}

}  // namespace psys
