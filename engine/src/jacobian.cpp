// Dense Jacobians from the per-element blocks: the reference every assembled
// matrix is compared with, and what the finite-difference tests check.
#include "forces/table.hpp"
#include "psys/forces.hpp"

namespace psys {

namespace {

enum class Which { K, D };

Eigen::MatrixXd dense(const JacobianBlocks& J, const Scene& scene, Which which) {
  const Index n = scene.particles.size();
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(2 * n, 2 * n);
  auto add = [&](Index i, Index j, const Mat2& B) { A.block<2, 2>(2 * i, 2 * j) += B; };
  auto add_pair = [&](Index i, Index j, const Mat2& B) {  // the 4 blocks of a two-body element
    add(i, i, B);
    add(j, j, B);
    add(i, j, -B);
    add(j, i, -B);
  };
  const bool K = which == Which::K;
  const auto& pd = K ? J.particle_K : J.particle_D;
  for (std::size_t i = 0; i < pd.size(); ++i) add(Index(i), Index(i), pd[i]);
  for (const detail::ForceKindOps* k : detail::force_kinds()) {
    if (k->shape != detail::Shape::element) continue;
    const auto& el = k->element;
    const std::vector<Mat2>& B = K ? J.of(k->kind).K : J.of(k->kind).D;
    const Index* c = el.corners(scene);
    const int a = el.arity;
    const std::size_t count = B.size() / std::size_t(el.blocks_per_element());
    for (std::size_t e = 0; e < count; ++e) {
      if (el.two_body) {
        add_pair(c[2 * e], c[2 * e + 1], B[e]);
        continue;
      }
      for (int p = 0; p < a; ++p)
        for (int q = 0; q < a; ++q) add(c[a * e + p], c[a * e + q], B[std::size_t(a * a) * e + std::size_t(a * p + q)]);
    }
  }
  if (K)
    for (std::size_t p = 0; p < J.pair_K.size(); ++p) add_pair(J.pair_ij[p][0], J.pair_ij[p][1], J.pair_K[p]);
  return A;
}

}  // namespace

Eigen::MatrixXd JacobianBlocks::dense_K(const Scene& scene) const { return dense(*this, scene, Which::K); }
Eigen::MatrixXd JacobianBlocks::dense_D(const Scene& scene) const { return dense(*this, scene, Which::D); }

}  // namespace psys
