// Force evaluation: total forces, per-element Jacobian blocks and energies.
//
// Stages of one evaluation (force_system.cpp):
//   1. element forces: every spring and triangle computes the force it applies to
//      each of its particles into its own slot of a scratch buffer (no two elements
//      share a slot, so this runs in parallel without conflicts);
//   2. particle gather: every particle sums, in a fixed order, its per-particle
//      forces (gravity, center, damping, planes), the slots of the elements it
//      belongs to; then the repulsion, over the uniform grid (grid.hpp), every
//      pair once, in bands that never write the same particle at the same time;
//   3. drag springs, few by nature, are added serially in index order.
// No floating-point value is ever summed in an order that depends on threads, so
// the result is bit-identical with any number of threads.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <stdexcept>
#include <string_view>
#include <vector>

#include "psys/execution.hpp"
#include "psys/grid.hpp"
#include "psys/math.hpp"
#include "psys/scene.hpp"

namespace psys {

class Profiler;
namespace detail {
struct Incidence;  // engine/src/incidence.hpp
}
namespace repulsion {
class NeighbourList;
}

// The force kinds, in the order of evaluation within each stage. Each kind is one
// file in engine/src/forces/ and one row of the table in forces/table.cpp; the
// force system, the system matrix, the profiler and the energy iterate that table.
#define PSYS_FORCE_KINDS(X) \
  X(gravity)                \
  X(center)                 \
  X(damping)                \
  X(plane)                  \
  X(spring)                 \
  X(drag)                   \
  X(area)                   \
  X(bend)                   \
  X(repulsion)
#define PSYS_FORCE_KIND_ENUM(name) name,
enum class ForceKind : int { PSYS_FORCE_KINDS(PSYS_FORCE_KIND_ENUM) };
#undef PSYS_FORCE_KIND_ENUM
#define PSYS_FORCE_KIND_ONE(name) +1
inline constexpr int kForceKindCount = 0 PSYS_FORCE_KINDS(PSYS_FORCE_KIND_ONE);
#undef PSYS_FORCE_KIND_ONE
#define PSYS_FORCE_KIND_ITEM(name) ForceKind::name,
inline constexpr std::array<ForceKind, kForceKindCount> kAllForceKinds = {PSYS_FORCE_KINDS(PSYS_FORCE_KIND_ITEM)};
#undef PSYS_FORCE_KIND_ITEM
std::string_view to_string(ForceKind k);

// A set of force kinds.
class ForceMask {
 public:
  constexpr ForceMask() = default;
  static constexpr ForceMask all() { return ForceMask((1u << kForceKindCount) - 1u); }
  static constexpr ForceMask only(ForceKind k) { return ForceMask(1u << static_cast<int>(k)); }
  constexpr bool has(ForceKind k) const { return (bits_ >> static_cast<int>(k)) & 1u; }
  constexpr ForceMask with(ForceKind k) const { return ForceMask(bits_ | (1u << static_cast<int>(k))); }
  constexpr ForceMask without(ForceKind k) const { return ForceMask(bits_ & ~(1u << static_cast<int>(k))); }
  constexpr ForceMask without(const ForceMask& o) const { return ForceMask(bits_ & ~o.bits_); }
  constexpr ForceMask operator&(const ForceMask& o) const { return ForceMask(bits_ & o.bits_); }
  constexpr ForceMask operator|(const ForceMask& o) const { return ForceMask(bits_ | o.bits_); }
  constexpr bool operator==(const ForceMask&) const = default;

 private:
  constexpr explicit ForceMask(std::uint32_t bits) : bits_(bits) {}
  std::uint32_t bits_ = 0;
};

// The kinds the scene's toggles switch on (springs, damping and drag springs are
// always on when present; force-based planes only in CollisionMode::force;
// bending springs when one has a non-zero stiffness or damping).
ForceMask active_forces(const Scene& scene);

// Where and when forces are evaluated: the integrators evaluate at intermediate
// states, so positions and velocities are passed in rather than read from the scene.
// The forces split by kind into those that read positions (and time) only and
// those that read velocities too. Velocity Verlet evaluates the position part once
// per step (integrators/verlet.cpp). all == position + velocity up to round-off
// (a sum order differs).
enum class ForcePart {
  all,
  position,  // gravity, center, planes, triangles, repulsion
  velocity,  // viscous damping; springs, drag springs and bends, whole (stiffness and damping)
};
struct ForceState {
  double t = 0.0;
  std::span<const Vec2> x;
  std::span<const Vec2> v;
  ForcePart part = ForcePart::all;  // forces() only; the Jacobians and energies are always whole
  // false: the conservative forces alone, for forces() and jacobians(): viscous
  // damping is left out and springs, drag springs and bends act without their
  // damping terms (the implicit step's incremental potential takes the damping
  // from the start of the step, integrators/implicit_euler.cpp).
  bool damping = true;
};

struct EnergyBreakdown {
  double kinetic = 0.0;
  std::array<double, kForceKindCount> potential{};  // 0 for dissipative and inactive kinds

  double potential_total() const;
  double total() const { return kinetic + potential_total(); }
};

// exact: the true Jacobians (checked against finite differences).
// solver: each element's blocks projected so that -K and -D are positive
// semi-definite, which makes M - h D - h^2 K symmetric positive definite for CG:
//   springs and drag springs: the non-symmetric damping term of K is dropped and
//     (1 - L/l) is clamped at 0 (a compressed spring adds no negative stiffness);
//   triangles: the (A - A0) H term is dropped, leaving -k_A g g^T;
//   bending springs: the terms with the angle's Hessian are dropped, leaving
//     -k_b g g^T and -k_d g g^T with g = dtheta/dx;
//   repulsion: the (phi/r)(I - n n^T) term is dropped, leaving phi'(r) n n^T.
// The solver blocks agree with the exact ones to first order near rest.
enum class JacobianMode { exact, solver };

// The Jacobian blocks of the elements of one element kind (springs, drag springs,
// triangles, bending springs), in element order. A two-body kind (a spring) keeps
// one block per element, its (i, i) block: K_jj = K_ii and K_ij = K_ji = -K_ii.
// Any other kind keeps arity^2 blocks per element, block (a, b) of element e at
// arity^2 e + arity a + b. D is empty for a kind without velocity dependence.
struct ElementBlocks {
  std::vector<Mat2> K, D;
};

// The Jacobian blocks K = df/dx and D = df/dv of every element, in element order:
// the input of matrix assembly, and of the finite-difference tests.
struct JacobianBlocks {
  std::vector<Mat2> particle_K, particle_D;            // [particles] diagonal blocks of the per-particle forces
  std::array<ElementBlocks, kForceKindCount> element;  // [kind] empty for a kind that is not an element kind
  std::vector<std::array<Index, 2>> pair_ij;           // [repulsion pairs] i < j, sorted
  std::vector<Mat2> pair_K;                            // [repulsion pairs] the ii block; ij = ji = -ii
  // Particle -> pair incidence, CSR over particles: entries are pair indices, in
  // increasing order of the partner particle.
  std::vector<Index> pair_start, pair_entry;

  ElementBlocks& of(ForceKind k) { return element[int(k)]; }
  const ElementBlocks& of(ForceKind k) const { return element[int(k)]; }

  // Dense 2n x 2n matrices (tests and small systems only).
  Eigen::MatrixXd dense_K(const Scene& scene) const;
  Eigen::MatrixXd dense_D(const Scene& scene) const;
};

// Thrown when the particles are packed so densely within the repulsion radius that
// one pair sweep would examine more than max_candidate_pairs(n) pairs (all n on one
// point would need n^2): a clear stop instead of a run that never ends or fills
// the memory with pairs.
class TooManyPairs : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
// 128 per particle (about 4 times the 30 a full sweep of an even spread with 15
// neighbours examines) plus 2^24, so that small scenes may cluster freely. The
// guard lives with the neighbour list (forces/neighbour_list.cpp), which applies it.
std::int64_t max_candidate_pairs(Index particles);

class ForceSystem {
 public:
  // Holds a reference to the scene; call rebuild_topology() after changing its
  // element arrays (springs, triangles, bends, drag springs).
  explicit ForceSystem(const Scene& scene, Execution execution = {});
  ~ForceSystem();
  ForceSystem(const ForceSystem&) = delete;
  ForceSystem& operator=(const ForceSystem&) = delete;

  void rebuild_topology();
  // Changes with every rebuild_topology(): what is built over the incidences (the
  // system matrix's pattern) knows when to rebuild.
  std::uint64_t topology_version() const { return topology_version_; }
  // Element kind k's particle -> element incidence (entries arity e + corner), as
  // of the last rebuild_topology(): the force gather's and the system matrix's.
  const detail::Incidence& incidence(ForceKind k) const;
  const Scene& scene() const { return scene_; }
  const Execution& execution() const { return exec_; }

  // f = total force of the active kinds (or of `mask`) on every particle.
  void forces(const ForceState& s, std::span<Vec2> f);
  void forces(const ForceState& s, std::span<Vec2> f, ForceMask mask);

  // The Jacobian blocks of the active kinds (or of `mask`).
  void jacobians(const ForceState& s, JacobianBlocks& out, JacobianMode mode = JacobianMode::exact);
  void jacobians(const ForceState& s, JacobianBlocks& out, ForceMask mask, JacobianMode mode = JacobianMode::exact);

  // y = K v (or D v) from the blocks, without forming a matrix. Deterministic.
  enum class Part { K, D };
  void apply(const JacobianBlocks& J, Part part, std::span<const Vec2> v, std::span<Vec2> y);

  // Kinetic energy and the potential of each active conservative kind.
  EnergyBreakdown energy(const ForceState& s) const;

  // While a SamePositions lives, every evaluation reuses the grid the first one
  // built: the caller promises that the positions do not change meanwhile (the
  // implicit step's forces and Jacobians at one state build the grid once).
  class SamePositions {
   public:
    explicit SamePositions(ForceSystem& fs) : fs_(fs) { fs_.same_positions_ = true; }
    ~SamePositions() { fs_.same_positions_ = fs_.grid_current_ = fs_.list_current_ = false; }
    SamePositions(const SamePositions&) = delete;
    SamePositions& operator=(const SamePositions&) = delete;

   private:
    ForceSystem& fs_;
  };

  // The repulsion's grid as last built: by the neighbour list (at R (1 + skin),
  // when forces() rebuilt it) or by jacobians() and energy() (at R).
  const UniformGrid& grid() const { return grid_; }

  // The repulsion's forces run over a neighbour list (engine/src/forces/
  // neighbour_list.hpp) that forces() reuses while no particle has moved
  // repulsion_skin R / 2 since its build, checked at every evaluation against the
  // positions given, whatever wrote them. invalidate: the next evaluation rebuilds
  // it (after a reorder, for locality, or a topology change). restore: the next
  // evaluation rebuilds it at x_build (neighbour_list_positions() of a saved
  // state; empty: invalidate), so that a resumed run sums in the same order.
  void invalidate_neighbour_list();
  void restore_neighbour_list(std::span<const Vec2> x_build);
  std::vector<Vec2> neighbour_list_positions() const;      // empty while none is valid
  std::int64_t neighbour_list_builds() const;              // since construction
  const repulsion::NeighbourList& neighbour_list() const;  // internal (tests, benchmarks)

  // Evaluations since construction: forces() calls that include the position
  // forces (ForcePart all or position, what IntegratorInfo::force_evaluations
  // counts; a velocity-part call is not one), and jacobians() calls. What a run
  // costs in evaluations (psys accuracy, summary.json's "evaluations").
  std::int64_t force_evaluations() const { return force_evaluations_; }
  std::int64_t jacobian_evaluations() const { return jacobian_evaluations_; }

  // Phase timings of every evaluation go to `p` (profile.hpp); nullptr: none.
  void set_profiler(Profiler* p) { profiler_ = p; }
  Profiler* profiler() const { return profiler_; }

 private:
  // Builds grid_ at s.x with the repulsion radius; throws TooManyPairs.
  const UniformGrid& build_grid(const ForceState& s) const;
  // Makes the neighbour list valid for s.x (rebuilding it in grid_ if need be).
  void update_neighbour_list(const ForceState& s);

  const Scene& scene_;
  Execution exec_;
  // Scratch, reused by every evaluation (forces/table.hpp): each element kind's
  // force slots and particle incidence, the repulsion's pair list.
  struct Scratch;
  std::unique_ptr<Scratch> scratch_;
  // Rebuilt by every evaluation with the repulsion on (also by energy()).
  mutable UniformGrid grid_;
  bool same_positions_ = false;        // inside a SamePositions
  mutable bool grid_current_ = false;  // grid_ was built inside it
  bool list_current_ = false;          // the neighbour list was checked inside it
  Profiler* profiler_ = nullptr;
  std::uint64_t topology_version_ = 0;
  std::int64_t force_evaluations_ = 0, jacobian_evaluations_ = 0;
};

}  // namespace psys
