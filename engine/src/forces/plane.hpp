// Force-based plane collision (a penalty spring). With the plane normalised to
// n.x + c' = 0, penetration s = n.x_i + c' - r_i; only where s < 0:
// f_i = -k_col s n, K = -k_col n n^T, U = 1/2 k_col s^2.
#pragma once
#include "forces/table.hpp"

namespace psys::plane {

// Penetration of a particle of radius r at x into the plane (n, c'); < 0 in contact.
inline double penetration(const Vec2& x, double r, const Vec2& n, double c) { return n.dot(x) + c - r; }

void add_forces(const detail::ParticleRange& r, Vec2* f);
void add_blocks(const detail::ParticleRange& r, Mat2* K, Mat2* D);  // only K
extern const detail::ForceKindOps kind;
double range_energy(const detail::ParticleRange& r);

}  // namespace psys::plane
