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

// The same contacts as for_each_contact, plane by plane (each particle still adds
// its planes in order, so the sums are the same), over restrict pointers, so that
// the store to f[i] does not make the loop reload the scene's arrays; the store is
// unconditional, a select keeping an untouched force's bits. (for_each_contact
// stays particle by particle for the energy, whose sum order it fixes.)
void add_forces(const detail::ParticleRange& r, Vec2* f) {
  const double k = r.scene.params.collision_stiffness;
  const auto& p = r.scene.particles;
  const auto& pl = r.scene.planes;
  const Vec2* __restrict x = r.s.x.data();
  const double* __restrict radius = p.radius.data();
  const std::uint8_t* __restrict locked = p.locked.data();
  Vec2* __restrict out = f;
  for (Index q = 0; q < pl.size(); ++q) {
    const Vec2 n = pl.normal[q];
    const double c = pl.offset[q];
    for (Index i = r.begin; i < r.end; ++i) {
      const double s = penetration(x[i], radius[i], n, c);
      const bool touch = s < 0.0 && locked[i] == 0;
      const Vec2 g = out[i] - k * s * n;
      out[i].x() = touch ? g.x() : out[i].x();
      out[i].y() = touch ? g.y() : out[i].y();
    }
  }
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
