// Shared pieces of the integrators: scratch buffers reused across steps, and the
// per-particle update loop (serial or parallel, skipping locked particles).
#pragma once

#include <span>
#include <vector>

#include "parallel.hpp"
#include "psys/integrator.hpp"

namespace psys::detail {

// A force evaluation of the scene's active forces at (t, x, v) into f.
inline void evaluate(const StepContext& c, double t, std::span<const Vec2> x, std::span<const Vec2> v,
                     std::vector<Vec2>& f) {
  f.resize(x.size());
  c.forces.forces(ForceState{t, x, v}, f, c.active);
}

// fn(i) for every unlocked particle, split over disjoint ranges. Callers capture
// raw pointers and the step size by value: through references, each store to a
// state array could alias them and the loop would reload them per particle.
template <class Fn>
void for_free_particles(const StepContext& c, Fn&& fn) {
  const std::uint8_t* locked = c.scene.particles.locked.data();
  for_ranges(c.forces.execution(), c.scene.particles.locked.size(), [&, locked](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i)
      if (!locked[i]) fn(i);
  });
}

}  // namespace psys::detail
