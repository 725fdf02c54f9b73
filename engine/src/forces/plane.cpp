#include "forces/plane.hpp"

namespace psys::plane {

void add_forces(const detail::ParticleRange& r, Vec2* f) {
  const auto& p = r.scene.particles;
  const auto& pl = r.scene.planes;
  const double k = r.scene.params.collision_stiffness;
  for (Index i = r.begin; i < r.end; ++i) {
    if (p.locked[i]) continue;
    for (Index q = 0; q < pl.size(); ++q) {
      const double s = penetration(r.s.x[i], p.radius[i], pl.normal[q], pl.offset[q]);
      if (s < 0.0) f[i] -= k * s * pl.normal[q];
    }
  }
}

void add_blocks(const detail::ParticleRange& r, Mat2* K) {
  const auto& p = r.scene.particles;
  const auto& pl = r.scene.planes;
  const double k = r.scene.params.collision_stiffness;
  for (Index i = r.begin; i < r.end; ++i) {
    if (p.locked[i]) continue;
    for (Index q = 0; q < pl.size(); ++q) {
      const Vec2& n = pl.normal[q];
      if (penetration(r.s.x[i], p.radius[i], n, pl.offset[q]) < 0.0) K[i] -= k * n * n.transpose();
    }
  }
}

double range_energy(const detail::ParticleRange& r) {
  const auto& p = r.scene.particles;
  const auto& pl = r.scene.planes;
  const double k = r.scene.params.collision_stiffness;
  double u = 0.0;
  for (Index i = r.begin; i < r.end; ++i) {
    if (p.locked[i]) continue;
    for (Index q = 0; q < pl.size(); ++q) {
      const double s = penetration(r.s.x[i], p.radius[i], pl.normal[q], pl.offset[q]);
      if (s < 0.0) u += 0.5 * k * s * s;
    }
  }
  return u;
}

}  // namespace psys::plane
