// Drag spring (the course framework's mouse spring): a zero-rest-length damped
// spring from particle p to a target y(t) on a scripted path,
//   d = x_p - y(t), w = v_p - dy/dt, then the spring kernel with L = 0:
//   K = -k_s I - (k_d / l) [(w.u) P + u w^T P], D = -k_d u u^T, U = 1/2 k_s |d|^2.
// The potential is time dependent (the target does work), so total energy is not
// conserved while a drag spring pulls.
#pragma once
#include "forces/table.hpp"

namespace psys::drag {

// Over drag springs [begin, end): force on (and blocks of) the dragged particle.
void element_forces(const Scene& scene, const ForceState& s, Index begin, Index end, Vec2* out);
void element_blocks(const Scene& scene, const ForceState& s, Index begin, Index end, JacobianMode mode, Mat2* K,
                    Mat2* D);
double range_energy(const Scene& scene, const ForceState& s, Index begin, Index end);
extern const detail::ForceKindOps kind;

}  // namespace psys::drag
