#include "integrators/common.hpp"
#include "integrators/methods.hpp"

namespace psys::detail {

void ExplicitEuler::step(const StepContext& c) {
  auto& p = c.scene.particles;
  evaluate(c, c.t, p.x, p.v, f_);
  for_free_particles(c, [&](std::size_t i) {
    p.x[i] += c.h * p.v[i];
    p.v[i] += (c.h * p.inv_mass[i]) * f_[i];
  });
}

}  // namespace psys::detail
