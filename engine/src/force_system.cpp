#include "assert.hpp"
#include "forces/table.hpp"
#include "incidence.hpp"

#include <atomic>
#include "parallel.hpp"
#include "psys/forces.hpp"
#include "psys/profile.hpp"
#include "psys/toggles.hpp"

namespace psys {

std::string_view to_string(ForceKind k) {
  switch (k) {
#define PSYS_FORCE_KIND_NAME(name) \
  case ForceKind::name: return #name;
    PSYS_FORCE_KINDS(PSYS_FORCE_KIND_NAME)
#undef PSYS_FORCE_KIND_NAME
  }
  return "?";
}

ForceMask active_forces(const Scene& scene) {
  ForceMask m = ForceMask::all();
  for (const ToggleInfo& t : toggle_table())  // off: what a toggle switches, but not on at its value
    m = m.without(t.switched().without(t.on_at(t.get(scene.toggles))));
  for (const detail::ForceKindOps* k : detail::kinds_of(detail::Shape::element))
    if (m.has(k->kind) && !k->element.acts(scene)) m = m.without(k->kind);
  return m;
}

double EnergyBreakdown::potential_total() const {
  double u = 0.0;
  for (double p : potential) u += p;
  return u;
}

namespace {

using detail::ForceKindOps;
using detail::Shape;

// Where a shared stage's time goes when none of its timed pieces ran (zeroing the
// output only): the first kind evaluated.
Phase first_phase(ForceMask mask, Phase (*phase_of)(ForceKind)) {
  for (ForceKind k : kAllForceKinds)
    if (mask.has(k)) return phase_of(k);
  return Phase::integration;
}

// The element kinds of `mask` with elements, serial or not.
template <class Fn>
void for_element_kinds(const Scene& sc, ForceMask mask, bool serial, Fn&& fn) {
  for (const ForceKindOps* k : detail::element_kinds(serial))
    if (mask.has(k->kind) && k->element.count(sc) > 0) fn(*k);
}

const ForceKindOps* pair_kind(const Scene& sc, ForceMask mask) {
  if (sc.particles.size() < 2) return nullptr;
  for (const ForceKindOps* k : detail::kinds_of(Shape::pairs))
    if (mask.has(k->kind)) return k;
  return nullptr;
}

}  // namespace

struct ForceSystem::Scratch {
  // [kind] the element kinds' force slots (stage 1) and particle -> element
  // incidence: entries are slots_per_element * element + corner.
  std::array<std::vector<Vec2>, kForceKindCount> slots;
  std::array<detail::Incidence, kForceKindCount> incidence;
  std::array<std::vector<Vec2>, kForceKindCount> products;  // apply(): each element's rows (arity > 1, not two-body)
  repulsion::NeighbourList list;                            // the repulsion's forces run over it
  detail::PairScratch pairs;
};

const UniformGrid& ForceSystem::build_grid(const ForceState& s) const {
  if (same_positions_ && grid_current_ && grid_.radius() == scene_.params.repulsion_radius) return grid_;
  const PhaseScope timed(profiler_, Phase::grid_build);
  grid_.build(exec_, s.x, scene_.params.repulsion_radius);
  repulsion::refuse_too_many_candidates(grid_, scene_.params.repulsion_radius);
  grid_current_ = same_positions_;
  return grid_;
}

ForceSystem::ForceSystem(const Scene& scene, Execution execution)
    : scene_(scene), exec_(execution), scratch_(std::make_unique<Scratch>()) {
  rebuild_topology();
}

ForceSystem::~ForceSystem() = default;

void ForceSystem::rebuild_topology() {
  // Unique across force systems, so that a new one never looks like an old one.
  static std::atomic<std::uint64_t> versions{0};
  topology_version_ = ++versions;
  const Index n = scene_.particles.size();
  for (const ForceKindOps* k : detail::force_kinds()) {
    if (k->shape != Shape::element) continue;
    const auto& el = k->element;
    const Index count = el.count(scene_);
    const int kind = int(k->kind);
    // Entries are arity e + corner (two-body: 2 e + side, slot e serving both sides).
    scratch_->incidence[kind].build(n, el.corners(scene_), count, el.arity);
    scratch_->slots[kind].resize(std::size_t(count) * std::size_t(el.slots_per_element()));
  }
}

const detail::Incidence& ForceSystem::incidence(ForceKind k) const { return scratch_->incidence[int(k)]; }

void ForceSystem::forces(const ForceState& s, std::span<Vec2> f) { forces(s, f, active_forces(scene_)); }

void ForceSystem::update_neighbour_list(const ForceState& s) {
  if (same_positions_ && list_current_) return;
  const PhaseScope timed(profiler_, Phase::neighbour_check);  // a build inside is timed as its own phases
  const Scene& sc = scene_;
  if (scratch_->list.update(exec_, s.x, sc.params.repulsion_radius, sc.params.repulsion_skin, grid_, profiler_))
    grid_current_ = false;  // grid_ now holds the list's grid
  list_current_ = same_positions_;
}

void ForceSystem::invalidate_neighbour_list() { scratch_->list.invalidate(); }
void ForceSystem::restore_neighbour_list(std::span<const Vec2> x_build) {
  if (x_build.empty())
    scratch_->list.invalidate();
  else
    scratch_->list.restore(x_build);
}
const repulsion::NeighbourList& ForceSystem::neighbour_list() const { return scratch_->list; }
std::int64_t ForceSystem::neighbour_list_builds() const { return scratch_->list.builds(); }
std::vector<Vec2> ForceSystem::neighbour_list_positions() const { return scratch_->list.build_positions(); }

void ForceSystem::forces(const ForceState& s, std::span<Vec2> f, ForceMask mask) {
  if (s.part != ForcePart::velocity) ++force_evaluations_;
  mask = mask & detail::kinds_in(s.part);
  if (!s.damping) mask = mask.without(ForceKind::damping);
  const Scene& sc = scene_;
  Scratch& w = *scratch_;
  [[maybe_unused]] const std::size_t n = sc.particles.x.size();
  PSYS_ASSERT(s.x.size() == n && s.v.size() == n && f.size() == n, "forces(): x, v and f hold one entry per particle");
  const ForceKindOps* pairs = pair_kind(sc, mask);
  // The list before anything else, so that a scene too dense to sweep stops at once.
  if (pairs) update_neighbour_list(s);

  // Stage 1: element forces into their own slots.
  for_element_kinds(sc, mask, false, [&](const ForceKindOps& k) {
    const PhaseScope timed(profiler_, force_phase(k.kind));
    PSYS_ASSERT(w.slots[int(k.kind)].size() == std::size_t(k.element.count(sc)) * k.element.slots_per_element(),
                "forces(): an element array changed without rebuild_topology()");
    Vec2* slot = w.slots[int(k.kind)].data();
    detail::for_ranges(exec_, std::size_t(k.element.count(sc)),
                       [&](std::size_t b, std::size_t e) { k.element.forces(sc, s, Index(b), Index(e), slot); });
  });

  // Stage 2: per particle, in a fixed order: the per-particle kinds, then the
  // element kinds' slots, each in table order; then the pairs (their own fixed order).
  {
    SharedPhases timed(profiler_, first_phase(mask, force_phase));
    detail::for_ranges(exec_, sc.particles.x.size(), [&](std::size_t b, std::size_t e) {
      const detail::ParticleRange r{sc, s, Index(b), Index(e)};
      for (std::size_t i = b; i < e; ++i) f[i].setZero();
      for (const ForceKindOps* k : detail::kinds_of(Shape::per_particle))
        if (mask.has(k->kind)) timed.time(force_phase(k->kind), [&] { k->particle.add_forces(r, f.data()); });
      for_element_kinds(sc, mask, false, [&](const ForceKindOps& k) {
        const detail::Incidence& inc = w.incidence[int(k.kind)];
        const Vec2* slot = w.slots[int(k.kind)].data();
        timed.time(force_phase(k.kind), [&] {
          // Summed in a register, in incidence order: a sum through f[i] in memory
          // waits on a store per entry. The side's sign is a multiply, not a branch
          // (sides alternate unpredictably); x * -1 is exact, so the sum is unchanged.
          if (k.element.two_body) {
            for (std::size_t i = b; i < e; ++i) {
              Vec2 acc = f[i];
              for (Index q = inc.start[i]; q < inc.start[i + 1]; ++q) {
                const Index entry = inc.entry[q];
                acc += (1.0 - 2.0 * double(entry & 1)) * slot[entry >> 1];
              }
              f[i] = acc;
            }
          } else {
            for (std::size_t i = b; i < e; ++i) {
              Vec2 acc = f[i];
              for (Index q = inc.start[i]; q < inc.start[i + 1]; ++q) acc += slot[inc.entry[q]];
              f[i] = acc;
            }
          }
        });
      });
    });
  }
  if (pairs) {
    const PhaseScope timed(profiler_, force_phase(pairs->kind));
    pairs->pair.add_forces(exec_, sc, w.list, f.data());
  }

  // Stage 3: serial element kinds, evaluated and added in index order.
  for_element_kinds(sc, mask, true, [&](const ForceKindOps& k) {
    const PhaseScope timed(profiler_, force_phase(k.kind));
    const auto& el = k.element;
    const Index count = el.count(sc);
    auto& slot = w.slots[int(k.kind)];
    slot.resize(std::size_t(count) * std::size_t(el.slots_per_element()));
    el.forces(sc, s, 0, count, slot.data());
    const Index* c = el.corners(sc);
    for (std::size_t q = 0; q < std::size_t(count) * std::size_t(el.arity); ++q) f[c[q]] += slot[q];
  });
}

void ForceSystem::jacobians(const ForceState& s, JacobianBlocks& out, JacobianMode mode) {
  jacobians(s, out, active_forces(scene_), mode);
}

void ForceSystem::jacobians(const ForceState& s, JacobianBlocks& out, ForceMask mask, JacobianMode mode) {
  ++jacobian_evaluations_;
  const Scene& sc = scene_;
  const std::size_t n = sc.particles.x.size();
  PSYS_ASSERT(s.x.size() == n && s.v.size() == n, "jacobians(): x and v hold one entry per particle");
  if (!s.damping) mask = mask.without(ForceKind::damping);
  out.particle_K.resize(n);
  out.particle_D.resize(n);
  {
    SharedPhases timed(profiler_, first_phase(mask, jacobian_phase));
    detail::for_ranges(exec_, n, [&](std::size_t b, std::size_t e) {
      const detail::ParticleRange r{sc, s, Index(b), Index(e)};
      for (std::size_t i = b; i < e; ++i) {
        out.particle_K[i].setZero();
        out.particle_D[i].setZero();
      }
      for (const ForceKindOps* k : detail::kinds_of(Shape::per_particle))
        if (k->particle.add_blocks && mask.has(k->kind))
          timed.time(jacobian_phase(k->kind),
                     [&] { k->particle.add_blocks(r, out.particle_K.data(), out.particle_D.data()); });
    });
  }

  for (const ForceKindOps* k : detail::kinds_of(Shape::element)) {
    const auto& el = k->element;
    const std::size_t count = mask.has(k->kind) ? std::size_t(el.count(sc)) : 0;
    ElementBlocks& B = out.of(k->kind);
    B.K.resize(count * std::size_t(el.blocks_per_element()));
    B.D.resize(el.damping_blocks ? B.K.size() : 0);
    if (count == 0) continue;
    const PhaseScope timed(profiler_, jacobian_phase(k->kind));
    Mat2* D = el.damping_blocks ? B.D.data() : nullptr;
    if (el.serial)
      el.blocks(sc, s, 0, Index(count), mode, B.K.data(), D);
    else
      detail::for_ranges(exec_, count, [&](std::size_t b, std::size_t e) {
        el.blocks(sc, s, Index(b), Index(e), mode, B.K.data(), D);
      });
  }

  if (const ForceKindOps* pairs = pair_kind(sc, mask)) {
    update_neighbour_list(s);
    const PhaseScope timed(profiler_, jacobian_phase(pairs->kind));
    pairs->pair.blocks(exec_, sc, s, scratch_->list, mode, out, scratch_->pairs);
  } else {
    out.pair_ij.clear();
    out.pair_K.clear();
    out.pair_start.assign(n + 1, 0);
    out.pair_entry.clear();
  }
}

void ForceSystem::apply(const JacobianBlocks& J, Part part, std::span<const Vec2> v, std::span<Vec2> y) {
  const PhaseScope timed(profiler_, Phase::jacobian_product);
  const Scene& sc = scene_;
  Scratch& w = *scratch_;
  const bool K = part == Part::K;
  const auto& pd = K ? J.particle_K : J.particle_D;
  PSYS_ASSERT(pd.size() == sc.particles.x.size() && v.size() == pd.size() && y.size() == pd.size(),
              "apply(): blocks, v and y are for this scene's particles");
  const auto blocks_of = [&](const ForceKindOps& k) -> const std::vector<Mat2>& {
    return K ? J.of(k.kind).K : J.of(k.kind).D;
  };
  const auto element_kinds = [&](bool serial, auto&& fn) {
    for (const ForceKindOps* k : detail::element_kinds(serial))
      if (!blocks_of(*k).empty()) fn(*k);
  };
  const bool pairs = K && !J.pair_K.empty();
  // Stage 1: the output rows of each element of arity > 1 (not two-body) into its slots.
  element_kinds(false, [&](const ForceKindOps& k) {
    const auto& el = k.element;
    if (el.two_body) return;
    const std::vector<Mat2>& B = blocks_of(k);
    const int A = el.arity;
    const std::size_t count = B.size() / std::size_t(A * A);
    const Index* c = el.corners(sc);
    auto& out = w.products[int(k.kind)];
    out.resize(count * std::size_t(A));
    detail::for_ranges(exec_, count, [&](std::size_t b, std::size_t e) {
      for (std::size_t t = b; t < e; ++t)
        for (int a = 0; a < A; ++a) {
          const Mat2* row = &B[std::size_t(A * A) * t + std::size_t(A * a)];
          Vec2 r = row[0] * v[c[A * t]];
          for (int q = 1; q < A; ++q) r += row[q] * v[c[A * t + q]];
          out[std::size_t(A) * t + std::size_t(a)] = r;
        }
    });
  });
  // Stage 2: per particle, in the same fixed order as the force gather. Each kind's
  // arrays are looked up once here, not per particle.
  struct Gathered {
    const Index *start, *entry, *corners;  // corners: two-body only
    const Mat2* blocks;                    // two-body: one per element
    const Vec2* rows;                      // else: the products of stage 1
  };
  std::array<Gathered, kForceKindCount> kinds{};
  int nk = 0;
  element_kinds(false, [&](const ForceKindOps& k) {
    const detail::Incidence& inc = w.incidence[int(k.kind)];
    const bool two = k.element.two_body;
    kinds[nk++] = {inc.start.data(), inc.entry.data(), two ? k.element.corners(sc) : nullptr,
                   two ? blocks_of(k).data() : nullptr, two ? nullptr : w.products[int(k.kind)].data()};
  });
  detail::for_ranges(exec_, sc.particles.x.size(), [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      Vec2 yi = pd[i] * v[i];
      for (int kk = 0; kk < nk; ++kk) {
        const Gathered& g = kinds[kk];
        if (g.corners) {
          for (Index q = g.start[i]; q < g.start[i + 1]; ++q) {
            const Index el = g.entry[q] >> 1;
            const Index other = g.corners[2 * el + ((g.entry[q] & 1) ? 0 : 1)];
            yi += g.blocks[el] * (v[i] - v[other]);
          }
        } else {
          for (Index q = g.start[i]; q < g.start[i + 1]; ++q) yi += g.rows[g.entry[q]];
        }
      }
      if (pairs)
        for (Index k = J.pair_start[i]; k < J.pair_start[i + 1]; ++k) {
          const auto& ij = J.pair_ij[J.pair_entry[k]];
          yi += J.pair_K[J.pair_entry[k]] * (v[i] - v[ij[0] == Index(i) ? ij[1] : ij[0]]);
        }
      y[i] = yi;
    }
  });
  // Serial element kinds, in index order.
  element_kinds(true, [&](const ForceKindOps& k) {
    const std::vector<Mat2>& B = blocks_of(k);
    const int A = k.element.arity;
    const std::size_t count = B.size() / std::size_t(A * A);
    const Index* c = k.element.corners(sc);
    for (std::size_t t = 0; t < count; ++t)
      for (int a = 0; a < A; ++a)
        for (int q = 0; q < A; ++q)
          y[c[A * t + a]] += B[std::size_t(A * A) * t + std::size_t(A * a + q)] * v[c[A * t + q]];
  });
}

EnergyBreakdown ForceSystem::energy(const ForceState& s) const {
  const PhaseScope timed(profiler_, Phase::energy);
  const Scene& sc = scene_;
  const ForceMask mask = active_forces(sc);
  const std::size_t n = sc.particles.x.size();
  EnergyBreakdown E;
  E.kinetic = detail::deterministic_sum(exec_, n, [&](std::size_t b, std::size_t e) {
    double k = 0.0;
    for (std::size_t i = b; i < e; ++i)
      if (!sc.particles.locked[i]) k += 0.5 * sc.particles.mass[i] * s.v[i].squaredNorm();
    return k;
  });
  for (const ForceKindOps* k : detail::force_kinds()) {
    if (!mask.has(k->kind)) continue;
    double& U = E.potential[int(k->kind)];
    switch (k->shape) {
      case Shape::per_particle:
        if (k->particle.energy)
          U = detail::deterministic_sum(exec_, n, [&](std::size_t b, std::size_t e) {
            return k->particle.energy(detail::ParticleRange{sc, s, Index(b), Index(e)});
          });
        break;
      case Shape::element: {
        const auto& el = k->element;
        if (!el.energy) break;
        if (el.serial)
          U = el.energy(sc, s, 0, el.count(sc));
        else
          U = detail::deterministic_sum(exec_, std::size_t(el.count(sc)), [&](std::size_t b, std::size_t e) {
            return el.energy(sc, s, Index(b), Index(e));
          });
        break;
      }
      case Shape::pairs:
        if (n > 1) {
          build_grid(s);
          U = detail::deterministic_sum(
              exec_, n, [&](std::size_t b, std::size_t e) { return k->pair.energy(sc, grid_, Index(b), Index(e)); });
        }
        break;
    }
  }
  return E;
}

}  // namespace psys
