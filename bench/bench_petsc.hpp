// The PETSc baseline of bench_implicit.cpp: PETSc's CG (KSPCG) with its smoothed-
// aggregation algebraic multigrid (PCGAMG) on a copy of psys's assembled system
// matrix. Built only when CMake finds PETSc (PSYS_HAVE_PETSC).
//
// One process, no mpirun: PETSc runs on PETSC_COMM_SELF (MPI singleton), so its
// linear algebra is serial whatever the benchmark's thread count. PETSc is
// initialised lazily by the first GamgCg (petsc_finalize() at the end of main);
// PETSC_OPTIONS in the environment reaches KSPSetFromOptions, for experiments
// (e.g. PETSC_OPTIONS="-pc_gamg_threshold 0.02 -mg_levels_ksp_max_it 2").
#pragma once

#include <petscksp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "psys/implicit.hpp"

namespace psys::bench {

inline void petsc_check(PetscErrorCode e, const char* call) {
  if (e != 0)
    throw std::runtime_error(std::string("PETSc: ") + call + " failed (error " + std::to_string(int(e)) + ")");
}
#define PSYS_PETSC(call) ::psys::bench::petsc_check((call), #call)

inline bool& petsc_initialized() {
  static bool on = false;
  return on;
}
// Call from the main thread (PetscInitialize initialises MPI).
inline void petsc_initialize() {
  if (petsc_initialized()) return;
  PSYS_PETSC(PetscInitializeNoArguments());
  petsc_initialized() = true;
}
inline void petsc_finalize() {
  if (!petsc_initialized()) return;
  PetscFinalize();
  petsc_initialized() = false;
}

struct PetscSolve {
  int iterations = 0;
  bool converged = false;
  double relative_residual = 0.0;  // PETSc's last true residual norm / |b|
  int reason = 0;                  // KSPConvergedReason
};

// KSPCG + PCGAMG on A = M - h D - h^2 K, copied from a SystemMatrix: MATSEQAIJ with
// block size 2, the fixed matrix plus the repulsion pairs, locked rows and columns
// as the identity (SystemMatrix::to_dense()), marked SPD, with the near-null space
// of the two rigid translations (what psys's AMG uses; also GAMG's default for
// block size 2). CG stops at |b - A x| <= tolerance |b| (unpreconditioned norm, as
// psys and Eigen do), from the guess in x.
//
// reuse_preconditioner: GAMG is set up for the first matrix (and again after a
// pattern change) and kept for later values (KSPSetReusePreconditioner);
// otherwise it is set up anew for every matrix.
class GamgCg {
 public:
  explicit GamgCg(bool reuse_preconditioner) : reuse_(reuse_preconditioner) {
    petsc_initialize();
    PSYS_PETSC(KSPCreate(PETSC_COMM_SELF, &ksp_));
    PSYS_PETSC(KSPSetType(ksp_, KSPCG));
    PSYS_PETSC(KSPSetNormType(ksp_, KSP_NORM_UNPRECONDITIONED));
    PSYS_PETSC(KSPSetInitialGuessNonzero(ksp_, PETSC_TRUE));
    PC pc;
    PSYS_PETSC(KSPGetPC(ksp_, &pc));
    PSYS_PETSC(PCSetType(pc, PCGAMG));
    PSYS_PETSC(KSPSetFromOptions(ksp_));
  }
  ~GamgCg() {
    KSPDestroy(&ksp_);
    destroy_matrix();
  }
  GamgCg(const GamgCg&) = delete;
  GamgCg& operator=(const GamgCg&) = delete;

  // A's current values (and pattern, if it changed) into the PETSc matrix.
  void set_matrix(const SystemMatrix& A) {
    if (pattern_changed(A)) create(A);
    PSYS_PETSC(MatZeroEntries(A_));
    const BlockCsr* parts[] = {&A.fixed(), &A.pairs()};
    for (PetscInt i = 0; i < PetscInt(A.rows()); ++i) {
      if (A.locked(Index(i))) {
        const PetscScalar one[4] = {1, 0, 0, 1};
        PSYS_PETSC(MatSetValuesBlocked(A_, 1, &i, 1, &i, one, ADD_VALUES));
        continue;
      }
      for (const BlockCsr* m : parts) {
        if (m->rows == 0) continue;
        cols_.clear();
        vals_.clear();
        const Index begin = m->row_start[std::size_t(i)], end = m->row_start[std::size_t(i) + 1];
        for (Index s = begin; s < end; ++s)
          if (!A.locked(m->col[std::size_t(s)])) cols_.push_back(PetscInt(m->col[std::size_t(s)]));
        const std::size_t k = cols_.size();
        if (k == 0) continue;
        vals_.resize(4 * k);  // 2 x 2k, row-major (MatSetValuesBlocked's default)
        std::size_t j = 0;
        for (Index s = begin; s < end; ++s) {
          if (A.locked(m->col[std::size_t(s)])) continue;
          const Mat2& B = m->val[std::size_t(s)];
          for (int a = 0; a < 2; ++a)
            for (int b = 0; b < 2; ++b) vals_[std::size_t(a) * 2 * k + 2 * j + std::size_t(b)] = B(a, b);
          ++j;
        }
        PSYS_PETSC(MatSetValuesBlocked(A_, 1, &i, PetscInt(k), cols_.data(), vals_.data(), ADD_VALUES));
      }
    }
    PSYS_PETSC(MatAssemblyBegin(A_, MAT_FINAL_ASSEMBLY));
    PSYS_PETSC(MatAssemblyEnd(A_, MAT_FINAL_ASSEMBLY));
    if (new_pattern_) {
      PSYS_PETSC(MatSetOption(A_, MAT_SPD, PETSC_TRUE));
      PSYS_PETSC(MatSetOption(A_, MAT_SPD_ETERNAL, PETSC_TRUE));
      PSYS_PETSC(MatSetOption(A_, MAT_NEW_NONZERO_LOCATION_ERR, PETSC_TRUE));
    }
  }

  // Sets GAMG up for the current matrix (unless reused): KSPSetUp and PCSetUp
  // (KSPSetUp alone does not redo the PC for new values of the same matrix;
  // KSPSolve would, inside its own timing).
  void setup() {
    PC pc;
    PSYS_PETSC(KSPSetUp(ksp_));
    PSYS_PETSC(KSPGetPC(ksp_, &pc));
    PSYS_PETSC(PCSetUp(pc));
    if (new_pattern_) {
      PSYS_PETSC(KSPSetReusePreconditioner(ksp_, reuse_ ? PETSC_TRUE : PETSC_FALSE));
      new_pattern_ = false;
    }
  }

  // Solves A x = b from the guess in x (both per particle, as psys's vectors).
  PetscSolve solve(std::span<const Vec2> b, std::span<Vec2> x, double tolerance, int max_iterations) {
    PSYS_PETSC(KSPSetTolerances(ksp_, tolerance, 0.0, PETSC_DEFAULT, max_iterations));
    PSYS_PETSC(VecPlaceArray(b_, b.data()->data()));
    PSYS_PETSC(VecPlaceArray(x_, x.data()->data()));
    PetscReal b_norm = 0, r_norm = 0;
    PSYS_PETSC(VecNorm(b_, NORM_2, &b_norm));
    PSYS_PETSC(KSPSolve(ksp_, b_, x_));
    PSYS_PETSC(VecResetArray(b_));
    PSYS_PETSC(VecResetArray(x_));
    PetscSolve r;
    PetscInt it = 0;
    KSPConvergedReason reason;
    PSYS_PETSC(KSPGetIterationNumber(ksp_, &it));
    PSYS_PETSC(KSPGetConvergedReason(ksp_, &reason));
    PSYS_PETSC(KSPGetResidualNorm(ksp_, &r_norm));
    r.iterations = int(it);
    r.reason = int(reason);
    r.converged = reason > 0;
    r.relative_residual = b_norm > 0 ? double(r_norm / b_norm) : 0.0;
    return r;
  }

  // y = A x with the PETSc matrix (checks).
  void multiply(std::span<const Vec2> x, std::span<Vec2> y) {
    PSYS_PETSC(VecPlaceArray(b_, x.data()->data()));
    PSYS_PETSC(VecPlaceArray(x_, y.data()->data()));
    PSYS_PETSC(MatMult(A_, b_, x_));
    PSYS_PETSC(VecResetArray(b_));
    PSYS_PETSC(VecResetArray(x_));
  }

  // GAMG's levels (after a setup).
  int levels() const {
    PC pc;
    PetscInt n = 0;
    PSYS_PETSC(KSPGetPC(ksp_, &pc));
    PSYS_PETSC(PCMGGetLevels(pc, &n));
    return int(n);
  }

 private:
  bool pattern_changed(const SystemMatrix& A) const {
    if (!A_ || source_ != &A || version_ != A.pattern_version() || locked_.size() != std::size_t(A.rows())) return true;
    for (Index i = 0; i < A.rows(); ++i)
      if (locked_[std::size_t(i)] != (A.locked(i) ? 1 : 0)) return true;
    return pair_start_ != A.pairs().row_start || pair_col_ != A.pairs().col;
  }

  void create(const SystemMatrix& A) {
    destroy_matrix();
    source_ = &A;
    version_ = A.pattern_version();
    pair_start_ = A.pairs().row_start;
    pair_col_ = A.pairs().col;
    const PetscInt n = PetscInt(A.rows());
    locked_.resize(std::size_t(n));
    std::vector<PetscInt> nnz(std::size_t(2 * n));  // per scalar row: 2 per block (an upper bound)
    Index free_rows = 0;
    for (Index i = 0; i < n; ++i) {
      locked_[std::size_t(i)] = A.locked(i) ? 1 : 0;
      free_rows += A.locked(i) ? 0 : 1;
      const BlockCsr& f = A.fixed();
      PetscInt blocks = PetscInt(f.row_start[std::size_t(i) + 1] - f.row_start[std::size_t(i)]);
      if (A.pairs().rows > 0) blocks += PetscInt(pair_start_[std::size_t(i) + 1] - pair_start_[std::size_t(i)]);
      nnz[std::size_t(2 * i)] = nnz[std::size_t(2 * i + 1)] = 2 * std::max<PetscInt>(blocks, 1);
    }
    PSYS_PETSC(MatCreate(PETSC_COMM_SELF, &A_));
    PSYS_PETSC(MatSetSizes(A_, 2 * n, 2 * n, 2 * n, 2 * n));
    PSYS_PETSC(MatSetType(A_, MATSEQAIJ));
    PSYS_PETSC(MatSetBlockSize(A_, 2));
    PSYS_PETSC(MatSeqAIJSetPreallocation(A_, 0, nnz.data()));
    // Near-null space: the rigid translations of the free particles, orthonormal.
    Vec t[2];
    for (int d = 0; d < 2; ++d) {
      PSYS_PETSC(VecCreateSeq(PETSC_COMM_SELF, 2 * n, &t[d]));
      PetscScalar* v;
      PSYS_PETSC(VecGetArray(t[d], &v));
      const double w = free_rows > 0 ? 1.0 / std::sqrt(double(free_rows)) : 0.0;
      for (PetscInt i = 0; i < n; ++i) {
        v[2 * i + d] = A.locked(Index(i)) ? 0.0 : w;
        v[2 * i + 1 - d] = 0.0;
      }
      PSYS_PETSC(VecRestoreArray(t[d], &v));
    }
    MatNullSpace near;
    PSYS_PETSC(MatNullSpaceCreate(PETSC_COMM_SELF, PETSC_FALSE, 2, t, &near));
    PSYS_PETSC(MatSetNearNullSpace(A_, near));
    PSYS_PETSC(MatNullSpaceDestroy(&near));
    PSYS_PETSC(VecDestroy(&t[0]));
    PSYS_PETSC(VecDestroy(&t[1]));
    PSYS_PETSC(VecCreateSeqWithArray(PETSC_COMM_SELF, 2, 2 * n, nullptr, &b_));
    PSYS_PETSC(VecCreateSeqWithArray(PETSC_COMM_SELF, 2, 2 * n, nullptr, &x_));
    PSYS_PETSC(KSPSetOperators(ksp_, A_, A_));
    // A new pattern needs a new preconditioner even when reusing (setup() restores).
    PSYS_PETSC(KSPSetReusePreconditioner(ksp_, PETSC_FALSE));
    new_pattern_ = true;
  }

  void destroy_matrix() {
    MatDestroy(&A_);
    VecDestroy(&b_);
    VecDestroy(&x_);
  }

  bool reuse_;
  KSP ksp_ = nullptr;
  Mat A_ = nullptr;
  Vec b_ = nullptr, x_ = nullptr;  // no storage of their own: psys's arrays are placed in them
  const SystemMatrix* source_ = nullptr;
  std::uint64_t version_ = 0;
  std::vector<Index> pair_start_, pair_col_;
  std::vector<std::uint8_t> locked_;
  bool new_pattern_ = false;
  std::vector<PetscInt> cols_;
  std::vector<PetscScalar> vals_;
};

// PETSc's GAMG-preconditioned CG behind psys's LinearSolver: the seam an
// implicit-step backend plugs into (ImplicitEuler would take it unchanged). Keeps
// the time of the copy into PETSc's matrix and of GAMG's set-up apart.
class PetscSolver final : public LinearSolver {
 public:
  explicit PetscSolver(bool reuse_preconditioner) : ksp_(reuse_preconditioner) {}
  CgStats solve(const Execution&, const SystemMatrix& A, std::span<const Vec2> b, std::span<Vec2> x, double tolerance,
                int max_iterations, Profiler*) override {
    using Clock = std::chrono::steady_clock;
    const auto t0 = Clock::now();
    ksp_.set_matrix(A);
    const auto t1 = Clock::now();
    ksp_.setup();
    const auto t2 = Clock::now();
    const PetscSolve r = ksp_.solve(b, x, tolerance, max_iterations);
    copy_seconds += std::chrono::duration<double>(t1 - t0).count();
    setup_seconds += std::chrono::duration<double>(t2 - t1).count();
    return CgStats{r.iterations, r.relative_residual, r.converged, Preconditioner::none};
  }
  void reset() override {}
  int levels() const { return ksp_.levels(); }
  double copy_seconds = 0.0, setup_seconds = 0.0;  // accumulated over solves

 private:
  GamgCg ksp_;
};

}  // namespace psys::bench
