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

// One part of the scene's active forces (ForcePart) at (t, x, v) into f.
inline void evaluate_part(const StepContext& c, double t, std::span<const Vec2> x, std::span<const Vec2> v,
                          ForcePart part, std::vector<Vec2>& f) {
  f.resize(x.size());
  c.forces.forces(ForceState{t, x, v, part}, f, c.active);
}

// Whether a and b hold the same values bit for bit, compared on all threads (a
// maximum of 0 / 1 terms: exact in any split): a method's cached evaluation is
// reused only at the very state it was made at.
inline bool same_bits(const StepContext& c, std::span<const Vec2> a, std::span<const Vec2> b) {
  return a.size() == b.size() &&
         deterministic_max(c.forces.execution(), a.size(), [a = a.data(), b = b.data()](std::size_t i) {
           return double(a[i].x() != b[i].x() || a[i].y() != b[i].y());
         }) == 0.0;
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
