// Particle -> element incidence in CSR form: which elements (springs, triangles,
// pairs) touch each particle. Gathers over it sum each particle's contributions in
// a fixed order, which is what keeps results independent of the thread count.
#pragma once

#include <array>
#include <vector>

#include "psys/math.hpp"

namespace psys::detail {

struct Incidence {
  // Particle p's entries are entry[start[p] .. start[p+1]); an entry is
  // Arity * element + corner, in increasing order.
  std::vector<Index> start, entry;

  // Counting sort of the elements' corners by particle.
  template <std::size_t Arity>
  void build(Index particles, const std::vector<std::array<Index, Arity>>& elements) {
    start.assign(static_cast<std::size_t>(particles) + 1, 0);
    for (const auto& e : elements)
      for (Index p : e) ++start[p + 1];
    for (Index p = 0; p < particles; ++p) start[p + 1] += start[p];
    entry.resize(static_cast<std::size_t>(start[particles]));
    std::vector<Index> fill(start.begin(), start.end() - 1);
    for (std::size_t e = 0; e < elements.size(); ++e)
      for (std::size_t a = 0; a < Arity; ++a) entry[fill[elements[e][a]]++] = static_cast<Index>(Arity * e + a);
  }
};

}  // namespace psys::detail
