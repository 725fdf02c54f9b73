// Gravity: f_i = m_i g with g = (0, -|g|). K = D = 0. U = -m_i g.x_i = m_i |g| y_i.
#pragma once
#include "forces/table.hpp"

namespace psys::gravity {
void add_forces(const detail::ParticleRange& r, Vec2* f);
double range_energy(const detail::ParticleRange& r);
extern const detail::ForceKindOps kind;
}  // namespace psys::gravity
