// The force kinds' table: one row per kind (forces.hpp, PSYS_FORCE_KINDS), with
// the operations of its shape. The force system, the system matrix and the dense
// Jacobians iterate this table; none of them names a kind.
//
// Shapes:
//   per-particle (gravity, center, damping, planes): each acts on one particle at a
//     time; a call over a particle range writes only that range.
//   element (springs, drag springs, triangles, bending springs): each element acts on
//     `arity` particles. Stage 1 writes every element's forces into its own slots;
//     stage 2 gathers each particle's slots over an incidence, in a fixed order.
//     A serial kind (drag springs, few by nature) is evaluated and gathered after
//     the pairs, in index order.
//   pairs (the repulsion): every pair within the cut-off, forces and blocks over a
//     neighbour list (forces/neighbour_list.hpp), energy over the grid.
//
// Adding a kind: its file in engine/src/forces/ defining `const ForceKindOps kind`,
// a line in PSYS_FORCE_KINDS, a row in table.cpp (docs/architecture.md).
#pragma once

#include <span>
#include <vector>

#include "forces/neighbour_list.hpp"
#include "forces/per_particle.hpp"
#include "psys/forces.hpp"
#include "psys/grid.hpp"

namespace psys::detail {

// Scratch of the repulsion's pair list (repulsion::pair_blocks_list).
struct PairScratch {
  std::vector<std::uint16_t> within;  // [cluster pairs] the neighbour list's lanes within R at the state
  std::vector<Index> cursor;          // [slots] per list slot: partner count, then next slot
  std::vector<Index> partner;         // [2 pairs] each particle's partners, sorted, CSR by pair_start
  std::vector<Index> lower;           // [particles] how many of a particle's partners have a lower index
  std::vector<Index> upper_start;     // [particles + 1] first pair (i, j > i) of each particle i
};

enum class Shape { per_particle, element, pairs };

// What a kind's force reads (ForcePart): positions (and time) only, or velocities
// too. A kind that reads velocities is evaluated whole in the velocity part, its
// stiffness terms included: a spring's damping needs the same length and direction
// as its stiffness, so splitting it would cost the square root twice.
enum class Dependence { position, velocity };

struct ParticleOps {
  void (*add_forces)(const ParticleRange&, Vec2* f);
  // K[i] += df_i/dx_i, D[i] += df_i/dv_i; nullptr: no Jacobian (a constant force).
  void (*add_blocks)(const ParticleRange&, Mat2* K, Mat2* D);
  double (*energy)(const ParticleRange&);  // nullptr: dissipative
  // Bytes of particle arrays a pass reads per particle besides f and locked: the
  // benchmark suite's bytes_per_second (bench/bench_suite.cpp).
  int bytes_read = 0;        // add_forces
  int block_bytes_read = 0;  // add_blocks
};

struct ElementOps {
  int arity;            // particles per element
  bool two_body;        // arity 2, one slot and one block per element: f_j = -f_i, K_jj = K_ii, K_ij = K_ji = -K_ii
  bool damping_blocks;  // the elements have D blocks
  bool serial;          // evaluated and gathered serially after the pairs, in index order
  Index (*count)(const Scene&);
  // arity particle indices per element, contiguous.
  const Index* (*corners)(const Scene&);
  // Whether any element can exert a force. A kind whose elements are all at zero
  // stiffness and damping (the chain's bends by default) is left out entirely, so
  // that it changes neither results nor the matrix pattern.
  bool (*acts)(const Scene&);
  // Slots: two-body: slot[e] = force on the first particle; else slot[arity e + a].
  void (*forces)(const Scene&, const ForceState&, Index begin, Index end, Vec2* slot);
  // Blocks in the ElementBlocks layout (forces.hpp); D is nullptr without damping_blocks.
  void (*blocks)(const Scene&, const ForceState&, Index begin, Index end, JacobianMode, Mat2* K, Mat2* D);
  double (*energy)(const Scene&, const ForceState&, Index begin, Index end);  // nullptr: dissipative

  int slots_per_element() const { return two_body ? 1 : arity; }
  int blocks_per_element() const { return two_body ? 1 : arity * arity; }
};

struct PairOps {
  // Over the neighbour list, made valid for the state by the caller.
  void (*add_forces)(const Execution&, const Scene&, repulsion::NeighbourList&, Vec2* f);
  void (*blocks)(const Execution&, const Scene&, const ForceState&, repulsion::NeighbourList&, JacobianMode,
                 JacobianBlocks&, PairScratch&);
  double (*energy)(const Scene&, const UniformGrid&, Index begin, Index end);
};

struct ForceKindOps {
  ForceKind kind;
  Shape shape;
  ParticleOps particle{};                        // shape per_particle
  ElementOps element{};                          // shape element
  PairOps pair{};                                // shape pairs
  Dependence depends_on = Dependence::velocity;  // the safe default: evaluated in every velocity part

  // Whether forces() of this part evaluates the kind.
  bool in_part(ForcePart p) const {
    return p == ForcePart::all || (depends_on == Dependence::position) == (p == ForcePart::position);
  }
};

// Every kind, in ForceKind order (the order of evaluation within each stage).
std::span<const ForceKindOps* const> force_kinds();
// The same rows filtered once, for the stages' loops (which run several times per
// step on scenes of a few particles, where a scan of the whole table shows).
std::span<const ForceKindOps* const> kinds_of(Shape shape);
std::span<const ForceKindOps* const> element_kinds(bool serial);
ForceMask kinds_in(ForcePart part);  // the kinds forces() evaluates for `part`
inline const ForceKindOps& ops(ForceKind k) { return *force_kinds()[std::size_t(k)]; }

// Corners of an element array stored as std::array<Index, A> per element.
template <std::size_t A>
const Index* corners_of(const std::vector<std::array<Index, A>>& v) {
  static_assert(sizeof(std::array<Index, A>) == A * sizeof(Index));
  return v.empty() ? nullptr : v.front().data();
}

}  // namespace psys::detail
