#include <algorithm>
#include <atomic>

#include "parallel.hpp"
#include "psys/implicit.hpp"

namespace psys {

SystemMatrix::SystemMatrix(const Scene& scene) : scene_(scene) { rebuild_pattern(); }

void SystemMatrix::rebuild_pattern() {
  // Unique across matrices, so that a new matrix never looks like an old one.
  static std::atomic<std::uint64_t> versions{0};
  pattern_version_ = ++versions;
  const Index n = scene_.particles.size();
  const auto& sp = scene_.springs.ij;
  const auto& tr = scene_.triangles.ijk;
  springs_.build(n, sp);
  triangles_.build(n, tr);

  // Row i's columns: itself, its spring partners and its triangles' other corners.
  fixed_.rows = n;
  fixed_.row_start.assign(std::size_t(n) + 1, 0);
  fixed_.col.clear();
  std::vector<Index> cols;
  for (Index i = 0; i < n; ++i) {
    cols.assign(1, i);
    for (Index k = springs_.start[i]; k < springs_.start[i + 1]; ++k) {
      const Index e = springs_.entry[k];
      cols.push_back(sp[e >> 1][1 - (e & 1)]);
    }
    for (Index k = triangles_.start[i]; k < triangles_.start[i + 1]; ++k)
      for (Index c : tr[triangles_.entry[k] / 3]) cols.push_back(c);
    std::sort(cols.begin(), cols.end());
    cols.erase(std::unique(cols.begin(), cols.end()), cols.end());
    fixed_.col.insert(fixed_.col.end(), cols.begin(), cols.end());
    fixed_.row_start[i + 1] = fixed_.blocks();
  }
  fixed_.val.assign(fixed_.col.size(), Mat2::Zero());

  // Precomputed slots, so that a refill never searches.
  diag_slot_.resize(n);
  for (Index i = 0; i < n; ++i) diag_slot_[i] = fixed_.find(i, i);
  spring_slot_.resize(springs_.entry.size());
  for (Index i = 0; i < n; ++i)
    for (Index k = springs_.start[i]; k < springs_.start[i + 1]; ++k) {
      const Index e = springs_.entry[k];
      spring_slot_[k] = fixed_.find(i, sp[e >> 1][1 - (e & 1)]);
    }
  triangle_slot_.resize(3 * triangles_.entry.size());
  for (Index i = 0; i < n; ++i)
    for (Index k = triangles_.start[i]; k < triangles_.start[i + 1]; ++k)
      for (int b = 0; b < 3; ++b) triangle_slot_[3 * k + b] = fixed_.find(i, tr[triangles_.entry[k] / 3][b]);
}

void SystemMatrix::assemble(const Execution& ex, const JacobianBlocks& J, double h) {
  const auto& P = scene_.particles;
  const Index n = P.size();
  const double h2 = h * h;
  const bool springs = !J.spring_K.empty(), triangles = !J.triangle_K.empty();
  pairs_.rows = n;
  pairs_.row_start = J.pair_start;
  pairs_.col.resize(J.pair_entry.size());
  pairs_.val.resize(J.pair_entry.size());
  if (single_) {
    fixed_f_.resize(fixed_.val.size());
    pairs_f_.resize(pairs_.val.size());
  }

  detail::for_ranges(ex, std::size_t(n), [&](std::size_t b, std::size_t e) {
    for (Index i = Index(b); i < Index(e); ++i) {
      for (Index k = fixed_.row_start[i]; k < fixed_.row_start[i + 1]; ++k) fixed_.val[k].setZero();
      Mat2 Aii = P.mass[i] * Mat2::Identity() - h * J.particle_D[i] - h2 * J.particle_K[i];
      if (springs)
        for (Index k = springs_.start[i]; k < springs_.start[i + 1]; ++k) {
          const Index s = springs_.entry[k] >> 1;
          const Mat2 B = -h2 * J.spring_K[s] - h * J.spring_D[s];  // the spring's (i, i) block of A
          Aii += B;
          fixed_.val[spring_slot_[k]] -= B;
        }
      if (triangles)
        for (Index k = triangles_.start[i]; k < triangles_.start[i + 1]; ++k) {
          const Index t = triangles_.entry[k] / 3, a = triangles_.entry[k] % 3;
          for (int c = 0; c < 3; ++c) fixed_.val[triangle_slot_[3 * k + c]] -= h2 * J.triangle_K[t][3 * a + c];
        }
      for (Index k = J.pair_start[i]; k < J.pair_start[i + 1]; ++k) {
        const Index p = J.pair_entry[k];
        const Mat2 B = -h2 * J.pair_K[p];
        Aii += B;
        pairs_.col[k] = J.pair_ij[p][0] == i ? J.pair_ij[p][1] : J.pair_ij[p][0];
        pairs_.val[k] = -B;
      }
      fixed_.val[diag_slot_[i]] += Aii;
    }
  });
  // Drag springs, few by nature, serially in index order.
  for (std::size_t d = 0; d < J.drag_K.size(); ++d)
    fixed_.val[diag_slot_[scene_.drags.particle[d]]] -= h2 * J.drag_K[d] + h * J.drag_D[d];
  if (single_)
    detail::for_ranges(ex, std::size_t(n), [&](std::size_t b, std::size_t e) {
      for (Index k = fixed_.row_start[b]; k < fixed_.row_start[e]; ++k) fixed_f_[k] = fixed_.val[k].cast<float>();
      for (Index k = pairs_.row_start[b]; k < pairs_.row_start[e]; ++k) pairs_f_[k] = pairs_.val[k].cast<float>();
    });
}

namespace {

// y_i = sum_k val[k] x[col[k]] over rows [begin, end) of both matrices; rows of
// locked particles give 0. Returns sum x_i . y_i.
template <class Block>
double multiply_rows_with(const std::vector<std::uint8_t>& locked, const BlockCsr& fixed,
                          const std::vector<Block>& fixed_val, const BlockCsr& pairs,
                          const std::vector<Block>& pairs_val, std::span<const Vec2> x, std::span<Vec2> y, Index begin,
                          Index end) {
  double xy = 0.0;
  for (Index i = begin; i < end; ++i) {
    if (locked[i]) {
      y[i].setZero();
      continue;
    }
    Vec2 acc = Vec2::Zero();
    for (Index k = fixed.row_start[i]; k < fixed.row_start[i + 1]; ++k)
      acc += fixed_val[k].template cast<double>() * x[fixed.col[k]];
    for (Index k = pairs.row_start[i]; k < pairs.row_start[i + 1]; ++k)
      acc += pairs_val[k].template cast<double>() * x[pairs.col[k]];
    y[i] = acc;
    xy += x[i].dot(acc);
  }
  return xy;
}

}  // namespace

double SystemMatrix::multiply_rows(std::span<const Vec2> x, std::span<Vec2> y, Index begin, Index end) const {
  const auto& locked = scene_.particles.locked;
  return single_ ? multiply_rows_with(locked, fixed_, fixed_f_, pairs_, pairs_f_, x, y, begin, end)
                 : multiply_rows_with(locked, fixed_, fixed_.val, pairs_, pairs_.val, x, y, begin, end);
}

void SystemMatrix::multiply(const Execution& ex, std::span<const Vec2> x, std::span<Vec2> y) const {
  detail::for_ranges(ex, std::size_t(rows()),
                     [&](std::size_t b, std::size_t e) { multiply_rows(x, y, Index(b), Index(e)); });
}

Eigen::MatrixXd SystemMatrix::to_dense() const {
  Eigen::MatrixXd A = fixed_.to_dense();
  if (!pairs_.row_start.empty()) A += pairs_.to_dense();
  for (Index i = 0; i < rows(); ++i)
    if (locked(i)) {
      A.middleRows(2 * i, 2).setZero();
      A.middleCols(2 * i, 2).setZero();
      A.block<2, 2>(2 * i, 2 * i).setIdentity();
    }
  return A;
}

}  // namespace psys
