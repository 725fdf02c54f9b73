#include "forces/area.hpp"
#include "forces/center.hpp"
#include "forces/damping.hpp"
#include "forces/drag.hpp"
#include "forces/gravity.hpp"
#include "forces/plane.hpp"
#include "forces/repulsion.hpp"
#include "forces/spring.hpp"
#include "parallel.hpp"
#include "psys/detail/incidence.hpp"
#include "psys/forces.hpp"
#include "psys/profile.hpp"

namespace psys {

std::string_view to_string(ForceKind k) {
  switch (k) {
    case ForceKind::gravity: return "gravity";
    case ForceKind::center: return "center";
    case ForceKind::damping: return "damping";
    case ForceKind::plane: return "plane";
    case ForceKind::spring: return "spring";
    case ForceKind::drag: return "drag";
    case ForceKind::area: return "area";
    case ForceKind::repulsion: return "repulsion";
  }
  return "?";
}

ForceMask active_forces(const Scene& scene) {
  ForceMask m = ForceMask::all();
  if (scene.toggles.external != ExternalForce::gravity) m = m.without(ForceKind::gravity);
  if (scene.toggles.external != ExternalForce::center) m = m.without(ForceKind::center);
  if (scene.toggles.collisions != CollisionMode::force) m = m.without(ForceKind::plane);
  if (!scene.toggles.area) m = m.without(ForceKind::area);
  if (!scene.toggles.repulsion) m = m.without(ForceKind::repulsion);
  return m;
}

double EnergyBreakdown::potential_total() const {
  double u = 0.0;
  for (double p : potential) u += p;
  return u;
}

namespace {
// Where a shared stage's time goes when none of its timed pieces ran (zeroing the
// output only): the first kind evaluated.
Phase first_phase(ForceMask mask, Phase (*phase_of)(ForceKind)) {
  for (ForceKind k : kAllForceKinds)
    if (mask.has(k)) return phase_of(k);
  return Phase::integration;
}
}  // namespace

std::int64_t max_candidate_pairs(Index particles) { return 128 * std::int64_t(particles) + (std::int64_t{1} << 24); }

const UniformGrid& ForceSystem::build_grid(const ForceState& s) const {
  const PhaseScope timed(profiler_, Phase::grid_build);
  grid_.build(exec_, s.x, scene_.params.repulsion_radius);
  const Index n = Index(s.x.size());
  if (grid_.candidate_pairs() > max_candidate_pairs(n))
    throw TooManyPairs("repulsion: the " + std::to_string(n) + " particles are packed so densely that a pair sweep " +
                       "would examine " + std::to_string(grid_.candidate_pairs()) + " candidate pairs (the limit is " +
                       std::to_string(max_candidate_pairs(n)) + "); many particles sit within repulsion_radius " +
                       std::to_string(scene_.params.repulsion_radius) + " of one another: spread them out or " +
                       "lower repulsion_radius");
  return grid_;
}

ForceSystem::ForceSystem(const Scene& scene, Execution execution) : scene_(scene), exec_(execution) {
  rebuild_topology();
}

void ForceSystem::rebuild_topology() {
  const Index n = scene_.particles.size();
  spring_incidence_.build(n, scene_.springs.ij);
  triangle_incidence_.build(n, scene_.triangles.ijk);
  spring_f_.resize(scene_.springs.ij.size());
  triangle_f_.resize(3 * scene_.triangles.ijk.size());
}

void ForceSystem::forces(const ForceState& s, std::span<Vec2> f) { forces(s, f, active_forces(scene_)); }

void ForceSystem::forces(const ForceState& s, std::span<Vec2> f, ForceMask mask) {
  const Scene& sc = scene_;
  const bool springs = mask.has(ForceKind::spring) && sc.springs.size() > 0;
  const bool triangles = mask.has(ForceKind::area) && sc.triangles.size() > 0;
  const bool repulsion = mask.has(ForceKind::repulsion) && sc.particles.size() > 1;
  if (repulsion) build_grid(s);

  // Stage 1: element forces into their own slots.
  if (springs) {
    const PhaseScope timed(profiler_, Phase::force_spring);
    detail::for_ranges(exec_, sc.springs.ij.size(), [&](std::size_t b, std::size_t e) {
      spring::element_forces(sc, s, Index(b), Index(e), spring_f_.data());
    });
  }
  if (triangles) {
    const PhaseScope timed(profiler_, Phase::force_area);
    detail::for_ranges(exec_, sc.triangles.ijk.size(), [&](std::size_t b, std::size_t e) {
      area::element_forces(sc, s, Index(b), Index(e), triangle_f_.data());
    });
  }

  // Stage 2: per particle, in a fixed order: per-particle kinds, springs, triangles;
  // then the repulsion over the grid (its own fixed order).
  {
    SharedPhases timed(profiler_, first_phase(mask, force_phase));
    detail::for_ranges(exec_, sc.particles.x.size(), [&](std::size_t b, std::size_t e) {
      const detail::ParticleRange r{sc, s, Index(b), Index(e)};
      for (std::size_t i = b; i < e; ++i) f[i].setZero();
      if (mask.has(ForceKind::gravity)) timed.time(Phase::force_gravity, [&] { gravity::add_forces(r, f.data()); });
      if (mask.has(ForceKind::center)) timed.time(Phase::force_center, [&] { center::add_forces(r, f.data()); });
      if (mask.has(ForceKind::damping)) timed.time(Phase::force_damping, [&] { damping::add_forces(r, f.data()); });
      if (mask.has(ForceKind::plane)) timed.time(Phase::force_plane, [&] { plane::add_forces(r, f.data()); });
      if (springs)
        timed.time(Phase::force_spring, [&] {
          for (std::size_t i = b; i < e; ++i)
            for (Index k = spring_incidence_.start[i]; k < spring_incidence_.start[i + 1]; ++k) {
              const Index entry = spring_incidence_.entry[k];
              const Vec2& fs = spring_f_[entry >> 1];
              if (entry & 1)
                f[i] -= fs;
              else
                f[i] += fs;
            }
        });
      if (triangles)
        timed.time(Phase::force_area, [&] {
          for (std::size_t i = b; i < e; ++i)
            for (Index k = triangle_incidence_.start[i]; k < triangle_incidence_.start[i + 1]; ++k)
              f[i] += triangle_f_[triangle_incidence_.entry[k]];
        });
    });
  }
  if (repulsion) {
    const PhaseScope timed(profiler_, Phase::force_repulsion);
    repulsion::add_forces_grid(exec_, sc, grid_, sorted_f_, f.data());
  }

  // Stage 3: drag springs, serially in index order.
  if (mask.has(ForceKind::drag) && sc.drags.size() > 0) {
    const PhaseScope timed(profiler_, Phase::force_drag);
    drag_f_.resize(sc.drags.particle.size());
    drag::element_forces(sc, s, 0, sc.drags.size(), drag_f_.data());
    for (Index d = 0; d < sc.drags.size(); ++d) f[sc.drags.particle[d]] += drag_f_[d];
  }
}

void ForceSystem::jacobians(const ForceState& s, JacobianBlocks& out, JacobianMode mode) {
  jacobians(s, out, active_forces(scene_), mode);
}

void ForceSystem::jacobians(const ForceState& s, JacobianBlocks& out, ForceMask mask, JacobianMode mode) {
  const Scene& sc = scene_;
  const std::size_t n = sc.particles.x.size();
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
      if (mask.has(ForceKind::center))
        timed.time(Phase::jacobian_center, [&] { center::add_blocks(r, out.particle_K.data()); });
      if (mask.has(ForceKind::damping))
        timed.time(Phase::jacobian_damping, [&] { damping::add_blocks(r, out.particle_D.data()); });
      if (mask.has(ForceKind::plane))
        timed.time(Phase::jacobian_plane, [&] { plane::add_blocks(r, out.particle_K.data()); });
    });
  }

  const std::size_t ns = mask.has(ForceKind::spring) ? sc.springs.ij.size() : 0;
  out.spring_K.resize(ns);
  out.spring_D.resize(ns);
  if (ns > 0) {
    const PhaseScope timed(profiler_, Phase::jacobian_spring);
    detail::for_ranges(exec_, ns, [&](std::size_t b, std::size_t e) {
      spring::element_blocks(sc, s, Index(b), Index(e), mode, out.spring_K.data(), out.spring_D.data());
    });
  }

  const std::size_t nt = mask.has(ForceKind::area) ? sc.triangles.ijk.size() : 0;
  out.triangle_K.resize(nt);
  if (nt > 0) {
    const PhaseScope timed(profiler_, Phase::jacobian_area);
    detail::for_ranges(exec_, nt, [&](std::size_t b, std::size_t e) {
      area::element_blocks(sc, s, Index(b), Index(e), mode, out.triangle_K.data());
    });
  }

  const std::size_t nd = mask.has(ForceKind::drag) ? sc.drags.particle.size() : 0;
  out.drag_K.resize(nd);
  out.drag_D.resize(nd);
  if (nd > 0) {
    const PhaseScope timed(profiler_, Phase::jacobian_drag);
    drag::element_blocks(sc, s, 0, Index(nd), mode, out.drag_K.data(), out.drag_D.data());
  }

  if (mask.has(ForceKind::repulsion) && n > 1) {
    const UniformGrid& grid = build_grid(s);
    const PhaseScope timed(profiler_, Phase::jacobian_repulsion);
    repulsion::pair_blocks_grid(exec_, sc, s, grid, mode, out, pair_scratch_);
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
  const bool K = part == Part::K;
  const auto& pd = K ? J.particle_K : J.particle_D;
  const auto& sd = K ? J.spring_K : J.spring_D;
  const auto& dd = K ? J.drag_K : J.drag_D;
  const bool triangles = K && !J.triangle_K.empty();
  const bool pairs = K && !J.pair_K.empty();
  // Stage 1: each triangle's three output rows into its slots.
  if (triangles) {
    triangle_y_.resize(3 * J.triangle_K.size());
    detail::for_ranges(exec_, J.triangle_K.size(), [&](std::size_t b, std::size_t e) {
      for (std::size_t t = b; t < e; ++t) {
        const auto& c = sc.triangles.ijk[t];
        for (int a = 0; a < 3; ++a)
          triangle_y_[3 * t + a] = J.triangle_K[t][3 * a + 0] * v[c[0]] + J.triangle_K[t][3 * a + 1] * v[c[1]] +
                                   J.triangle_K[t][3 * a + 2] * v[c[2]];
      }
    });
  }
  // Stage 2: per particle, in the same fixed order as the force gather.
  detail::for_ranges(exec_, sc.particles.x.size(), [&](std::size_t b, std::size_t e) {
    for (std::size_t i = b; i < e; ++i) {
      Vec2 yi = pd[i] * v[i];
      if (!sd.empty())
        for (Index k = spring_incidence_.start[i]; k < spring_incidence_.start[i + 1]; ++k) {
          const Index s = spring_incidence_.entry[k] >> 1;
          const Index other = sc.springs.ij[s][(spring_incidence_.entry[k] & 1) ? 0 : 1];
          yi += sd[s] * (v[i] - v[other]);
        }
      if (triangles)
        for (Index k = triangle_incidence_.start[i]; k < triangle_incidence_.start[i + 1]; ++k)
          yi += triangle_y_[triangle_incidence_.entry[k]];
      if (pairs)
        for (Index k = J.pair_start[i]; k < J.pair_start[i + 1]; ++k) {
          const auto& ij = J.pair_ij[J.pair_entry[k]];
          yi += J.pair_K[J.pair_entry[k]] * (v[i] - v[ij[0] == Index(i) ? ij[1] : ij[0]]);
        }
      y[i] = yi;
    }
  });
  // Drag springs, serially in index order.
  for (std::size_t d = 0; d < dd.size(); ++d) y[sc.drags.particle[d]] += dd[d] * v[sc.drags.particle[d]];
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
  auto particle_sum = [&](auto&& fn) {
    return detail::deterministic_sum(exec_, n, [&](std::size_t b, std::size_t e) {
      return fn(detail::ParticleRange{sc, s, Index(b), Index(e)});
    });
  };
  auto element_sum = [&](std::size_t count, auto&& fn) {
    return detail::deterministic_sum(exec_, count,
                                     [&](std::size_t b, std::size_t e) { return fn(sc, s, Index(b), Index(e)); });
  };
  auto& U = E.potential;
  if (mask.has(ForceKind::gravity)) U[int(ForceKind::gravity)] = particle_sum(gravity::range_energy);
  if (mask.has(ForceKind::center)) U[int(ForceKind::center)] = particle_sum(center::range_energy);
  if (mask.has(ForceKind::plane)) U[int(ForceKind::plane)] = particle_sum(plane::range_energy);
  if (mask.has(ForceKind::spring)) U[int(ForceKind::spring)] = element_sum(sc.springs.ij.size(), spring::range_energy);
  if (mask.has(ForceKind::area)) U[int(ForceKind::area)] = element_sum(sc.triangles.ijk.size(), area::range_energy);
  if (mask.has(ForceKind::drag)) U[int(ForceKind::drag)] = drag::range_energy(sc, s, 0, sc.drags.size());
  if (mask.has(ForceKind::repulsion) && n > 1) {
    build_grid(s);
    U[int(ForceKind::repulsion)] = detail::deterministic_sum(
        exec_, n, [&](std::size_t b, std::size_t e) { return repulsion::energy_grid(sc, grid_, Index(b), Index(e)); });
  }
  return E;
}

}  // namespace psys
