#include "integrators/common.hpp"
#include "integrators/methods.hpp"

namespace psys::detail {

void Midpoint::step(const StepContext& c) {
  auto& p = c.scene.particles;
  const double h2 = 0.5 * c.h;
  evaluate(c, c.t, p.x, p.v, f_);
  // Locked particles keep x_m = x, v_m = 0.
  xm_ = p.x;
  vm_ = p.v;
  for_free_particles(c, [&](std::size_t i) {
    xm_[i] = p.x[i] + h2 * p.v[i];
    vm_[i] = p.v[i] + (h2 * p.inv_mass[i]) * f_[i];
  });
  evaluate(c, c.t + h2, xm_, vm_, f_);
  for_free_particles(c, [&](std::size_t i) {
    p.x[i] += c.h * vm_[i];
    p.v[i] += (c.h * p.inv_mass[i]) * f_[i];
  });
}

}  // namespace psys::detail
