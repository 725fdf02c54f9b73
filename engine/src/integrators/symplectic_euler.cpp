#include "integrators/common.hpp"
#include "integrators/methods.hpp"

namespace psys::detail {

void SymplecticEuler::step(const StepContext& c) {
  auto& p = c.scene.particles;
  evaluate(c, c.t, p.x, p.v, f_);
  for_free_particles(c, [h = c.h, x = p.x.data(), v = p.v.data(), w = p.inv_mass.data(), f = f_.data()](std::size_t i) {
    v[i] += (h * w[i]) * f[i];
    x[i] += h * v[i];
  });
}

}  // namespace psys::detail
