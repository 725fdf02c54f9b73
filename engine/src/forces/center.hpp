// Center force, a zero-length spring to the origin of strength C:
// f_i = -C x_i, K = -C I, U = 1/2 C |x_i|^2.
#pragma once
#include "forces/table.hpp"

namespace psys::center {
void add_forces(const detail::ParticleRange& r, Vec2* f);
void add_blocks(const detail::ParticleRange& r, Mat2* K, Mat2* D);  // only K
extern const detail::ForceKindOps kind;
double range_energy(const detail::ParticleRange& r);
}  // namespace psys::center
