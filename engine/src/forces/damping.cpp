#include "forces/damping.hpp"

namespace psys::damping {

void add_forces(const detail::ParticleRange& r, Vec2* f) {
  const auto& p = r.scene.particles;
  const double d = r.scene.params.viscous_damping;
  for (Index i = r.begin; i < r.end; ++i)
    if (!p.locked[i]) f[i] -= d * r.s.v[i];
}

void add_blocks(const detail::ParticleRange& r, Mat2* K, Mat2* D) {
  (void)K;
  const auto& p = r.scene.particles;
  const double d = r.scene.params.viscous_damping;
  for (Index i = r.begin; i < r.end; ++i)
    if (!p.locked[i]) D[i].diagonal().array() -= d;
}

const detail::ForceKindOps kind = {
    ForceKind::damping,          detail::Shape::per_particle, {add_forces, add_blocks, nullptr, /*v*/ 16, 0}, {}, {},
    detail::Dependence::velocity};

}  // namespace psys::damping
