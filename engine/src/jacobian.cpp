// Dense Jacobians from the per-element blocks: the reference every assembled
// matrix is compared with, and what the finite-difference tests check.
#include "psys/forces.hpp"

namespace psys {

namespace {

enum class Which { K, D };

Eigen::MatrixXd dense(const JacobianBlocks& J, const Scene& scene, Which which) {
  const Index n = scene.particles.size();
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(2 * n, 2 * n);
  auto add = [&](Index i, Index j, const Mat2& B) { A.block<2, 2>(2 * i, 2 * j) += B; };
  auto add_pair = [&](Index i, Index j, const Mat2& B) {  // the 4 blocks of a two-particle element
    add(i, i, B);
    add(j, j, B);
    add(i, j, -B);
    add(j, i, -B);
  };
  const bool K = which == Which::K;
  const auto& pd = K ? J.particle_K : J.particle_D;
  for (std::size_t i = 0; i < pd.size(); ++i) add(Index(i), Index(i), pd[i]);
  const auto& sd = K ? J.spring_K : J.spring_D;
  for (std::size_t s = 0; s < sd.size(); ++s) add_pair(scene.springs.ij[s][0], scene.springs.ij[s][1], sd[s]);
  const auto& dd = K ? J.drag_K : J.drag_D;
  for (std::size_t d = 0; d < dd.size(); ++d) add(scene.drags.particle[d], scene.drags.particle[d], dd[d]);
  if (K) {
    for (std::size_t t = 0; t < J.triangle_K.size(); ++t)
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b)
          add(scene.triangles.ijk[t][a], scene.triangles.ijk[t][b], J.triangle_K[t][3 * a + b]);
    for (std::size_t p = 0; p < J.pair_K.size(); ++p) add_pair(J.pair_ij[p][0], J.pair_ij[p][1], J.pair_K[p]);
  }
  return A;
}

}  // namespace

Eigen::MatrixXd JacobianBlocks::dense_K(const Scene& scene) const { return dense(*this, scene, Which::K); }
Eigen::MatrixXd JacobianBlocks::dense_D(const Scene& scene) const { return dense(*this, scene, Which::D); }

}  // namespace psys
