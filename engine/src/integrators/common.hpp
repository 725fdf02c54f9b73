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
  c.forces.forces(ForceState{t, x, v}, f);
}

// fn(i) for every unlocked particle, split over disjoint ranges.
template <class Fn>
void for_free_particles(const StepContext& c, Fn&& fn) {
  const auto& locked = c.scene.particles.locked;
  for_ranges(c.forces.execution(), locked.size(), [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i)
      if (!locked[i]) fn(i);
  });
}

}  // namespace psys::detail
