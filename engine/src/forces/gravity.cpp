#include "forces/gravity.hpp"

namespace psys::gravity {

void add_forces(const detail::ParticleRange& r, Vec2* f) {
  const auto& p = r.scene.particles;
  const double g = r.scene.params.gravity;
  for (Index i = r.begin; i < r.end; ++i)
    if (!p.locked[i]) f[i].y() -= p.mass[i] * g;
}

double range_energy(const detail::ParticleRange& r) {
  const auto& p = r.scene.particles;
  const double g = r.scene.params.gravity;
  double u = 0.0;
  for (Index i = r.begin; i < r.end; ++i)
    if (!p.locked[i]) u += p.mass[i] * g * r.s.x[i].y();
  return u;
}

const detail::ForceKindOps kind = {
    ForceKind::gravity,          detail::Shape::per_particle, {add_forces, nullptr, range_energy, /*mass*/ 8}, {}, {},
    detail::Dependence::position};

}  // namespace psys::gravity
