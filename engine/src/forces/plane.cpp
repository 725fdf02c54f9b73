#include "forces/plane.hpp"

namespace psys::plane {

namespace {

// fn(i, n, s) for every unlocked particle i of the range touching a plane with
// normal n at penetration s < 0.
template <class Fn>
void for_each_contact(const detail::ParticleRange& r, Fn&& fn) {
  const auto& p = r.scene.particles;
  const auto& pl = r.scene.planes;
  for (Index i = r.begin; i < r.end; ++i) {
    if (p.locked[i]) continue;
    for (Index q = 0; q < pl.size(); ++q) {
      const double s = penetration(r.s.x[i], p.radius[i], pl.normal[q], pl.offset[q]);
      if (s < 0.0) fn(i, pl.normal[q], s);
    }
  }
}

}  // namespace

void add_forces(const detail::ParticleRange& r, Vec2* f) {
  const double k = r.scene.params.collision_stiffness;
  for_each_contact(r, [&](Index i, const Vec2& n, double s) { f[i] -= k * s * n; });
}

void add_blocks(const detail::ParticleRange& r, Mat2* K, Mat2* D) {
  (void)D;
  const double k = r.scene.params.collision_stiffness;
  for_each_contact(r, [&](Index i, const Vec2& n, double) { K[i] -= k * n * n.transpose(); });
}

double range_energy(const detail::ParticleRange& r) {
  const double k = r.scene.params.collision_stiffness;
  double u = 0.0;
  for_each_contact(r, [&](Index, const Vec2&, double s) { u += 0.5 * k * s * s; });
  return u;
}

const detail::ForceKindOps kind = {ForceKind::plane,
                                   detail::Shape::per_particle,
                                   {add_forces, add_blocks, range_energy, /*x, radius*/ 24, 24},
                                   {},
                                   {},
                                   detail::Dependence::position};

}  // namespace psys::plane
