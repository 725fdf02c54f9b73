#include "forces/area.hpp"

namespace psys::area {

void element_forces(const Scene& scene, const ForceState& s, Index begin, Index end, Vec2* slot) {
  const auto& tr = scene.triangles;
  for (Index t = begin; t < end; ++t) {
    const auto [a, b, c] = tr.ijk[t];
    const auto f = forces(s.x[a], s.x[b], s.x[c], tr.stiffness[t], tr.rest_area[t]);
    slot[3 * t + 0] = f[0];
    slot[3 * t + 1] = f[1];
    slot[3 * t + 2] = f[2];
  }
}

void element_blocks(const Scene& scene, const ForceState& s, Index begin, Index end, JacobianMode mode, Mat2* K,
                    Mat2* D) {
  (void)D;
  const auto& tr = scene.triangles;
  for (Index t = begin; t < end; ++t) {
    const auto [a, b, c] = tr.ijk[t];
    const std::array<Mat2, 9> B = blocks(s.x[a], s.x[b], s.x[c], tr.stiffness[t], tr.rest_area[t], mode);
    for (int k = 0; k < 9; ++k) K[9 * t + k] = B[k];
  }
}

double range_energy(const Scene& scene, const ForceState& s, Index begin, Index end) {
  const auto& tr = scene.triangles;
  double u = 0.0;
  for (Index t = begin; t < end; ++t) {
    const auto [a, b, c] = tr.ijk[t];
    u += energy(s.x[a], s.x[b], s.x[c], tr.stiffness[t], tr.rest_area[t]);
  }
  return u;
}

namespace {
Index count(const Scene& s) { return s.triangles.size(); }
const Index* corners(const Scene& s) { return detail::corners_of(s.triangles.ijk); }
bool acts(const Scene&) { return true; }
}  // namespace

const detail::ForceKindOps kind = {
    ForceKind::area,
    detail::Shape::element,
    {},
    {3, false, false, false, count, corners, acts, element_forces, element_blocks, range_energy},
    {},
    detail::Dependence::position};

}  // namespace psys::area
