#include "integrators/common.hpp"
#include "integrators/methods.hpp"

namespace psys::detail {

void Verlet::step(const StepContext& c) {
  auto& p = c.scene.particles;
  const double hh2 = 0.5 * c.h * c.h;
  evaluate(c, c.t, p.x, p.v, f0_);
  for_free_particles(c, [&](std::size_t i) { p.x[i] += c.h * p.v[i] + (hh2 * p.inv_mass[i]) * f0_[i]; });
  evaluate(c, c.t + c.h, p.x, p.v, f1_);
  for_free_particles(c, [&](std::size_t i) { p.v[i] += (0.5 * c.h * p.inv_mass[i]) * (f0_[i] + f1_[i]); });
}

}  // namespace psys::detail
