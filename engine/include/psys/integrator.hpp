// Time integrators: thin layers over ForceSystem. Each advances the scene's
// positions and velocities from t to t + h; locked particles never move.
#pragma once

#include <memory>
#include <optional>
#include <span>
#include <string_view>
#include <vector>

#include "psys/forces.hpp"
#include "psys/implicit.hpp"
#include "psys/scene.hpp"

namespace psys {

// The integrators, in the order they are listed everywhere (help, stability
// study, viewer). Each is one line here, one row of the table in
// integrators/integrator.cpp (its name, order, ... and factory: IntegratorInfo)
// and one file in engine/src/integrators/ with its class and its factory
// detail::make_<kind> (docs/architecture.md, "Adding an integrator").
#define PSYS_INTEGRATORS(X) \
  X(explicit_euler)         \
  X(symplectic_euler)       \
  X(midpoint)               \
  X(verlet)                 \
  X(rk4)                    \
  X(forest_ruth)            \
  X(implicit_euler)
#define PSYS_INTEGRATOR_ENUM(kind) kind,
enum class IntegratorKind { PSYS_INTEGRATORS(PSYS_INTEGRATOR_ENUM) };
#undef PSYS_INTEGRATOR_ENUM
#define PSYS_INTEGRATOR_ITEM(kind) IntegratorKind::kind,
inline constexpr IntegratorKind kAllIntegrators[] = {PSYS_INTEGRATORS(PSYS_INTEGRATOR_ITEM)};
#undef PSYS_INTEGRATOR_ITEM

// The name (IntegratorInfo::name; "?" for a value outside the enum), and the
// integrator of a name.
std::string_view to_string(IntegratorKind k);
std::optional<IntegratorKind> parse_integrator(std::string_view name);
// Global order of accuracy in h (IntegratorInfo::order).
int order_of_accuracy(IntegratorKind k);

// What one step reads and writes, rebuilt by the caller every step.
struct StepContext {
  Scene& scene;         // x and v are advanced in place
  ForceSystem& forces;  // evaluates the scene's active forces
  double t;             // time at the start of the step
  double h;             // step size
  double t_end;         // time at the end: t + h up to round-off, and exactly the next step's t
  ForceMask active;     // active_forces(scene), found once per step
};

// ImplicitSettings::newton_iterations: Newton iterations until converged
// (kNewtonAuto, at most kAutoNewtonIterations linear solves), or a count of at
// most kMaxNewtonIterations. Each Newton iteration's line search evaluates the
// incremental potential at most kMaxLineSearchTrials times. The landing 200k
// jelly, started from the linearised step, takes up to 80 solves at h = 0.1 and
// 124 at h = 0.05.
inline constexpr int kNewtonAuto = 0;
inline constexpr int kMaxNewtonIterations = 200;
inline constexpr int kAutoNewtonIterations = kMaxNewtonIterations;
inline constexpr int kMaxLineSearchTrials = 20;
inline constexpr double kDefaultNewtonTolerance = 1e-2;

// Options of the implicit step (the CG tolerance and iteration cap are scene
// parameters: cg_tolerance, cg_max_iterations).
struct ImplicitSettings {
  Preconditioner preconditioner = Preconditioner::automatic;
  // Linear solves per step. 1: the linearised step of Baraff & Witkin alone.
  // K > 1: that step, then up to K - 1 Newton iterations with a line search on the
  // step's incremental potential, stopping once converged. kNewtonAuto: until
  // converged (at most kAutoNewtonIterations solves), the converged backward
  // Euler step.
  int newton_iterations = kNewtonAuto;
  // Converged: the acceleration residual ||M^-1 g / h||_M at most newton_tolerance
  // (||dv / h||_M + |gravity|), mass-weighted RMS norms, g the residual
  // M dv - h f(x', v') of backward Euler (integrators/implicit_euler.cpp).
  double newton_tolerance = kDefaultNewtonTolerance;
  // CG's initial guess: 0, the previous step's dv, or the linear extrapolation
  // 2 dv[n-1] - dv[n-2] of the last two (smooth motion makes dv nearly linear in
  // time: on a falling and landing 10k jelly, 36 instead of 51 iterations a step).
  enum class WarmStart { none, previous, extrapolated };
  WarmStart warm_start = WarmStart::extrapolated;
  // Store the system matrix's values in single precision (SystemMatrix::set_single_precision).
  bool single_precision_matrix = false;
};

std::string_view to_string(ImplicitSettings::WarmStart w);  // none, previous, extrapolated

// What the last step's linear solves did.
struct SolveReport {
  int cg_iterations = 0;                                         // summed over Newton iterations
  int newton_iterations = 0;                                     // linear solves this step
  int line_search_evaluations = 0;                               // evaluations of the incremental potential
  bool newton_converged = true;                                  // met newton_tolerance (with Newton iterations)
  double newton_residual = 0;                                    // the last acceleration residual [m/s^2]
  double relative_residual = 0;                                  // the worst final CG residual of the step
  bool converged = true;                                         // every solve reached its tolerance
  Preconditioner preconditioner = Preconditioner::block_jacobi;  // the last solve's (automatic: its choice)
};

// What a method carries from one step to the next, for checkpoints: arrays with
// one entry per particle (in the scene's current order) and scalars. Empty for
// methods that carry nothing.
struct IntegratorState {
  std::vector<std::vector<Vec2>> per_particle;
  std::vector<double> scalars;
};

class Integrator {
 public:
  virtual ~Integrator() = default;
  virtual IntegratorKind kind() const = 0;
  // Advances scene.particles.x and .v from ctx.t to ctx.t + ctx.h.
  virtual void step(const StepContext& ctx) = 0;
  // Forgets whatever a method carries from step to step (none of the explicit ones
  // carry anything; warm starts of the implicit step will).
  virtual void reset() {}
  // The scene may have been edited between steps (parameters, toggles, elements,
  // positions): forces a method cached from it are stale. Simulation calls this from
  // mutable_scene(), topology_changed() and restore().
  virtual void scene_edited() {}
  // The particles were reordered (permute_particles): per-particle state carried
  // between steps must follow them. Scratch needs nothing.
  virtual void permute(std::span<const Index> new_to_old) { (void)new_to_old; }
  // The carried state, and putting it back (a resumed run). restore_carried_state
  // throws std::invalid_argument for a state this method could not have made; the
  // per-particle sizes are the caller's to check.
  virtual IntegratorState carried_state() const { return {}; }
  virtual void restore_carried_state(const IntegratorState& s);
  // The last step's linear solves, for methods that solve (nullptr otherwise).
  virtual const SolveReport* last_solve() const { return nullptr; }
};

// One integrator's row of the table.
struct IntegratorInfo {
  IntegratorKind kind;
  // The command line's (--integrator), scene files' ("integrator"), checkpoints'
  // and Python's name.
  std::string_view name;
  std::string_view title;  // for people: "velocity Verlet" (the viewer's menu)
  int order;               // global order of accuracy in h (checked by the IntegratorOrder tests)
  bool implicit;           // solves a linear system every step (else explicit)
  bool symplectic;         // symplectic for conservative forces: a bounded energy error
  // Evaluations of the position forces a step (the costly ones: the repulsion,
  // triangles, planes) once a run is going: Verlet's first step, and its first
  // after an edit of the scene, take one more; the implicit step's Newton
  // iterations and line searches add theirs.
  int force_evaluations;
  std::string_view help;  // one line (psys run --help-integrators)
  std::unique_ptr<Integrator> (*make)(const ImplicitSettings& implicit);
};

// Every integrator, in IntegratorKind order (kAllIntegrators).
std::span<const IntegratorInfo> integrators();
// Its row; throws std::invalid_argument for a value outside the enum.
const IntegratorInfo& integrator_info(IntegratorKind kind);

// integrator_info(kind).make (nullptr for a value outside the enum).
std::unique_ptr<Integrator> make_integrator(IntegratorKind kind, const ImplicitSettings& implicit = {});

}  // namespace psys
