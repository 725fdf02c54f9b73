#include "forces/center.hpp"

namespace psys::center {

void add_forces(const detail::ParticleRange& r, Vec2* f) {
  const auto& p = r.scene.particles;
  const double c = r.scene.params.center_strength;
  for (Index i = r.begin; i < r.end; ++i)
    if (!p.locked[i]) f[i] -= c * r.s.x[i];
}

void add_blocks(const detail::ParticleRange& r, Mat2* K, Mat2* D) {
  (void)D;
  const auto& p = r.scene.particles;
  const double c = r.scene.params.center_strength;
  for (Index i = r.begin; i < r.end; ++i)
    if (!p.locked[i]) K[i].diagonal().array() -= c;
}

double range_energy(const detail::ParticleRange& r) {
  const auto& p = r.scene.particles;
  const double c = r.scene.params.center_strength;
  double u = 0.0;
  for (Index i = r.begin; i < r.end; ++i)
    if (!p.locked[i]) u += 0.5 * c * r.s.x[i].squaredNorm();
  return u;
}

const detail::ForceKindOps kind = {ForceKind::center,
                                   detail::Shape::per_particle,
                                   {add_forces, add_blocks, range_energy, /*x*/ 16, 0},
                                   {},
                                   {},
                                   detail::Dependence::position};

}  // namespace psys::center
