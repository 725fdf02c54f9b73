#include "implicit/amg.hpp"

#include <Eigen/LU>  // Matrix2d::inverse
#include <algorithm>
#include <cmath>

#include "parallel.hpp"
#include "psys/profile.hpp"

namespace psys::detail {

Index BlockRows::slot(Index r, Index c) const {
  const auto b = col.begin() + start[r], e = col.begin() + start[r + 1];
  return Index(std::lower_bound(b, e, c) - col.begin());
}

namespace {

// The induced infinity norm of a 2x2 block (the largest absolute row sum).
double inf_norm(const Mat2& B) {
  return std::max(std::abs(B(0, 0)) + std::abs(B(0, 1)), std::abs(B(1, 0)) + std::abs(B(1, 1)));
}

// Appends to `out` the sorted, distinct values of `cols` (which it sorts).
void append_unique(std::vector<Index>& cols, std::vector<Index>& out) {
  std::sort(cols.begin(), cols.end());
  cols.erase(std::unique(cols.begin(), cols.end()), cols.end());
  out.insert(out.end(), cols.begin(), cols.end());
}

// The top eigenvalue of a 2x2 matrix with real, non-negative eigenvalues (D^-1 S,
// D symmetric positive definite, S positive semi-definite).
double top_eigenvalue(const Mat2& Q) {
  const double tr = Q.trace(), det = Q.determinant();
  return 0.5 * (tr + std::sqrt(std::max(0.0, tr * tr - 4.0 * det)));
}

// C = |G_s| + |G_k| I for an off-diagonal block G = G_s + G_k (symmetric and skew
// parts), |G_s| the matrix absolute value: 2 x^T G y <= x^T C x + y^T C y for all
// x, y. For a symmetric 2x2 G_s, |G_s| = (G_s^2 + |det G_s| I) / (|l1| + |l2|),
// |l1| + |l2| = sqrt(tr(G_s^2) + 2 |det G_s|).
Mat2 pair_majorant(const Mat2& G) {
  const Mat2 sym = 0.5 * (G + G.transpose());
  const double skew = 0.5 * std::abs(G(0, 1) - G(1, 0));
  const Mat2 sq = sym * sym;
  const double det = std::abs(sym.determinant());
  const double sum = std::sqrt(sq.trace() + 2.0 * det);
  Mat2 C = sum > 0.0 ? Mat2((sq + det * Mat2::Identity()) / sum) : Mat2::Zero();
  C.diagonal().array() += skew;
  return C;
}

}  // namespace

template <class Fn>
void Amg::for_row(std::size_t l, Index i, Fn&& fn) const {
  if (l > 0) {
    const BlockRows& A = levels_[l].A;
    for (Index k = A.start[i]; k < A.start[i + 1]; ++k) fn(A.col[k], A.val[k]);
    return;
  }
  if (fine_->locked(i)) return;
  for (const BlockCsr* M : {&fine_->fixed(), &fine_->pairs()}) {
    if (M->row_start.empty()) continue;  // no pairs assembled yet
    for (Index k = M->row_start[i]; k < M->row_start[i + 1]; ++k)
      if (!fine_->locked(M->col[k])) fn(M->col[k], M->val[k]);
  }
}

namespace {

// y_i = (A x)_i over rows [b, e) of a level's operator, with its values `val`
// (double, or the cycle's single-precision copy).
template <class Block>
void multiply_block_rows(const BlockRows& A, const std::vector<Block>& val, std::span<const Vec2> x, std::span<Vec2> y,
                         Index b, Index e) {
  for (Index i = b; i < e; ++i) {
    Vec2 acc = Vec2::Zero();
    for (Index k = A.start[i]; k < A.start[i + 1]; ++k) acc += val[k].template cast<double>() * x[A.col[k]];
    y[i] = acc;
  }
}

// `to` = `from` rounded to single precision.
void round_values(const Execution& ex, const std::vector<Mat2>& from, std::vector<Mat2f>& to) {
  to.resize(from.size());
  for_ranges(ex, from.size(), [&](std::size_t b, std::size_t e) {
    for (std::size_t k = b; k < e; ++k) to[k] = from[k].cast<float>();
  });
}

}  // namespace

void Amg::multiply_rows(std::size_t l, std::span<const Vec2> x, std::span<Vec2> y, Index b, Index e) const {
  if (l == 0) {
    fine_->multiply_rows(x, y, b, e);
    return;
  }
  multiply_block_rows(levels_[l].A, levels_[l].A.val, x, y, b, e);
}

void Amg::multiply_rows_single(std::size_t l, std::span<const Vec2> x, std::span<Vec2> y, Index b, Index e) const {
  if (l == 0) {
    fine_->multiply_rows(fine_fixed_f_, fine_pairs_f_, x, y, b, e);
    return;
  }
  multiply_block_rows(levels_[l].A, levels_[l].A.val_f, x, y, b, e);
}

void Amg::round_operator(const Execution& ex, std::size_t l) {
  if (l > 0) {
    round_values(ex, levels_[l].A.val, levels_[l].A.val_f);
    return;
  }
  round_values(ex, fine_->fixed().val, fine_fixed_f_);
  round_values(ex, fine_->pairs().val, fine_pairs_f_);
}

void Amg::reset() {
  fine_ = nullptr;
  pattern_version_ = ~std::uint64_t{0};
  had_pairs_ = false;
  levels_.clear();
  coarse_factored_ = false;
}

void Amg::update(const Execution& ex, const SystemMatrix& A, Profiler* profiler) {
  const bool pairs = A.pairs().blocks() > 0;
  if (fine_ != &A || A.pattern_version() != pattern_version_ || pairs || had_pairs_ || levels_.empty() ||
      levels_[0].n != A.rows()) {
    const PhaseScope timed(profiler, Phase::amg_setup);
    fine_ = &A;
    pattern_version_ = A.pattern_version();
    had_pairs_ = pairs;
    setup(A);
  }
  const PhaseScope timed(profiler, Phase::amg_refresh);
  refresh(ex);
}

void Amg::setup(const SystemMatrix& A) {
  levels_.clear();
  levels_.emplace_back();
  levels_[0].n = A.rows();
  std::vector<double> w(std::size_t(A.rows()), 1.0);  // translation weights on the current level
  std::vector<Index> adj_start, adj, cols, mark, pos;
  for (std::size_t l = 0; levels_.size() < std::size_t(kMaxLevels); ++l) {
    const Index n = levels_[l].n;
    if (n <= kCoarseRows) break;

    // The block graph: each row's distinct neighbours (no self loop).
    adj_start.assign(1, 0);
    adj.clear();
    for (Index i = 0; i < n; ++i) {
      cols.clear();
      for_row(l, i, [&](Index j, const Mat2&) {
        if (j != i) cols.push_back(j);
      });
      append_unique(cols, adj);
      adj_start.push_back(Index(adj.size()));
    }
    auto neighbours = [&](Index i) {
      return std::span<const Index>(adj.data() + adj_start[i], std::size_t(adj_start[i + 1] - adj_start[i]));
    };

    // Aggregates (depending on the pattern only).
    std::vector<Index> agg(std::size_t(n), -1);
    Index na = 0;
    for (Index i = 0; i < n; ++i) {  // 1: a node with no aggregated neighbour seeds one of its neighbourhood
      const auto nb = neighbours(i);
      if (nb.empty() || agg[i] >= 0) continue;
      if (std::any_of(nb.begin(), nb.end(), [&](Index j) { return agg[j] >= 0; })) continue;
      agg[i] = na;
      for (Index j : nb) agg[j] = na;
      ++na;
    }
    const std::vector<Index> seeded = agg;
    for (Index i = 0; i < n; ++i) {  // 2: the rest join the seeded aggregate they touch most often
      const auto nb = neighbours(i);
      if (nb.empty() || agg[i] >= 0) continue;
      Index best = -1, best_count = 0;
      for (Index j : nb) {
        const Index a = seeded[j];
        if (a < 0) continue;
        const Index count = Index(std::count_if(nb.begin(), nb.end(), [&](Index k) { return seeded[k] == a; }));
        if (count > best_count || (count == best_count && a < best)) best = a, best_count = count;
      }
      agg[i] = best;
    }
    for (Index i = 0; i < n; ++i) {  // 3: what is left forms aggregates with its free neighbours
      const auto nb = neighbours(i);
      if (nb.empty() || agg[i] >= 0) continue;
      agg[i] = na;
      for (Index j : nb)
        if (agg[j] < 0) agg[j] = na;
      ++na;
    }
    if (na == 0 || double(na) > kMinCoarsening * double(n)) break;

    Level& L = levels_[l];
    L.aggregate = std::move(agg);
    // Tentative prolongator: orthonormal columns of the translation weights.
    std::vector<double> norm2(std::size_t(na), 0.0);
    for (Index i = 0; i < n; ++i)
      if (L.aggregate[i] >= 0) norm2[L.aggregate[i]] += w[i] * w[i];
    L.t.assign(std::size_t(n), 0.0);
    for (Index i = 0; i < n; ++i)
      if (L.aggregate[i] >= 0) L.t[i] = w[i] / std::sqrt(norm2[L.aggregate[i]]);
    w.resize(std::size_t(na));
    for (Index a = 0; a < na; ++a) w[a] = std::sqrt(norm2[a]);

    // P = (I - omega D^-1 A) T: row i has the aggregates of i and of its neighbours.
    // The slots that each term of a refresh adds into are recorded here, in the
    // order refresh() visits the terms, so that a refresh never searches.
    BlockRows& P = L.P;
    P = BlockRows{n, na, {0}, {}, {}, {}};
    pos.assign(std::size_t(na), -1);
    L.p_diag.assign(std::size_t(n), -1);
    L.p_terms = {0};
    L.p_slot.clear();
    for (Index i = 0; i < n; ++i) {
      cols.clear();
      for_row(l, i, [&](Index j, const Mat2&) {
        if (L.aggregate[j] >= 0) cols.push_back(L.aggregate[j]);
      });
      const Index begin = P.blocks();
      append_unique(cols, P.col);
      for (Index k = begin; k < P.blocks(); ++k) pos[P.col[k]] = k;
      if (L.aggregate[i] >= 0) L.p_diag[i] = pos[L.aggregate[i]];
      for_row(l, i, [&](Index j, const Mat2&) {
        if (L.aggregate[j] >= 0) L.p_slot.push_back(pos[L.aggregate[j]]);
      });
      L.p_terms.push_back(Index(L.p_slot.size()));
      P.start.push_back(P.blocks());
    }
    P.val.resize(P.col.size());

    // R = P^T, rows in increasing order of P's rows.
    BlockRows& R = L.R;
    R = BlockRows{na, n, std::vector<Index>(std::size_t(na) + 1, 0), std::vector<Index>(P.col.size()), {}, {}};
    for (Index c : P.col) ++R.start[c + 1];
    for (Index a = 0; a < na; ++a) R.start[a + 1] += R.start[a];
    L.r_from_p.resize(P.col.size());
    {
      std::vector<Index> next(R.start.begin(), R.start.end() - 1);
      for (Index i = 0; i < n; ++i)
        for (Index k = P.start[i]; k < P.start[i + 1]; ++k) {
          const Index s = next[P.col[k]]++;
          R.col[s] = i;
          L.r_from_p[s] = k;
        }
    }
    R.val.resize(R.col.size());

    // A P: row i has the columns of P's rows of i's neighbours (and i).
    BlockRows& AP = L.AP;
    AP = BlockRows{n, na, {0}, {}, {}, {}};
    mark.assign(std::size_t(na), -1);
    L.ap_terms = {0};
    L.ap_slot.clear();
    for (Index i = 0; i < n; ++i) {
      cols.clear();
      for_row(l, i, [&](Index j, const Mat2&) {
        for (Index k = P.start[j]; k < P.start[j + 1]; ++k)
          if (mark[P.col[k]] != i) mark[P.col[k]] = i, cols.push_back(P.col[k]);
      });
      std::sort(cols.begin(), cols.end());
      const Index begin = AP.blocks();
      AP.col.insert(AP.col.end(), cols.begin(), cols.end());
      for (Index k = begin; k < AP.blocks(); ++k) pos[AP.col[k]] = k;
      for_row(l, i, [&](Index j, const Mat2&) {
        for (Index k = P.start[j]; k < P.start[j + 1]; ++k) L.ap_slot.push_back(pos[P.col[k]]);
      });
      L.ap_terms.push_back(Index(L.ap_slot.size()));
      AP.start.push_back(AP.blocks());
    }
    AP.val.resize(AP.col.size());

    // The coarse operator R (A P).
    levels_.emplace_back();
    Level& C = levels_[l + 1];
    Level& F = levels_[l];
    F.ac_terms = {0};
    F.ac_slot.clear();
    C.n = na;
    C.A = BlockRows{na, na, {0}, {}, {}, {}};
    mark.assign(std::size_t(na), -1);
    for (Index a = 0; a < na; ++a) {
      cols.clear();
      for (Index k = F.R.start[a]; k < F.R.start[a + 1]; ++k) {
        const Index i = F.R.col[k];
        for (Index m = F.AP.start[i]; m < F.AP.start[i + 1]; ++m)
          if (mark[F.AP.col[m]] != a) mark[F.AP.col[m]] = a, cols.push_back(F.AP.col[m]);
      }
      std::sort(cols.begin(), cols.end());
      const Index begin = C.A.blocks();
      C.A.col.insert(C.A.col.end(), cols.begin(), cols.end());
      for (Index k = begin; k < C.A.blocks(); ++k) pos[C.A.col[k]] = k;
      for (Index k = F.R.start[a]; k < F.R.start[a + 1]; ++k) {
        const Index i = F.R.col[k];
        for (Index m = F.AP.start[i]; m < F.AP.start[i + 1]; ++m) F.ac_slot.push_back(pos[F.AP.col[m]]);
      }
      F.ac_terms.push_back(Index(F.ac_slot.size()));
      C.A.start.push_back(C.A.blocks());
    }
    C.A.val.resize(C.A.col.size());
    C.diag_slot.resize(std::size_t(na));
    for (Index a = 0; a < na; ++a) C.diag_slot[a] = C.A.slot(a, a);
    F.ac_mirror.assign(C.A.col.size(), -1);
    for (Index a = 0; a < na; ++a)
      for (Index k = C.A.start[a]; k < C.A.start[a + 1] && C.A.col[k] < a; ++k)
        F.ac_mirror[k] = C.A.slot(C.A.col[k], a);
  }
  for (Level& L : levels_) {
    const std::size_t n = std::size_t(L.n);
    L.inv_diag.resize(n);
    L.res.resize(n);
    L.d.resize(n);
    L.q.resize(n);
    if (&L != &levels_[0]) {
      L.b.resize(n);
      L.x.resize(n);
      if (coarse_visits_ > 1 && &L != &levels_.back()) {
        L.again_b.resize(n);
        L.again_x.resize(n);
      }
    }
  }
  levels_.back().aggregate.clear();  // the coarsest has no next level
  coarse_factored_ = false;
}

void Amg::update_finest(const Execution& ex, const SystemMatrix& A, Profiler* profiler) {
  if (fine_ != &A || A.pattern_version() != pattern_version_ || A.pairs().blocks() > 0 || had_pairs_ ||
      levels_.empty() || levels_[0].n != A.rows())
    return update(ex, A, profiler);
  const PhaseScope timed(profiler, Phase::amg_refresh);
  refresh_smoother(ex, 0);
  round_operator(ex, 0);
}

double Amg::refresh_smoother(const Execution& ex, std::size_t l) {
  Level& L = levels_[l];
  // D^-1, and per row the two bounds of the spectrum of D^-1 A (amg.hpp): Gershgorin's
  // sum_j |D_i^-1 A_ij|_inf and the pairwise 1 + lambda_max(D_i^-1 S_i).
  const Eigen::Array2d bounds = deterministic_max(ex, std::size_t(L.n), [&](std::size_t row) {
    const Index i = Index(row);
    if (locked(l, i)) {
      L.inv_diag[i].setZero();
      return Eigen::Array2d(0.0, 0.0);
    }
    L.inv_diag[i] = diagonal(l, i).inverse();
    double gershgorin = 0.0;
    Mat2 S = Mat2::Zero();
    for_row(l, i, [&](Index j, const Mat2& B) {
      gershgorin += inf_norm(L.inv_diag[i] * B);
      if (j != i) S += pair_majorant(B);
    });
    return Eigen::Array2d(gershgorin, 1.0 + top_eigenvalue(L.inv_diag[i] * S));
  });
  // (D^-1 A has trace 2n, so its top eigenvalue is at least 1.)
  L.lambda = std::max(1.0, bounds.minCoeff());
  return L.lambda;
}

void Amg::refresh(const Execution& ex) {
  for (std::size_t l = 0; l < levels_.size(); ++l) {
    Level& L = levels_[l];
    const std::size_t n = std::size_t(L.n);
    const double gershgorin = refresh_smoother(ex, l);
    if (l + 1 == levels_.size()) break;
    const double lambda_p = std::min(gershgorin, std::max(1.0, kLambdaMargin * estimate_lambda(ex, l)));

    // P = T - omega D^-1 A T.
    const double omega = 4.0 / (3.0 * lambda_p);
    BlockRows& P = L.P;
    for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
      for (Index i = Index(b); i < Index(e); ++i) {
        for (Index k = P.start[i]; k < P.start[i + 1]; ++k) P.val[k].setZero();
        if (P.start[i] == P.start[i + 1]) continue;
        if (L.p_diag[i] >= 0) P.val[L.p_diag[i]].diagonal().array() += L.t[i];
        const Mat2 scaled = -omega * L.inv_diag[i];
        Index term = L.p_terms[i];
        for_row(l, i, [&](Index j, const Mat2& B) {
          if (L.aggregate[j] >= 0) P.val[L.p_slot[term++]] += (L.t[j] * scaled) * B;
        });
      }
    });
    BlockRows& R = L.R;
    for_ranges(ex, R.val.size(), [&](std::size_t b, std::size_t e) {
      for (std::size_t k = b; k < e; ++k) R.val[k] = P.val[L.r_from_p[k]].transpose();
    });
    round_values(ex, P.val, P.val_f);
    round_values(ex, R.val, R.val_f);
    BlockRows& AP = L.AP;
    for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
      for (Index i = Index(b); i < Index(e); ++i) {
        for (Index k = AP.start[i]; k < AP.start[i + 1]; ++k) AP.val[k].setZero();
        Index term = L.ap_terms[i];
        for_row(l, i, [&](Index j, const Mat2& B) {
          for (Index k = P.start[j]; k < P.start[j + 1]; ++k) AP.val[L.ap_slot[term++]] += B * P.val[k];
        });
      }
    });
    BlockRows& Ac = levels_[l + 1].A;
    for_ranges(ex, std::size_t(Ac.rows), [&](std::size_t b, std::size_t e) {
      for (Index a = Index(b); a < Index(e); ++a) {
        for (Index k = Ac.start[a]; k < Ac.start[a + 1]; ++k) Ac.val[k].setZero();
        Index term = L.ac_terms[a];
        for (Index k = R.start[a]; k < R.start[a + 1]; ++k) {
          const Index i = R.col[k];
          for (Index m = AP.start[i]; m < AP.start[i + 1]; ++m, ++term)
            if (AP.col[m] >= a) Ac.val[L.ac_slot[term]] += R.val[k] * AP.val[m];
        }
      }
    });
    // A_c is symmetric: its lower triangle is the upper one's transpose (which
    // halves the work, and makes it exactly symmetric).
    for_ranges(ex, std::size_t(Ac.rows), [&](std::size_t b, std::size_t e) {
      for (Index a = Index(b); a < Index(e); ++a)
        for (Index k = Ac.start[a]; k < Ac.start[a + 1] && Ac.col[k] < a; ++k)
          Ac.val[k] = Ac.val[L.ac_mirror[k]].transpose();
    });
  }

  for (std::size_t l = 0; l < levels_.size(); ++l) round_operator(ex, l);

  // The coarsest level's Cholesky factor (the filtered operator: identity at locked rows).
  const std::size_t last = levels_.size() - 1;
  const Level& C = levels_[last];
  coarse_factored_ = false;
  if (C.n <= kDenseMaxRows) {
    Eigen::MatrixXd dense = Eigen::MatrixXd::Zero(2 * C.n, 2 * C.n);
    for (Index i = 0; i < C.n; ++i) {
      if (locked(last, i)) dense.block<2, 2>(2 * i, 2 * i).setIdentity();
      for_row(last, i, [&](Index j, const Mat2& B) { dense.block<2, 2>(2 * i, 2 * j) += B; });
    }
    coarse_factor_.compute(dense);
    coarse_factored_ = coarse_factor_.info() == Eigen::Success;
    coarse_rhs_.resize(2 * C.n);
  }
}

void Amg::apply(const Execution& stage_ex, std::span<const Vec2> r, std::span<Vec2> z) {
  // As CG's passes: parallel from a quarter of the stages' threshold.
  Execution ex = stage_ex;
  ex.serial_below = stage_ex.serial_below / 4;
  cycle(ex, 0, r, z);
}

void Amg::cycle(const Execution& ex, std::size_t l, std::span<const Vec2> b, std::span<Vec2> x) {
  Level& L = levels_[l];
  if (l + 1 == levels_.size()) {
    if (!coarse_factored_) {
      smooth(ex, l, b, x, true, l == 0 ? kChebyshevDegree : kCoarseSmootherDegree, false);
      return;
    }
    for (Index i = 0; i < L.n; ++i) coarse_rhs_.segment<2>(2 * i) = b[i];
    coarse_factor_.solveInPlace(coarse_rhs_);
    for (Index i = 0; i < L.n; ++i) x[i] = coarse_rhs_.segment<2>(2 * i);
    return;
  }
  smooth(ex, l, b, x, true, kChebyshevDegree, true);
  Level& C = levels_[l + 1];
  for_ranges(ex, std::size_t(C.n), [&](std::size_t bg, std::size_t e) {  // b_c = R (b - A x)
    for (Index a = Index(bg); a < Index(e); ++a) {
      Vec2 acc = Vec2::Zero();
      for (Index k = L.R.start[a]; k < L.R.start[a + 1]; ++k) acc += L.R.val_f[k].cast<double>() * L.res[L.R.col[k]];
      C.b[a] = acc;
    }
  });
  cycle(ex, l + 1, C.b, C.x);
  if (l + 2 < levels_.size())  // the coarsest is solved exactly: once is enough
    for (int visit = 1; visit < coarse_visits_; ++visit) {
      // x_c += cycle(b_c - A_c x_c)
      for_ranges(ex, std::size_t(C.n), [&](std::size_t bg, std::size_t e) {
        multiply_rows_single(l + 1, C.x, C.again_b, Index(bg), Index(e));
        for (std::size_t a = bg; a < e; ++a) C.again_b[a] = C.b[a] - C.again_b[a];
      });
      cycle(ex, l + 1, C.again_b, C.again_x);
      for_ranges(ex, std::size_t(C.n), [&](std::size_t bg, std::size_t e) {
        for (std::size_t a = bg; a < e; ++a) C.x[a] += C.again_x[a];
      });
    }
  for_ranges(ex, std::size_t(L.n), [&](std::size_t bg, std::size_t e) {  // x += P x_c
    for (Index i = Index(bg); i < Index(e); ++i)
      for (Index k = L.P.start[i]; k < L.P.start[i + 1]; ++k) x[i] += L.P.val_f[k].cast<double>() * C.x[L.P.col[k]];
  });
  smooth(ex, l, b, x, false, kChebyshevDegree, false);
}

// Chebyshev iteration (Saad, Iterative Methods, alg. 12.1) on D^-1 A over
// [kChebyshevLower lambda, lambda]: res tracks b - A x through res -= A d.
void Amg::smooth(const Execution& ex, std::size_t l, std::span<const Vec2> b, std::span<Vec2> x, bool zero_guess,
                 int degree, bool leave_residual) {
  Level& L = levels_[l];
  const std::size_t n = std::size_t(L.n);
  const double theta = 0.5 * L.lambda * (1.0 + kChebyshevLower), delta = 0.5 * L.lambda * (1.0 - kChebyshevLower);
  const double sigma = theta / delta;
  double rho = 1.0 / sigma;
  std::vector<Vec2>& res = L.res;
  std::vector<Vec2>& d = L.d;
  auto residual = [&] {  // res = b - A x
    for_ranges(ex, n, [&](std::size_t bg, std::size_t e) {
      multiply_rows_single(l, x, res, Index(bg), Index(e));
      for (std::size_t i = bg; i < e; ++i) res[i] = b[i] - res[i];
    });
  };
  if (degree == 1) {  // damped block-Jacobi, without the recurrence's vectors
    if (!zero_guess) residual();
    const std::span<const Vec2> r = zero_guess ? b : std::span<const Vec2>(res);
    for_ranges(ex, n, [&](std::size_t bg, std::size_t e) {
      for (std::size_t i = bg; i < e; ++i) {
        const Vec2 step = L.inv_diag[i] * r[i] / theta;
        x[i] = zero_guess ? step : Vec2(x[i] + step);
      }
    });
    if (leave_residual) residual();
    return;
  }
  if (zero_guess) {
    for_ranges(ex, n, [&](std::size_t bg, std::size_t e) {
      for (std::size_t i = bg; i < e; ++i) {
        res[i] = b[i];
        d[i] = L.inv_diag[i] * b[i] / theta;
        x[i] = d[i];
      }
    });
  } else {
    residual();
    for_ranges(ex, n, [&](std::size_t bg, std::size_t e) {
      for (std::size_t i = bg; i < e; ++i) {
        d[i] = L.inv_diag[i] * res[i] / theta;
        x[i] += d[i];
      }
    });
  }
  for (int k = 1; k < degree; ++k) {
    subtract_product(ex, l);
    const double rho_next = 1.0 / (2.0 * sigma - rho);
    const double keep = rho_next * rho, gain = 2.0 * rho_next / delta;
    for_ranges(ex, n, [&](std::size_t bg, std::size_t e) {
      for (std::size_t i = bg; i < e; ++i) {
        d[i] = keep * d[i] + gain * (L.inv_diag[i] * res[i]);
        x[i] += d[i];
      }
    });
    rho = rho_next;
  }
  if (leave_residual) subtract_product(ex, l);
}

// Power iteration on D^-1 A from a fixed vector, with the Rayleigh quotient
// (v, A v) / (v, D v) (D^-1 A is self-adjoint in the D inner product): from below,
// quickly, for the smooth spectra of these matrices.
double Amg::estimate_lambda(const Execution& ex, std::size_t l) {
  Level& L = levels_[l];
  const std::size_t n = std::size_t(L.n);
  std::vector<Vec2>*v = &L.d, *w = &L.q;
  for_ranges(ex, n, [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {  // a fixed, rough vector: every mode present
      const std::uint32_t hx = std::uint32_t(i) * 2654435761u, hy = (std::uint32_t(i) ^ 0x5bd1e995u) * 2246822519u;
      (*v)[i] =
          locked(l, Index(i)) ? Vec2::Zero() : Vec2(double(hx >> 8) * 0x1p-23 - 1.0, double(hy >> 8) * 0x1p-23 - 1.0);
    }
  });
  double lambda = 0.0;
  for (int k = 0; k < kPowerIterations; ++k) {
    // w = D^-1 A v, with (v, A v) and (v, D v); v is not normalised (a few
    // iterations grow it by at most the Gershgorin bound each).
    const Eigen::Array2d s = deterministic_sum(ex, n, [&](std::size_t b, std::size_t e) {
      multiply_rows(l, *v, *w, Index(b), Index(e));
      Eigen::Array2d acc = Eigen::Array2d::Zero();
      for (std::size_t i = b; i < e; ++i) {
        if (locked(l, Index(i))) continue;
        const Vec2& vi = (*v)[i];
        acc += Eigen::Array2d(vi.dot((*w)[i]), vi.dot(diagonal(l, Index(i)) * vi));
        (*w)[i] = L.inv_diag[i] * (*w)[i];
      }
      return acc;
    });
    if (!(s[1] > 0.0) || !std::isfinite(s[0])) break;
    lambda = s[0] / s[1];
    std::swap(v, w);
  }
  return lambda;
}

void Amg::subtract_product(const Execution& ex, std::size_t l) {
  Level& L = levels_[l];
  for_ranges(ex, std::size_t(L.n), [&](std::size_t bg, std::size_t e) {
    multiply_rows_single(l, L.d, L.q, Index(bg), Index(e));
    for (std::size_t i = bg; i < e; ++i) L.res[i] -= L.q[i];
  });
}

double Amg::operator_complexity() const {
  if (levels_.empty() || fine_ == nullptr) return 0.0;
  const double fine = double(fine_->fixed().blocks() + fine_->pairs().blocks());
  double all = fine;
  for (std::size_t l = 1; l < levels_.size(); ++l) all += double(levels_[l].A.blocks());
  return fine > 0 ? all / fine : 0.0;
}

}  // namespace psys::detail
