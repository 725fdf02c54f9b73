#include <cmath>
#include <stdexcept>
#include <string>

#include "integrators/common.hpp"
#include "integrators/methods.hpp"
#include "psys/profile.hpp"

namespace psys::detail {

void ImplicitEuler::reset() {
  matrix_.reset();
  matrix_forces_ = nullptr;
  dv_history_ = 0;
  solver_->reset();
}

void ImplicitEuler::permute(std::span<const Index> new_to_old) {
  // The warm start follows the particles; the matrix pattern is rebuilt for the
  // renumbered topology (the scene has already been permuted).
  psys::permute(dv_, new_to_old);
  psys::permute(dv_before_, new_to_old);
  if (matrix_) matrix_->rebuild_pattern();
}

IntegratorState ImplicitEuler::carried_state() const {
  IntegratorState s{{dv_, dv_before_}, {double(dv_history_), dv_h_}};
  const std::vector<double> solver = solver_->carried_state();
  s.scalars.insert(s.scalars.end(), solver.begin(), solver.end());
  return s;
}

void ImplicitEuler::restore_carried_state(const IntegratorState& s) {
  if (s.per_particle.empty() && s.scalars.empty()) {  // no warm start: the next step starts cold
    dv_history_ = 0;
    return;
  }
  const std::size_t scalars = 2 + solver_->carried_state().size();
  if (s.per_particle.size() != 2 || s.scalars.size() != scalars ||
      !(s.scalars[0] == 0 || s.scalars[0] == 1 || s.scalars[0] == 2) || !std::isfinite(s.scalars[1]))
    throw std::invalid_argument("not an implicit-euler warm start (2 arrays, " + std::to_string(scalars) +
                                " scalars: history 0..2, a finite h and the preconditioner's state)");
  solver_->restore_carried_state(std::span<const double>(s.scalars).subspan(2));
  dv_ = s.per_particle[0];
  dv_before_ = s.per_particle[1];
  dv_history_ = int(s.scalars[0]);
  dv_h_ = s.scalars[1];
}

}  // namespace psys::detail

namespace psys {

// Linearised step at (x0, v0): A dv = h (f0 + h K v0) for the smooth forces.
// Penalty contacts are linearised at the predicted position x0 + h v0 instead: a
// particle that reaches a plane during the step then has the plane's stiffness
// in the matrix (linearised at x0, where it is not yet touching, it would have
// none and sink deep into the plane at large steps). Their terms are
//   h f_c(x0 + h v0) on the right and -h^2 K_c(x0 + h v0) in the matrix.
void ImplicitLinearisation::compute(ForceSystem& forces, const Scene& scene, ForceMask active, double t, double h,
                                    const std::function<void()>& after_stage) {
  const auto& p = scene.particles;
  const std::size_t n = p.x.size();
  const Execution& ex = forces.execution();
  auto stage_done = [&] {
    if (after_stage) after_stage();
  };
  const ForceState s0{t, p.x, p.v};
  contacts = active.has(ForceKind::plane);
  const ForceMask smooth = active.without(ForceKind::plane);
  f.resize(n);
  Kv.resize(n);
  {
    const ForceSystem::SamePositions one_grid(forces);  // forces and Jacobians at x0: one grid
    forces.jacobians(s0, J, smooth, JacobianMode::solver);
    stage_done();
    forces.forces(s0, f, smooth);
    stage_done();
  }
  forces.apply(J, ForceSystem::Part::K, p.v, Kv);
  stage_done();
  if (contacts) {
    predicted.resize(n);
    contact_f.resize(n);
    detail::for_ranges(ex, n, [&](std::size_t bgn, std::size_t end) {
      for (std::size_t i = bgn; i < end; ++i) predicted[i] = p.x[i] + h * p.v[i];  // locked: v = 0
    });
    const ForceState sp{t + h, predicted, p.v};
    forces.forces(sp, contact_f, ForceMask::only(ForceKind::plane));
    forces.jacobians(sp, contact_J, ForceMask::only(ForceKind::plane), JacobianMode::solver);
    detail::for_ranges(ex, n, [&](std::size_t bgn, std::size_t end) {
      for (std::size_t i = bgn; i < end; ++i) J.particle_K[i] += contact_J.particle_K[i];
    });
  }
  stage_done();
}

}  // namespace psys

namespace psys::detail {

void ImplicitEuler::step(const StepContext& c) {
  auto& p = c.scene.particles;
  const std::size_t n = p.x.size();
  const double h = c.h;
  const Execution& ex = c.forces.execution();
  const double tol = c.scene.params.cg_tolerance;
  const int max_it = int(c.scene.params.cg_max_iterations);
  Profiler* const prof = c.forces.profiler();
  auto assemble = [&] {
    const PhaseScope timed(prof, Phase::assembly);
    matrix_->assemble(ex, lin_.J, h);
  };
  if (!matrix_ || matrix_forces_ != &c.forces || matrix_->rows() != Index(n)) {
    const PhaseScope timed(prof, Phase::assembly);  // the pattern
    // A warm start is kept for the scene it was made on (a resumed run restores
    // one before its first step, when there is no matrix yet).
    if (matrix_forces_ != nullptr && matrix_forces_ != &c.forces) dv_history_ = 0;
    matrix_ = std::make_unique<SystemMatrix>(c.forces);
    matrix_->set_single_precision(settings_.single_precision_matrix);
    matrix_forces_ = &c.forces;
  }
  if (dv_.size() != n || settings_.warm_start == ImplicitSettings::WarmStart::none) dv_history_ = 0;
  if (dv_history_ > 0 && h != dv_h_) dv_history_ = 0;  // the old solutions were for another step size
  if (dv_history_ == 0) dv_.assign(n, Vec2::Zero());
  b_.resize(n);
  report_ = SolveReport{};
  auto record = [&](const CgStats& s) {
    report_.cg_iterations += s.iterations;
    report_.preconditioner = s.preconditioner;
    ++report_.newton_iterations;
    // The worst residual, NaN included (std::max would drop a NaN that comes second).
    if (!(s.relative_residual <= report_.relative_residual)) report_.relative_residual = s.relative_residual;
    report_.converged = report_.converged && s.converged;
  };

  lin_.compute(c.forces, c.scene, c.active, c.t, h);
  const double b_norm2 = deterministic_sum(ex, n, [&](std::size_t bgn, std::size_t end) {
    double s = 0.0;
    for (std::size_t i = bgn; i < end; ++i) {
      b_[i] = lin_.rhs(c.scene, h, i);
      s += b_[i].squaredNorm();
    }
    return s;
  });
  assemble();
  // Warm start: dv_ holds the last solution; extrapolate from the last two.
  const bool extrapolate = settings_.warm_start == ImplicitSettings::WarmStart::extrapolated && dv_history_ >= 2;
  dv_before_.resize(n);
  for_ranges(ex, n, [&](std::size_t bgn, std::size_t end) {
    for (std::size_t i = bgn; i < end; ++i) {
      const Vec2 last = dv_[i];
      if (extrapolate) dv_[i] = 2.0 * last - dv_before_[i];
      dv_before_[i] = last;
    }
  });
  record(solver_->solve(ex, *matrix_, b_, dv_, tol, max_it, prof));

  if (settings_.newton_iterations > 1) {
    // Newton trial states in their own arrays: the scene keeps x0, v0 until the end.
    x_trial_ = p.x;
    v_trial_ = p.v;
    delta_.resize(n);
    const double stop = settings_.newton_tolerance * std::sqrt(b_norm2);
    for (int k = 1; k < settings_.newton_iterations; ++k) {
      // The state the current dv gives, and the residual g = M dv - h f there.
      for_free_particles(c, [&](std::size_t i) {
        v_trial_[i] = p.v[i] + dv_[i];
        x_trial_[i] = p.x[i] + h * v_trial_[i];
      });
      const ForceState sk{c.t + h, x_trial_, v_trial_};
      const ForceSystem::SamePositions one_grid(c.forces);  // forces and Jacobians at sk: one grid
      c.forces.forces(sk, lin_.f, c.active);
      const double g_norm2 = deterministic_sum(ex, n, [&](std::size_t bgn, std::size_t end) {
        double s = 0.0;
        for (std::size_t i = bgn; i < end; ++i) {
          b_[i] = p.locked[i] ? Vec2::Zero() : Vec2(h * lin_.f[i] - p.mass[i] * dv_[i]);  // -g
          s += b_[i].squaredNorm();
        }
        return s;
      });
      if (std::sqrt(g_norm2) <= stop) break;
      c.forces.jacobians(sk, lin_.J, c.active, JacobianMode::solver);
      assemble();
      std::fill(delta_.begin(), delta_.end(), Vec2::Zero());
      record(solver_->solve(ex, *matrix_, b_, delta_, tol, max_it, prof));
      for (std::size_t i = 0; i < n; ++i) dv_[i] += delta_[i];
    }
  }

  for_free_particles(c, [&](std::size_t i) {
    p.v[i] += dv_[i];
    p.x[i] += h * p.v[i];
  });
  dv_h_ = h;
  dv_history_ = settings_.warm_start == ImplicitSettings::WarmStart::none ? 0 : std::min(dv_history_ + 1, 2);
}

}  // namespace psys::detail
