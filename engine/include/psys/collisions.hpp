// Impulse-based plane collisions, applied after an integrator's update in place of
// the force-based ones (CollisionMode::impulse).
#pragma once

#include "psys/execution.hpp"
#include "psys/scene.hpp"

namespace psys {

// For every unlocked particle and plane with n.x + c' < r: the position is projected
// back to touching (n.x + c' = r), and if v.n < 0 the normal velocity is reflected,
// v <- v - (1 + e)(v.n) n with e = params.restitution.
void apply_impulse_collisions(Scene& scene, const Execution& execution);

}  // namespace psys
