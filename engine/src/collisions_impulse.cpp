#include "parallel.hpp"
#include "psys/collisions.hpp"

namespace psys {

void apply_impulse_collisions(Scene& scene, const Execution& execution) {
  auto& p = scene.particles;
  const auto& pl = scene.planes;
  const double e = scene.params.restitution;
  detail::for_ranges(execution, p.x.size(), [&](std::size_t b, std::size_t end) {
    for (std::size_t i = b; i < end; ++i) {
      if (p.locked[i]) continue;
      for (Index q = 0; q < pl.size(); ++q) {
        const Vec2& n = pl.normal[q];
        const double gap = n.dot(p.x[i]) + pl.offset[q] - p.radius[i];
        if (gap >= 0.0) continue;
        p.x[i] -= gap * n;
        const double vn = p.v[i].dot(n);
        if (vn < 0.0) p.v[i] -= (1.0 + e) * vn * n;
      }
    }
  });
}

}  // namespace psys
