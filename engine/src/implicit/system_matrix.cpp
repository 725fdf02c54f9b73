#include <algorithm>
#include <atomic>

#include "assert.hpp"
#include "forces/table.hpp"
#include "incidence.hpp"
#include "parallel.hpp"
#include "psys/implicit.hpp"

namespace psys {

struct SystemMatrix::ElementSlots {
  // [kind] per entry of the force system's incidence (entries arity e + corner),
  // the slots of row i it writes: the partner's (two-body) or every corner's
  // (arity per entry). Serial kinds keep instead the slot of every block, arity^2
  // per element.
  std::array<std::vector<Index>, kForceKindCount> slot;
  std::vector<Index> columns;  // rebuild_pattern()'s scratch: one row's columns
};

namespace {

using detail::ForceKindOps;
using detail::Shape;

// The element kinds whose couplings go into the pattern: all with elements that
// can act, whatever the toggles (so that a toggle does not change the pattern).
bool in_pattern(const ForceKindOps& k, const Scene& sc) {
  return k.shape == Shape::element && k.element.count(sc) > 0 && k.element.acts(sc);
}

// An element kind's arrays for the row loop, looked up once per assembly.
struct AssembledKind {
  const Index *start, *entry, *slot;  // the incidence and its slots in the fixed pattern
  const Mat2 *K, *D;                  // D: nullptr without damping blocks
  int arity;
  bool two_body;
};

// Row i's share of the blocks of a (not two-body) element kind: for every element
// corner at i, block (corner, c) goes to slot (i, c). A = the arity when known at
// compile time (no division per entry), else 0 and the kind's arity at run time.
template <int A>
void subtract_element_rows(const AssembledKind& g, double h, double h2, Index i, Mat2* val) {
  const int a = A > 0 ? A : g.arity;
  for (Index k = g.start[i]; k < g.start[i + 1]; ++k) {
    const Index t = g.entry[k] / a, row = g.entry[k] % a;
    const std::size_t first = std::size_t(a * a) * t + std::size_t(a * row);
    for (int c = 0; c < a; ++c) {
      Mat2& v = val[g.slot[std::size_t(a) * k + c]];
      if (g.D)
        v -= h2 * g.K[first + c] + h * g.D[first + c];
      else
        v -= h2 * g.K[first + c];
    }
  }
}

}  // namespace

SystemMatrix::SystemMatrix(const ForceSystem& forces)
    : forces_(forces), scene_(forces.scene()), slots_(std::make_unique<ElementSlots>()) {
  rebuild_pattern();
}
SystemMatrix::~SystemMatrix() = default;
SystemMatrix::SystemMatrix(SystemMatrix&&) noexcept = default;

void SystemMatrix::rebuild_pattern() {
  // Unique across matrices, so that a new matrix never looks like an old one.
  static std::atomic<std::uint64_t> versions{0};
  pattern_version_ = ++versions;
  topology_version_ = forces_.topology_version();
  const Index n = scene_.particles.size();
  ElementSlots& w = *slots_;
  pattern_kinds_ = ForceMask();
  for (const ForceKindOps* k : detail::force_kinds()) {
    if (in_pattern(*k, scene_))
      pattern_kinds_ = pattern_kinds_.with(k->kind);
    else
      w.slot[int(k->kind)].clear();
  }

  // Row i's columns: itself and every other particle of the elements it belongs to.
  fixed_.rows = n;
  fixed_.row_start.assign(std::size_t(n) + 1, 0);
  fixed_.col.clear();
  std::vector<Index>& cols = w.columns;
  for (Index i = 0; i < n; ++i) {
    cols.assign(1, i);
    for (const ForceKindOps* k : detail::force_kinds()) {
      if (!pattern_kinds_.has(k->kind)) continue;
      const auto& el = k->element;
      const detail::Incidence& inc = forces_.incidence(k->kind);
      const Index* c = el.corners(scene_);
      const int a = el.arity;
      for (Index q = inc.start[i]; q < inc.start[i + 1]; ++q) {
        const Index e = inc.entry[q] / a;
        for (int b = 0; b < a; ++b) cols.push_back(c[a * e + b]);
      }
    }
    std::sort(cols.begin(), cols.end());
    cols.erase(std::unique(cols.begin(), cols.end()), cols.end());
    fixed_.col.insert(fixed_.col.end(), cols.begin(), cols.end());
    fixed_.row_start[i + 1] = fixed_.blocks();
  }
  fixed_.val.assign(fixed_.col.size(), Mat2::Zero());

  // Precomputed slots, so that a refill never searches.
  diag_slot_.resize(n);
  for (Index i = 0; i < n; ++i) diag_slot_[i] = fixed_.find(i, i);
  for (const ForceKindOps* k : detail::force_kinds()) {
    if (!pattern_kinds_.has(k->kind)) continue;
    const auto& el = k->element;
    const detail::Incidence& inc = forces_.incidence(k->kind);
    const Index* c = el.corners(scene_);
    auto& slot = w.slot[int(k->kind)];
    slot.clear();
    if (el.serial) {
      const int a = el.arity;
      for (Index e = 0; e < el.count(scene_); ++e)
        for (int p = 0; p < a; ++p)
          for (int q = 0; q < a; ++q) slot.push_back(fixed_.find(c[a * e + p], c[a * e + q]));
    } else if (el.two_body) {
      slot.resize(inc.entry.size());
      for (Index i = 0; i < n; ++i)
        for (Index q = inc.start[i]; q < inc.start[i + 1]; ++q) {
          const Index e = inc.entry[q];
          slot[q] = fixed_.find(i, c[2 * (e >> 1) + 1 - (e & 1)]);
        }
    } else {
      const int a = el.arity;
      slot.resize(std::size_t(a) * inc.entry.size());
      for (Index i = 0; i < n; ++i)
        for (Index q = inc.start[i]; q < inc.start[i + 1]; ++q)
          for (int b = 0; b < a; ++b) slot[std::size_t(a) * q + b] = fixed_.find(i, c[a * (inc.entry[q] / a) + b]);
    }
  }
}

void SystemMatrix::assemble(const Execution& ex, const JacobianBlocks& J, double h, const JacobianBlocks* damping) {
  const JacobianBlocks& JD = damping ? *damping : J;
  // A new pattern first if the elements changed (the force system's topology) or
  // an element kind's blocks are not in it (its elements started to act, e.g. a
  // bending stiffness set from 0).
  bool stale = topology_version_ != forces_.topology_version();
  for (const ForceKindOps* k : detail::kinds_of(Shape::element))
    if (!J.of(k->kind).K.empty() && !pattern_kinds_.has(k->kind)) stale = true;
  if (stale) rebuild_pattern();
  const auto& P = scene_.particles;
  const Index n = P.size();
  PSYS_ASSERT(J.particle_K.size() == std::size_t(n) && JD.particle_D.size() == std::size_t(n) &&
                  J.pair_start.size() == std::size_t(n) + 1,
              "assemble(): the Jacobian blocks are for this scene's particles");
  const double h2 = h * h;
  const ElementSlots& w = *slots_;
  pairs_.rows = n;
  pairs_.row_start = J.pair_start;
  pairs_.col.resize(J.pair_entry.size());
  pairs_.val.resize(J.pair_entry.size());
  if (single_) {
    fixed_f_.resize(fixed_.val.size());
    pairs_f_.resize(pairs_.val.size());
  }
  // The element kinds with blocks, in table order.
  std::array<AssembledKind, kForceKindCount> kinds{};
  int nk = 0;
  for (const ForceKindOps* k : detail::element_kinds(false))
    if (pattern_kinds_.has(k->kind) && !J.of(k->kind).K.empty()) {
      const detail::Incidence& inc = forces_.incidence(k->kind);
      const ElementBlocks& B = J.of(k->kind);
      const std::vector<Mat2>& D = JD.of(k->kind).D;
      PSYS_ASSERT(D.empty() || D.size() == B.K.size(), "assemble(): K and D blocks of one element kind differ in size");
      kinds[nk++] = {
          inc.start.data(), inc.entry.data(),   w.slot[int(k->kind)].data(), B.K.data(), D.empty() ? nullptr : D.data(),
          k->element.arity, k->element.two_body};
    }
  Mat2* const val = fixed_.val.data();

  // h and h2 by value: by reference, every block stored could alias them.
  detail::for_ranges(ex, std::size_t(n), [&, h, h2](std::size_t b, std::size_t e) {
    for (Index i = Index(b); i < Index(e); ++i) {
      for (Index k = fixed_.row_start[i]; k < fixed_.row_start[i + 1]; ++k) fixed_.val[k].setZero();
      Mat2 Aii = P.mass[i] * Mat2::Identity() - h * JD.particle_D[i] - h2 * J.particle_K[i];
      for (int kk = 0; kk < nk; ++kk) {
        const AssembledKind& g = kinds[kk];
        if (g.two_body) {
          for (Index k = g.start[i]; k < g.start[i + 1]; ++k) {
            const Index s = g.entry[k] >> 1;
            const Mat2 Bii = g.D ? Mat2(-h2 * g.K[s] - h * g.D[s]) : Mat2(-h2 * g.K[s]);  // the (i, i) block of A
            Aii += Bii;
            val[g.slot[k]] -= Bii;
          }
        } else if (g.arity == 3) {
          subtract_element_rows<3>(g, h, h2, i, val);
        } else {
          subtract_element_rows<0>(g, h, h2, i, val);
        }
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
  // Serial element kinds (drag springs), in index order.
  for (const ForceKindOps* k : detail::element_kinds(true)) {
    if (!pattern_kinds_.has(k->kind)) continue;
    const ElementBlocks& B = J.of(k->kind);
    const std::vector<Mat2>& D = JD.of(k->kind).D;
    PSYS_ASSERT(D.empty() || D.size() == B.K.size(), "assemble(): K and D blocks of one element kind differ in size");
    const std::vector<Index>& slot = w.slot[int(k->kind)];
    for (std::size_t q = 0; q < B.K.size(); ++q)
      if (D.empty())
        fixed_.val[slot[q]] -= h2 * B.K[q];
      else
        fixed_.val[slot[q]] -= h2 * B.K[q] + h * D[q];
  }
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
                          std::span<const Block> fixed_val, const BlockCsr& pairs, std::span<const Block> pairs_val,
                          std::span<const Vec2> x, std::span<Vec2> y, Index begin, Index end) {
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
  return single_ ? multiply_rows(fixed_f_, pairs_f_, x, y, begin, end)
                 : multiply_rows_with<Mat2>(locked, fixed_, fixed_.val, pairs_, pairs_.val, x, y, begin, end);
}

double SystemMatrix::multiply_rows(std::span<const Eigen::Matrix2f> fixed_val,
                                   std::span<const Eigen::Matrix2f> pairs_val, std::span<const Vec2> x,
                                   std::span<Vec2> y, Index begin, Index end) const {
  return multiply_rows_with<Eigen::Matrix2f>(scene_.particles.locked, fixed_, fixed_val, pairs_, pairs_val, x, y, begin,
                                             end);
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
