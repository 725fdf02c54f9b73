#include "forces/damping.hpp"

namespace psys::damping {

void add_forces(const detail::ParticleRange& r, Vec2* f) {
  const auto& p = r.scene.particles;
  const double d = r.scene.params.viscous_damping;
  // Restrict pointers, so that the store to f[i] does not make the loop reload the
  // scene's arrays; the store is unconditional, a select keeping a locked
  // particle's force.
  const Vec2* __restrict v = r.s.v.data();
  const std::uint8_t* __restrict locked = p.locked.data();
  Vec2* __restrict out = f;
  for (Index i = r.begin; i < r.end; ++i) {
    const Vec2 g = out[i] - d * v[i];
    const bool moves = locked[i] == 0;
    out[i].x() = moves ? g.x() : out[i].x();
    out[i].y() = moves ? g.y() : out[i].y();
  }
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
