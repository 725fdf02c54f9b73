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

  // Counting sort of the elements' corners by particle: `count` elements of
  // `arity` particles each, corners[arity e + a].
  void build(Index particles, const Index* corners, Index count, int arity) {
    start.assign(static_cast<std::size_t>(particles) + 1, 0);
    const std::size_t n = std::size_t(count) * std::size_t(arity);
    for (std::size_t k = 0; k < n; ++k) ++start[corners[k] + 1];
    for (Index p = 0; p < particles; ++p) start[p + 1] += start[p];
    entry.resize(static_cast<std::size_t>(start[particles]));
    fill_.assign(start.begin(), start.end() - 1);
    for (std::size_t k = 0; k < n; ++k) entry[fill_[corners[k]]++] = static_cast<Index>(k);
  }
  template <std::size_t Arity>
  void build(Index particles, const std::vector<std::array<Index, Arity>>& elements) {
    build(particles, elements.empty() ? nullptr : elements.front().data(), Index(elements.size()), int(Arity));
  }

 private:
  std::vector<Index> fill_;
};

}  // namespace psys::detail
