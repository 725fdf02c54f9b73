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
  for_free_particles(c, [h2, x = p.x.data(), v = p.v.data(), w = p.inv_mass.data(), f = f_.data(), xm = xm_.data(),
                         vm = vm_.data()](std::size_t i) {
    xm[i] = x[i] + h2 * v[i];
    vm[i] = v[i] + (h2 * w[i]) * f[i];
  });
  evaluate(c, c.t + h2, xm_, vm_, f_);
  for_free_particles(c, [h = c.h, x = p.x.data(), v = p.v.data(), w = p.inv_mass.data(), f = f_.data(),
                         vm = vm_.data()](std::size_t i) {
    x[i] += h * vm[i];
    v[i] += (h * w[i]) * f[i];
  });
}

}  // namespace psys::detail
