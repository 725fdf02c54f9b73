// Viscous damping: f_i = -d v_i, D = -d I. Dissipative: no potential.
#pragma once
#include "forces/table.hpp"

namespace psys::damping {
void add_forces(const detail::ParticleRange& r, Vec2* f);
void add_blocks(const detail::ParticleRange& r, Mat2* K, Mat2* D);  // only D
extern const detail::ForceKindOps kind;
}  // namespace psys::damping
