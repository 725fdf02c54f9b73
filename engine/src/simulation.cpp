#include "psys/simulation.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "parallel.hpp"
#include "psys/collisions.hpp"
#include "psys/scene_io.hpp"
#include "thread_pinning.hpp"

namespace psys {

Simulation::Simulation(Scene scene, SimulationOptions options)
    : scene_(std::move(scene)),
      options_(options),
      arena_(
          std::make_unique<tbb::task_arena>(options.threads > 0 ? options.threads : int{tbb::task_arena::automatic})),
      forces_(std::make_unique<ForceSystem>(scene_, options.execution)),
      integrator_(make_integrator(options.integrator, options.implicit)) {
  if (options.pin_threads) {
    arena_->initialize();  // an observer needs an initialised arena
    pinning_ = std::make_shared<detail::ThreadPinning>(*arena_);
  }
}

Simulation::~Simulation() = default;

int Simulation::threads() const { return arena_->max_concurrency(); }
std::int64_t Simulation::force_evaluations() const { return forces_->force_evaluations(); }
std::int64_t Simulation::jacobian_evaluations() const { return forces_->jacobian_evaluations(); }

Scene& Simulation::mutable_scene() {
  integrator_->scene_edited();
  return scene_;
}

void Simulation::topology_changed() {
  forces_->rebuild_topology();
  forces_->invalidate_neighbour_list();
  integrator_->reset();
  integrator_->scene_edited();
}

void Simulation::set_profiler(Profiler* p) {
  profiler_ = p;
  forces_->set_profiler(p);
}

// One step is these stages, in order (each a member function below):
//   1. keep_last_good_state  x and v copied, to roll back to if the step fails
//   2. end_of_step_time      the clock's time at the end of the step
//   3. integrate             the integrator's step, then impulse collisions
//   4. advance_clock         steps and time move to the end of the step
//   5. count_neighbour_lists how many steps each neighbour list lasted
//   6. check_step            blow-up checks of the new state
//   7. account_solve         the implicit solve's counts, and its failures as stops
//   8. reorder_particles     every reorder_every steps, with repulsion on
//   or, if the step failed, roll_back to the last good state.
bool Simulation::step() {
  if (blow_up_) return false;
  // Ends the step's timing on every way out.
  struct StepTiming {
    Profiler* p;
    StepTiming(Profiler* prof, std::int64_t step) : p(prof) {
      if (p) p->begin_step(step);
    }
    ~StepTiming() {
      if (p) p->end_step();
    }
  } const step_timing(profiler_, steps_ + 1);
  keep_last_good_state();
  const double t_before = time_;
  const double t_end = end_of_step_time();
  const std::optional<std::string> too_dense = integrate(t_end);
  advance_clock(t_end);
  count_neighbour_lists();
  check_step(too_dense);
  // A step cut short by TooManyPairs stops for that reason: its partial solves are not counted.
  if (!too_dense) account_solve();
  if (!blow_up_) {
    if (options_.reorder_every > 0 && steps_ % options_.reorder_every == 0 && scene_.toggles.repulsion)
      reorder_particles();
    return true;
  }
  roll_back(t_before);
  return false;
}

void Simulation::keep_last_good_state() {
  if (!options_.keep_last_good) return;
  const PhaseScope timed(profiler_, Phase::check);
  auto& p = scene_.particles;
  // Copied on both threads: at 100k particles a serial copy is most of the check.
  last_x_.resize(p.x.size());
  last_v_.resize(p.v.size());
  arena_->execute([&] {
    detail::for_ranges(options_.execution, p.x.size(), [&](std::size_t b, std::size_t e) {
      std::copy(p.x.begin() + std::ptrdiff_t(b), p.x.begin() + std::ptrdiff_t(e), last_x_.begin() + std::ptrdiff_t(b));
      std::copy(p.v.begin() + std::ptrdiff_t(b), p.v.begin() + std::ptrdiff_t(e), last_v_.begin() + std::ptrdiff_t(b));
    });
  });
}

double Simulation::end_of_step_time() {
  const double h = scene_.params.time_step;
  // The clock: t = clock_base + (steps - clock_base_step) h, rebased when h changes.
  if (h != clock_h_) {
    clock_base_ = time_;
    clock_base_step_ = steps_;
    clock_h_ = h;
  }
  return clock_base_ + double(steps_ + 1 - clock_base_step_) * clock_h_;
}

std::optional<std::string> Simulation::integrate(double t_end) {
  std::optional<std::string> too_dense;
  // Entering the arena is part of integration (the first step starts TBB's threads).
  const PhaseScope integrating(profiler_, Phase::integration);
  arena_->execute([&] {
    try {
      integrator_->step(StepContext{scene_, *forces_, time_, scene_.params.time_step, t_end, active_forces(scene_)});
    } catch (const TooManyPairs& e) {  // stops the run like a blow-up, with the last good state
      too_dense = e.what();
      return;
    }
    if (scene_.toggles.collisions == CollisionMode::impulse) {
      const PhaseScope timed(profiler_, Phase::collisions);
      apply_impulse_collisions(scene_, options_.execution);
    }
  });
  return too_dense;
}

void Simulation::advance_clock(double t_end) {
  ++steps_;
  time_ = t_end;
}

void Simulation::count_neighbour_lists() {
  const std::int64_t builds = forces_->neighbour_list_builds();
  if (builds == seen_list_builds_) return;
  lists_.builds += builds - seen_list_builds_;
  seen_list_builds_ = builds;
  if (list_built_step_ >= 0) {
    const std::int64_t lasted = steps_ - list_built_step_;
    lists_.min_steps = lists_.lists ? std::min(lists_.min_steps, lasted) : lasted;
    lists_.max_steps = std::max(lists_.max_steps, lasted);
    lists_.steps += lasted;
    ++lists_.lists;
  }
  list_built_step_ = steps_;
}

void Simulation::check_step(const std::optional<std::string>& too_dense) {
  // A step cut short by TooManyPairs stops for that reason, whatever it left in x and v.
  const PhaseScope timed(profiler_, Phase::check);
  blow_up_ = too_dense ? stop_without_particle(*too_dense) : check_state();
}

void Simulation::account_solve() {
  const SolveReport* r = integrator_->last_solve();
  if (r == nullptr) return;
  ++solver_.steps;
  solver_.cg_iterations += r->cg_iterations;
  solver_.max_cg_iterations = std::max(solver_.max_cg_iterations, r->cg_iterations);
  solver_.newton_iterations += r->newton_iterations;
  solver_.line_search_evaluations += r->line_search_evaluations;
  solver_.max_linear_solves = std::max(solver_.max_linear_solves, r->newton_iterations);
  if (!r->newton_converged) {
    ++solver_.newton_unconverged_steps;
    if (options_.require_convergence && !blow_up_)
      blow_up_ = stop_without_particle("Newton did not converge: acceleration residual " +
                                       number_text(r->newton_residual) + " m/s^2 after " +
                                       std::to_string(r->newton_iterations) + " linear solves (newton_tolerance " +
                                       number_text(options_.implicit.newton_tolerance) + ")");
  }
  if (!(r->relative_residual <= solver_.worst_residual)) solver_.worst_residual = r->relative_residual;  // NaN too
  // A solve that ended with a non-finite residual (diverged, or met a NaN) is
  // what went wrong first, whatever particle the check found.
  if (!std::isfinite(r->relative_residual)) {
    const std::string diverged = "CG diverged (relative residual " + number_text(r->relative_residual) + " after " +
                                 std::to_string(r->cg_iterations) + " iterations)";
    if (blow_up_)
      blow_up_->reason += "; " + diverged;
    else
      blow_up_ = stop_without_particle(diverged);
  }
  if (!r->converged) {
    ++solver_.unconverged_steps;
    if (options_.require_convergence && !blow_up_)
      blow_up_ = stop_without_particle("CG did not converge: relative residual " + number_text(r->relative_residual) +
                                       " after " + std::to_string(r->cg_iterations) + " iterations (cg_tolerance " +
                                       number_text(scene_.params.cg_tolerance) + ")");
  }
}

void Simulation::roll_back(double t_before) {
  if (!options_.keep_last_good) return;
  const PhaseScope timed(profiler_, Phase::check);
  scene_.particles.x = last_x_;
  scene_.particles.v = last_v_;
  --steps_;
  time_ = t_before;
  name_dominant_force(*blow_up_);
}

void Simulation::name_dominant_force(BlowUp& b) {
  if (b.particle < 0 || b.particle >= scene_.particles.size()) return;
  const ForceMask active = active_forces(scene_);
  std::vector<Vec2> f(scene_.particles.x.size());
  try {
    for (ForceKind k : kAllForceKinds) {
      if (!active.has(k)) continue;
      arena_->execute([&] {
        forces_->forces(ForceState{time_, scene_.particles.x, scene_.particles.v}, f, ForceMask::only(k));
      });
      const double m = f[std::size_t(b.particle)].norm();
      if (!b.force || m > b.force_magnitude || !std::isfinite(m)) {
        b.force = k;
        b.force_magnitude = m;
        if (!std::isfinite(m)) return;
      }
    }
  } catch (const TooManyPairs&) {  // the last good state is too dense to sweep: name none
    b.force.reset();
  }
}

std::string_view to_string(IntegratorSource s) {
  switch (s) {
    case IntegratorSource::option: return "option";
    case IntegratorSource::scene: return "scene";
    case IntegratorSource::default_integrator: return "default";
  }
  return "?";
}

IntegratorChoice resolve_integrator(std::optional<IntegratorKind> requested, const Scene& scene) {
  if (requested) return {*requested, IntegratorSource::option};
  if (scene.recommended_integrator) return {*scene.recommended_integrator, IntegratorSource::scene};
  return {kDefaultIntegrator, IntegratorSource::default_integrator};
}

std::string describe(const BlowUp& b) {
  std::ostringstream o;
  o << "blow-up at step " << b.step << " (t = " << b.time << "): ";
  if (b.particle_id >= 0) o << "particle " << b.particle_id << ": ";
  o << b.reason;
  if (b.force) {
    o << "; largest force on it at the last good step: " << to_string(*b.force);
    if (std::isfinite(b.force_magnitude))
      o << " (|f| = " << number_text(b.force_magnitude) << " N)";
    else
      o << " (|f| not finite)";
  }
  return o.str();
}

SimulationState Simulation::state() const {
  return SimulationState{time_,
                         clock_base_,
                         clock_h_,
                         clock_base_step_,
                         steps_,
                         reorders_,
                         solver_,
                         integrator_->carried_state(),
                         forces_->neighbour_list_positions()};
}

void Simulation::restore(const SimulationState& s) {
  for (const auto& a : s.integrator.per_particle)
    if (!a.empty() && a.size() != scene_.particles.x.size())
      throw std::invalid_argument("integrator state has " + std::to_string(a.size()) + " entries for " +
                                  std::to_string(scene_.particles.x.size()) + " particles");
  if (s.steps < 0 || s.clock_base_step < 0 || s.clock_base_step > s.steps || s.reorders < 0)
    throw std::invalid_argument("step counters out of order");
  if (!s.neighbour_list_x.empty() && s.neighbour_list_x.size() != scene_.particles.x.size())
    throw std::invalid_argument("neighbour list state has " + std::to_string(s.neighbour_list_x.size()) +
                                " entries for " + std::to_string(scene_.particles.x.size()) + " particles");
  integrator_->restore_carried_state(s.integrator);
  integrator_->scene_edited();
  forces_->restore_neighbour_list(s.neighbour_list_x);
  list_built_step_ = -1;
  time_ = s.time;
  clock_base_ = s.clock_base;
  clock_h_ = s.clock_h;
  clock_base_step_ = s.clock_base_step;
  steps_ = s.steps;
  reorders_ = s.reorders;
  solver_ = s.solver;
  blow_up_.reset();
}

BlowUp Simulation::stop_without_particle(std::string reason) const {
  return BlowUp{steps_, time_, -1, -1, std::move(reason), std::nullopt, 0.0};  // no particle is at fault
}

std::optional<BlowUp> Simulation::check_state() const {
  const auto& p = scene_.particles;
  const double escape2 = scene_.params.escape_radius * scene_.params.escape_radius;
  // The smallest offending index, whatever the split: integer min is order-free.
  std::atomic<Index> first{std::numeric_limits<Index>::max()};
  arena_->execute([&] {
    const Vec2 *x = p.x.data(), *v = p.v.data();
    // Good: finite x and v (a - a == 0 fails only for inf and NaN) and |x|^2 <=
    // escape^2. Tested without a branch over blocks of 256 (vectorised), and only a
    // block with a bad particle is searched for the first. The & are meant
    // (no short circuit, so no branch); clang would suggest &&.
#if defined(__clang__)
#pragma clang diagnostic push
#pragma clang diagnostic ignored "-Wbitwise-instead-of-logical"
#endif
    auto good = [&](std::size_t i) {
      return ((x[i].x() - x[i].x()) == 0.0) & ((x[i].y() - x[i].y()) == 0.0) & ((v[i].x() - v[i].x()) == 0.0) &
             ((v[i].y() - v[i].y()) == 0.0) & (x[i].squaredNorm() <= escape2);
    };
#if defined(__clang__)
#pragma clang diagnostic pop
#endif
    detail::for_ranges(options_.execution, p.x.size(), [&](std::size_t b, std::size_t e) {
      for (std::size_t b0 = b; b0 < e; b0 += 256) {
        const std::size_t b1 = std::min(e, b0 + 256);
        bool all = true;
        for (std::size_t i = b0; i < b1; ++i) all &= good(i);
        if (all) continue;
        std::size_t i = b0;
        while (good(i)) ++i;
        Index cur = first.load();
        while (Index(i) < cur && !first.compare_exchange_weak(cur, Index(i))) {
        }
        return;  // later particles of this range cannot be smaller
      }
    });
  });
  const Index i = first.load();
  if (i == std::numeric_limits<Index>::max()) return std::nullopt;
  BlowUp b;
  b.step = steps_;
  b.time = time_;
  b.particle = i;
  b.particle_id = p.id[i];
  if (!p.x[i].allFinite())
    b.reason = "non-finite position";
  else if (!p.v[i].allFinite())
    b.reason = "non-finite velocity";
  else
    b.reason =
        "escaped: |x| = " + number_text(p.x[i].norm()) + " > escape_radius " + number_text(scene_.params.escape_radius);
  return b;
}

void Simulation::reorder_particles() {
  const auto& p = scene_.particles;
  if (p.size() < 2 || !(scene_.params.repulsion_radius > 0.0)) return;
  const PhaseScope timed(profiler_, Phase::reorder);
  arena_->execute([&] { reorder_grid_.build(options_.execution, p.x, scene_.params.repulsion_radius); });
  new_to_old_.assign(reorder_grid_.order().begin(), reorder_grid_.order().end());
  permute_particles(scene_, new_to_old_);
  forces_->rebuild_topology();
  forces_->invalidate_neighbour_list();  // rebuilt in the new order, where neighbours sit close
  integrator_->permute(new_to_old_);
  ++reorders_;
}

EnergyBreakdown Simulation::energy() const {
  EnergyBreakdown e;
  arena_->execute([&] { e = forces_->energy(ForceState{time_, scene_.particles.x, scene_.particles.v}); });
  return e;
}

std::vector<Vec2> Simulation::current_forces() {
  std::vector<Vec2> f(scene_.particles.x.size());
  arena_->execute([&] { forces_->forces(ForceState{time_, scene_.particles.x, scene_.particles.v}, f); });
  return f;
}

}  // namespace psys
