// The common shape of the per-particle force kinds (gravity, center, damping,
// planes): each acts on one particle at a time, so a range of particles is
// processed by one call that writes only that range.
#pragma once

#include "psys/forces.hpp"

namespace psys::detail {

// Range functions of a per-particle kind, over particles [begin, end):
//   add_forces: f[i] += force on i
//   add_blocks: K[i] += df_i/dx_i, D[i] += df_i/dv_i
//   energy:     sum of the potential over the range
struct ParticleRange {
  const Scene& scene;
  const ForceState& s;
  Index begin;
  Index end;
};

}  // namespace psys::detail
