// A running simulation: a scene, its force system, an integrator, the clock and a
// task arena that fixes the thread count. One step is
//   integrate (forces evaluated inside) -> impulse collisions (if chosen) -> check.
#pragma once

#include <oneapi/tbb/task_arena.h>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "psys/execution.hpp"
#include "psys/forces.hpp"
#include "psys/integrator.hpp"
#include "psys/profile.hpp"
#include "psys/scene.hpp"

namespace psys {

// The bounds every entry point holds a run to (the command line, the viewer,
// Python, a checkpoint's clock): a time step in [kMinTimeStep, kMaxTimeStep] s (a
// step outside is a typo), at most kMaxSteps steps (and every interval of steps).
inline constexpr double kMinTimeStep = 1e-9, kMaxTimeStep = 10.0;
inline constexpr std::int64_t kMaxSteps = 1'000'000'000'000;

// The integrator of a run told none and given a scene that recommends none.
inline constexpr IntegratorKind kDefaultIntegrator = IntegratorKind::symplectic_euler;

// Where a run's integrator came from: asked for (a command-line option), the
// scene's recommendation (Scene::recommended_integrator), or kDefaultIntegrator.
enum class IntegratorSource { option, scene, default_integrator };
std::string_view to_string(IntegratorSource s);  // "option", "scene", "default"

struct IntegratorChoice {
  IntegratorKind kind;
  IntegratorSource source;
};
// The one rule every command follows: the integrator asked for, else the
// scene's, else kDefaultIntegrator.
IntegratorChoice resolve_integrator(std::optional<IntegratorKind> requested, const Scene& scene);

struct SimulationOptions {
  IntegratorKind integrator = kDefaultIntegrator;
  int threads = 0;  // 0: as many as the machine has
  // Pin arena slot i to the i-th allowed CPU while it works (thread_pinning.hpp);
  // helps when another process competes for the CPUs. Results do not change.
  bool pin_threads = false;
  Execution execution{};
  // Keep a copy of the state before each step, so that a blow-up can report (and
  // the caller write) the last good state. Costs one copy of x and v per step.
  bool keep_last_good = true;
  ImplicitSettings implicit{};
  // With the repulsion on, every this many steps the particle arrays are sorted by
  // grid cell (permute_particles), so that neighbours sit close in memory; ids
  // stay with their particles. 0: never. Results change only by round-off (the
  // order of sums), and the same way for any thread count.
  int reorder_every = 100;
  // A step whose linear solve did not reach its tolerance stops the run (as a
  // blow-up does) instead of being counted and carried on from.
  bool require_convergence = false;
};

// The linear solves of a run so far (implicit integrators).
struct SolverSummary {
  std::int64_t steps = 0;                     // steps that solved
  std::int64_t cg_iterations = 0;             // in total
  int max_cg_iterations = 0;                  // in one step
  std::int64_t newton_iterations = 0;         // linear solves in total
  std::int64_t unconverged_steps = 0;         // steps with a solve that missed its tolerance
  double worst_residual = 0.0;                // largest final relative residual of any solve
  std::int64_t line_search_evaluations = 0;   // of the incremental potential, in total
  int max_linear_solves = 0;                  // in one step
  std::int64_t newton_unconverged_steps = 0;  // steps whose Newton iterations missed newton_tolerance
  double mean_cg_iterations() const { return steps ? double(cg_iterations) / double(steps) : 0.0; }
  double mean_linear_solves() const { return steps ? double(newton_iterations) / double(steps) : 0.0; }
  double mean_line_search_evaluations() const { return steps ? double(line_search_evaluations) / double(steps) : 0.0; }
};

// The repulsion's neighbour lists over a run's steps (ForceSystem): how many were
// built, and how many steps each lasted, from the step whose evaluation built it
// to the step that built the next (the lists still in use are not counted).
struct NeighbourListSummary {
  std::int64_t builds = 0;  // lists built during steps
  std::int64_t lists = 0;   // lists replaced, whose lifetime is known
  std::int64_t steps = 0;   // the steps those lasted, in total
  std::int64_t min_steps = 0, max_steps = 0;
  double mean_steps() const { return lists ? double(steps) / double(lists) : 0.0; }
};

// Everything besides the scene and the options that the next step depends on
// (checkpoint.hpp writes it with them).
struct SimulationState {
  double time = 0.0;
  double clock_base = 0.0, clock_h = 0.0;  // the clock: time = clock_base + (steps - clock_base_step) clock_h
  std::int64_t clock_base_step = 0;
  std::int64_t steps = 0;
  std::int64_t reorders = 0;
  SolverSummary solver;
  IntegratorState integrator;
  // The build positions of the repulsion's neighbour list (empty: none), so that a
  // restored simulation rebuilds the same list and sums in the same order.
  std::vector<Vec2> neighbour_list_x;
};

// Why a run stopped early.
struct BlowUp {
  std::int64_t step = 0;  // the step whose result was invalid (1-based: the state after it)
  double time = 0.0;      // the time that step reached
  Index particle = 0;     // the first offending particle (its index, and id in the scene); -1: none
  Index particle_id = 0;
  std::string reason;  // "non-finite position", "non-finite velocity", "escaped ...", "repulsion: ..."
  // The largest force on that particle at the last good state (the usual
  // culprit: the stiff one the step was too long for), if one was found.
  std::optional<ForceKind> force;
  double force_magnitude = 0.0;  // |f| of it [N]
};

// "blow-up at step 12 (t = 0.012): particle 7: non-finite position; largest
// force on it at the last good step: spring (|f| = 3.1e+04 N)"
std::string describe(const BlowUp& b);

class Simulation {
 public:
  Simulation(Scene scene, SimulationOptions options);
  ~Simulation();
  Simulation(const Simulation&) = delete;
  Simulation& operator=(const Simulation&) = delete;

  // Advances one step of scene().params.time_step. Returns false on a blow-up: the
  // state is then rolled back to the last good one (if keep_last_good) and
  // blow_up() says what happened; further steps are refused.
  bool step();

  const Scene& scene() const { return scene_; }
  // For changes between steps (toggles, parameters). Call topology_changed() after
  // changing springs, triangles or particles.
  Scene& mutable_scene();
  void topology_changed();

  double time() const { return time_; }
  std::int64_t steps_taken() const { return steps_; }
  const std::optional<BlowUp>& blow_up() const { return blow_up_; }
  const SolverSummary& solver_summary() const { return solver_; }
  // The last step's linear solves (nullptr for methods that do not solve).
  const SolveReport* last_solve() const { return integrator_->last_solve(); }
  IntegratorKind integrator() const { return integrator_->kind(); }
  int threads() const;

  EnergyBreakdown energy() const;
  // Total force on every particle at the current state.
  std::vector<Vec2> current_forces();
  // Sorts the particle arrays by grid cell now (step() does it every
  // options.reorder_every steps when the repulsion is on).
  void reorder_particles();
  std::int64_t reorders() const { return reorders_; }
  const NeighbourListSummary& neighbour_lists() const { return lists_; }
  // Force and Jacobian evaluations of this object's force system since it was
  // built (ForceSystem::force_evaluations; a resumed run counts from its
  // checkpoint, a blow-up's naming of the force adds its own).
  std::int64_t force_evaluations() const;
  std::int64_t jacobian_evaluations() const;

  const SimulationOptions& options() const { return options_; }
  // The state a checkpoint needs, and putting it back into a simulation built
  // from the checkpoint's scene and options. restore() throws
  // std::invalid_argument if the state does not fit (per-particle arrays of
  // another size, a warm start given to a method that has none); the simulation
  // is then unchanged.
  SimulationState state() const;
  void restore(const SimulationState& s);

  // Times every phase of the following steps and energy evaluations into `p`
  // (not owned; nullptr: no profiling, the default).
  void set_profiler(Profiler* p);
  Profiler* profiler() const { return profiler_; }

 private:
  // The stages of step(), in its order (simulation.cpp lists them).
  void keep_last_good_state();
  double end_of_step_time();
  // The integrator's step and impulse collisions; the reason if the pair sweep
  // stopped it (TooManyPairs).
  std::optional<std::string> integrate(double t_end);
  void advance_clock(double t_end);
  void count_neighbour_lists();
  void check_step(const std::optional<std::string>& too_dense);
  void account_solve();
  void roll_back(double t_before);

  std::optional<BlowUp> check_state() const;
  // Fills b.force from the forces on b.particle at the current state.
  void name_dominant_force(BlowUp& b);
  // A stop at the current step that no particle caused (a solve, the pair sweep).
  BlowUp stop_without_particle(std::string reason) const;

  Scene scene_;
  SimulationOptions options_;
  std::unique_ptr<tbb::task_arena> arena_;
  std::shared_ptr<void> pinning_;  // a detail::ThreadPinning observing arena_, if pin_threads
  std::unique_ptr<ForceSystem> forces_;
  std::unique_ptr<Integrator> integrator_;
  // time() = clock_base_ + (steps_ - clock_base_step_) * clock_h_: exact multiples of
  // h instead of a drifting running sum, rebased whenever h changes.
  double time_ = 0.0;
  double clock_base_ = 0.0, clock_h_ = 0.0;
  std::int64_t clock_base_step_ = 0;
  std::int64_t steps_ = 0;
  std::optional<BlowUp> blow_up_;
  SolverSummary solver_;
  std::vector<Vec2> last_x_, last_v_;
  std::int64_t reorders_ = 0;
  NeighbourListSummary lists_;
  std::int64_t seen_list_builds_ = 0, list_built_step_ = -1;  // of the list in use
  UniformGrid reorder_grid_;       // scratch of reorder_particles(), kept so that a reorder allocates nothing
  std::vector<Index> new_to_old_;  // likewise
  Profiler* profiler_ = nullptr;
};

}  // namespace psys
