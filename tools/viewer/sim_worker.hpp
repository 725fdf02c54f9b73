// The viewer's simulation thread: owns the Simulation, steps it while the window
// draws, and hands finished frames to the drawing thread.
//
// Threading: the window thread never touches the Simulation. It sends Commands
// (queued under a mutex, applied by the worker between steps, in order) and takes
// the newest Frame from a triple buffer (two swaps under a mutex, no copies):
// neither thread waits for the other's work, so a slow step never stalls drawing
// and a slow draw never stalls stepping. The worker steps in batches of at most
// kBatchSeconds of wall time, reading the commands (the drag cursor among them)
// between batches, and paces simulated time to `speed` times wall time (0: as
// fast as it can); when it cannot keep up it runs in slow motion rather than
// piling up a backlog.
//
// Frames carry what the GPU needs, already in float: positions, per-triangle area
// strain, optional forces; and the topology (radii, locked flags, spring and
// triangle indices) only when it changed (a reset, a load, a reorder of the
// particle arrays), tagged with a version so the drawing thread re-uploads it then.
#pragma once

#include <array>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "psys/profile.hpp"
#include "psys/scene.hpp"
#include "psys/simulation.hpp"

namespace psys::viewer {

// The parameters the panel edits: those of parameter_table() with a slider
// range, grouped by the force kind they belong to (in force-kind order), after the
// time step and before the collisions'. Per-element values (spring, area, drag,
// bend stiffness and damping) are scaled by new / old, so that a scene whose
// elements differ keeps their ratios.
struct EditableParameter {
  std::string label;  // "name [unit]"
  std::string_view group;
  double Parameters::*member;
  double min, max;  // slider range
  bool logarithmic;
};
std::span<const EditableParameter> editable_parameters();

struct Command {
  enum class Kind {
    integrator,   // integrator
    toggles,      // toggles
    parameter,    // index (into editable_parameters()), value
    show_forces,  // flag
    pause,        // flag
    step,         // count: single steps while paused
    reset,        // back to the scene as loaded, with the current settings
    load,         // preset (sized presets: n)
    speed,        // value: simulated seconds per wall second, 0: as fast as possible
    drag_begin,   // point: attach a drag spring to the particle nearest to it
    drag_move,    // point: the cursor
    drag_end,
  };
  explicit Command(Kind k) : kind(k) {}
  Kind kind;
  IntegratorKind integrator = IntegratorKind::symplectic_euler;
  Toggles toggles{};
  int index = 0;
  double value = 0.0;
  bool flag = false;
  int count = 0;
  std::string preset;
  std::optional<Index> n;
  Vec2 point = Vec2::Zero();
};

// What the worker reports with every frame.
struct Stats {
  std::uint64_t epoch = 0;          // bumped by every reset and load (the energy plot starts over)
  std::uint64_t commands_done = 0;  // commands applied so far (the UI compares with those it sent)
  std::string scene;
  Index particles = 0, springs = 0, triangles = 0, planes = 0;
  // The settings in force.
  IntegratorKind integrator = IntegratorKind::symplectic_euler;
  // Where it came from: "option" once chosen (--integrator, the i key, the panel),
  // otherwise the scene's recommendation or the default (resolve_integrator).
  IntegratorSource integrator_source = IntegratorSource::default_integrator;
  Toggles toggles{};
  Parameters params{};
  bool show_forces = false, paused = false;
  double speed = 1.0;
  double time = 0.0;  // simulated [s], continuous across integrator changes and restarts after a stop
  std::int64_t steps = 0;
  // Measured over the last ~0.5 s of wall time.
  double steps_per_second = 0.0;
  double sim_seconds_per_second = 0.0;              // simulated time per wall time
  bool behind = false;                              // could not keep up with `speed`
  double step_seconds = 0.0;                        // wall time of one step
  std::array<double, kPhaseCount> phase_seconds{};  // per step
  double frame_build_seconds = 0.0;                 // the worker's cost of one frame (forces, copies)
  double energy_seconds = 0.0;                      // of one energy sample
  // The latest energy sample: a new one has a larger energy_sample.
  std::uint64_t energy_sample = 0;
  double energy_time = 0.0, kinetic = 0.0, potential = 0.0, total = 0.0;
  std::string stopped;           // why stepping stopped (a blow-up, an error); empty while it runs
  std::string notice;            // a command that could not be done (a load with a bad size)
  std::uint64_t drag_count = 0;  // drag springs attached so far (the viewer's, not the scene's)
  Index drag_particle_id = -1;   // the particle of the current or last drag, by id
  Vec2 drag_target = Vec2::Zero();
};

struct Frame {
  std::uint64_t topology = 0;                 // version of the next four arrays
  std::vector<float> radius_locked;           // 2 per particle: radius [m], 1 if locked
  std::vector<std::uint32_t> springs;         // 2 per spring
  std::vector<std::uint32_t> triangles;       // 3 per triangle
  std::vector<std::array<double, 3>> planes;  // normal x, y and offset of each plane
  std::vector<float> x;                       // 2 per particle
  std::vector<float> strain;                  // per triangle: A / A0 - 1
  std::vector<float> forces;                  // 2 per particle while show_forces, else empty
  bool drag = false;                          // a drag spring is attached: from the particle to the target
  std::array<float, 2> drag_from{}, drag_to{};
  Stats stats;
};

struct WorkerOptions {
  SimulationOptions simulation;  // its integrator: resolve_integrator(requested_integrator, the scene)
  // --integrator, if given. Until one is chosen (here, or later with the i key or
  // the panel), a preset loaded from the panel runs with its own recommended
  // integrator, as psys view PRESET would.
  std::optional<IntegratorKind> requested_integrator;
  bool paused = false;
  bool show_forces = false;
  double speed = 1.0;
  double frames_per_second = 60.0;  // at most this many frames are built per second
  double max_memory_gib = 0.0;      // a preset loaded from the panel must fit (cli::check_run_size; 0: what is free)
};

class SimWorker {
 public:
  // `scene` is what reset returns to.
  SimWorker(Scene scene, WorkerOptions options);
  ~SimWorker();  // stops and joins
  // Starts the thread (once the window is open: simulated time starts with it).
  void start();
  SimWorker(const SimWorker&) = delete;
  SimWorker& operator=(const SimWorker&) = delete;

  // Queues a command; returns how many have been sent so far.
  std::uint64_t send(Command c);
  // The newest finished frame if one came since the last call (then `frame` is
  // swapped with it: the previous one goes back for reuse).
  bool take(std::unique_ptr<Frame>& frame);
  // Stops the thread; afterwards scene() and steps() may be read.
  void stop();
  const Scene& scene() const;
  const Stats& final_stats() const { return last_stats_; }

 private:
  void run();
  void apply(const Command& c);
  // Builds a Simulation without touching the current one (so that a failure leaves
  // the worker as it was); adopt() then makes it current.
  std::unique_ptr<Simulation> make_simulation(Scene scene, IntegratorKind integrator) const;
  void adopt(std::unique_ptr<Simulation> sim);
  void publish();
  void sample_energy();
  void fail(const std::string& why);
  // Stepping stopped (a blow-up, an error): a settings change restarts it.
  bool halted() const { return sim_->blow_up() || !stats_.stopped.empty(); }
  // A new Simulation from the current scene and state (same time, steps and drag),
  // its integrator starting cold.
  void carry_over(IntegratorKind integrator);

  WorkerOptions opt_;
  Scene initial_;
  Profiler profiler_;  // before sim_, which points to it
  std::unique_ptr<Simulation> sim_;
  std::uint64_t topology_ = 1;
  int drag_ = -1;                                 // index of the viewer's drag spring in scene.drags, -1: none
  double energy_cost_ = 0.0, forces_cost_ = 0.0;  // wall time of the last energy and force evaluation [s]
  Stats stats_;
  Stats last_stats_;

  // Commands.
  std::mutex mutex_;
  std::condition_variable wake_;
  std::vector<Command> queue_;
  std::uint64_t sent_ = 0;
  bool quit_ = false;
  int pending_steps_ = 0;

  // Triple buffer: the worker fills back_, publish() swaps it with ready_, take()
  // swaps ready_ with the caller's.
  std::unique_ptr<Frame> back_, ready_;
  bool fresh_ = false;

  std::thread thread_;
  bool finished_ = false;  // stop() has run: a second call (the destructor) leaves last_stats_ alone
};

}  // namespace psys::viewer
