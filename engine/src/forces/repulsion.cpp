#include "forces/repulsion.hpp"

namespace psys::repulsion {

void add_forces_all_pairs(const Scene& scene, const ForceState& s, Index begin, Index end, Vec2* f) {
  const double C = scene.params.repulsion_strength, R = scene.params.repulsion_radius;
  const Index n = scene.particles.size();
  for (Index i = begin; i < end; ++i) {
    Vec2 fi = Vec2::Zero();
    for (Index j = 0; j < n; ++j)
      if (j != i) fi += force(s.x[i] - s.x[j], C, R);
    f[i] += fi;
  }
}

void pair_blocks_all_pairs(const Scene& scene, const ForceState& s, JacobianMode mode,
                           std::vector<std::array<Index, 2>>& ij, std::vector<Mat2>& K) {
  const double C = scene.params.repulsion_strength, R = scene.params.repulsion_radius;
  const Index n = scene.particles.size();
  ij.clear();
  K.clear();
  for (Index i = 0; i < n; ++i)
    for (Index j = i + 1; j < n; ++j) {
      const Vec2 d = s.x[i] - s.x[j];
      if (d.squaredNorm() < R * R) {
        ij.push_back({i, j});
        K.push_back(block(d, C, R, mode));
      }
    }
}

double energy_all_pairs(const Scene& scene, const ForceState& s, Index begin, Index end) {
  const double C = scene.params.repulsion_strength, R = scene.params.repulsion_radius;
  const Index n = scene.particles.size();
  double u = 0.0;
  for (Index i = begin; i < end; ++i)
    for (Index j = i + 1; j < n; ++j) u += energy(s.x[i] - s.x[j], C, R);
  return u;
}

}  // namespace psys::repulsion
