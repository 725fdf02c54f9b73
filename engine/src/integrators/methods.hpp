// The integrator classes; each is defined in its own file.
#pragma once

#include <memory>

#include "psys/implicit.hpp"
#include "psys/integrator.hpp"

namespace psys::detail {

// x' = x + h v, v' = v + h a(x, v). Order 1; gains energy on oscillators.
class ExplicitEuler final : public Integrator {
 public:
  IntegratorKind kind() const override { return IntegratorKind::explicit_euler; }
  void step(const StepContext& c) override;

 private:
  std::vector<Vec2> f_;
};

// v' = v + h a(x, v), x' = x + h v'. Order 1, symplectic (the course framework's "Euler").
class SymplecticEuler final : public Integrator {
 public:
  IntegratorKind kind() const override { return IntegratorKind::symplectic_euler; }
  void step(const StepContext& c) override;

 private:
  std::vector<Vec2> f_;
};

// RK2 midpoint: (x_m, v_m) = (x, v) + h/2 (v, a(x, v)); (x', v') = (x, v) + h (v_m, a(x_m, v_m)). Order 2.
class Midpoint final : public Integrator {
 public:
  IntegratorKind kind() const override { return IntegratorKind::midpoint; }
  void step(const StepContext& c) override;

 private:
  std::vector<Vec2> f_, xm_, vm_;
};

// Velocity Verlet: x' = x + h v + h^2/2 a(x, v); v' = v + h/2 (a + a(x', v)).
// a' uses the old velocity, as the course framework does. Order 2, symplectic for
// conservative forces. One evaluation of the position forces per step: the position
// part at (t + h, x') serves both a' and the next step's a (verlet.cpp).
class Verlet final : public Integrator {
 public:
  IntegratorKind kind() const override { return IntegratorKind::verlet; }
  void step(const StepContext& c) override;
  void reset() override { cached_ = false; }
  void scene_edited() override { cached_ = false; }
  void permute(std::span<const Index>) override { cached_ = false; }

 private:
  std::vector<Vec2> f0_, f_position_, f_velocity_;
  std::vector<Vec2> v_predicted_;  // v + h a(t, x, v): where the end's velocity forces are read
  // f_position_ holds the position part at (cached_t_, cached_x_) when cached_.
  bool cached_ = false;
  double cached_t_ = 0.0;
  std::vector<Vec2> cached_x_;
};

// Backward Euler. Its first solve is the linearised step of Baraff & Witkin (1998):
//   (M - h D - h^2 K) dv = h (f0 + h K v0),  v' = v0 + dv,  x' = x0 + h v'
// K and D are the solver Jacobians (JacobianMode::solver), so the matrix is SPD and
// the system is solved with preconditioned CG, warm-started from the last dv.
// Penalty plane contacts are linearised at the predicted position x0 + h v0
// (implicit_euler.cpp says why). With more than one iteration (ImplicitSettings::
// newton_iterations), Newton iterations with a line search then minimise the
// step's incremental potential from there (minimise_incremental_potential).
class ImplicitEuler final : public Integrator {
 public:
  explicit ImplicitEuler(const ImplicitSettings& settings)
      : settings_(settings), solver_(make_linear_solver(settings.preconditioner)) {}
  IntegratorKind kind() const override { return IntegratorKind::implicit_euler; }
  void step(const StepContext& c) override;
  void reset() override;
  void permute(std::span<const Index> new_to_old) override;
  // {dv, dv_before} and {history, h, the linear solver's carried state}: the warm
  // start and the automatic preconditioner's choice.
  IntegratorState carried_state() const override;
  void restore_carried_state(const IntegratorState& s) override;
  const SolveReport* last_solve() const override { return &report_; }

 private:
  // The line search: sufficient decrease (Armijo's constant; at most
  // kMaxLineSearchTrials halvings of the step, integrator.hpp), and the round-off of Phi relative to the size of its
  // terms, below which a decrease is not told from none.
  static constexpr double kArmijo = 1e-4;
  static constexpr double kPotentialRoundOff = 1e-13;
  // A Newton direction's CG solve asks for what the goal needs (half of goal /
  // residual), within [kNewtonMinCgTolerance, kNewtonMaxCgTolerance] (and not below
  // cg_tolerance): far from the solution the linear model is not worth solving
  // more exactly than 1e-2.
  static constexpr double kNewtonMinCgTolerance = 1e-2;
  // The linearised solve's tolerance before Newton iterations, as a share of
  // newton_tolerance. Looser starts cost Newton iterations where it converges
  // slowly: at 1/100, 6 of 20 steps of the 200k jelly at h = 0.1 reached the
  // solve cap (2 at 1/1000, as with cg_tolerance).
  static constexpr double kFirstSolveShare = 0.001;
  static constexpr double kNewtonMaxCgTolerance = 0.1;

  void record(const CgStats& s, bool newton);
  void minimise_incremental_potential(const StepContext& c, int limit);

  ImplicitSettings settings_;
  SolveReport report_;
  std::unique_ptr<SystemMatrix> matrix_;  // built on the first step, over that force system
  const ForceSystem* matrix_forces_ = nullptr;
  std::unique_ptr<LinearSolver> solver_;
  ImplicitLinearisation lin_;  // the linearisation at x0; its D blocks serve the Newton iterations
  JacobianBlocks newton_J_;    // the conservative solver blocks at a Newton iterate
  std::vector<Vec2> b_, dv_, delta_, dv_trial_, x_trial_, v_trial_, damping_force_;
  struct DragTerm {
    Index particle;
    Vec2 force;
  };
  std::vector<DragTerm> drag_terms_;  // c0: -D0 dy/dt of each drag spring's target
  std::vector<Vec2> dv_before_;       // the dv of the step before the last (extrapolated warm start)
  int dv_history_ = 0;                // how many of dv_, dv_before_ hold solutions for step size dv_h_
  double dv_h_ = 0.0;
};

}  // namespace psys::detail
