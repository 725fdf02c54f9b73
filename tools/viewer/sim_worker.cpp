#include "viewer/sim_worker.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "cli/options.hpp"
#include "psys/forces.hpp"
#include "psys/presets.hpp"
#include "psys/scene_fields.hpp"
#include "psys/scene_io.hpp"

namespace psys::viewer {

namespace {

using Clock = std::chrono::steady_clock;
double seconds_between(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}
// Seconds as a clock duration, capped: a tiny speed makes waits the clock cannot hold.
Clock::duration wall(double seconds) {
  const double s = seconds > 0.0 ? std::min(seconds, 3600.0) : 0.0;  // NaN too
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}
// 0 (as fast as possible) for anything but a finite positive speed.
double clean_speed(double v) { return std::isfinite(v) && v > 0.0 ? v : 0.0; }

// Wall time of one batch of steps: the commands (the drag cursor) are read between
// batches, so this bounds how late the simulation follows the mouse.
constexpr double kBatchSeconds = 0.008;
// Behind `speed` by more than this much wall time, the backlog is dropped (slow
// motion) rather than caught up in a burst.
constexpr double kMaxLagSeconds = 0.1;
constexpr double kStatsWindowSeconds = 0.5;   // steps/s and phase timings are averaged over this
constexpr double kEnergyEverySeconds = 0.05;  // energy samples for the plot, at most this often
// The viewer's own evaluations (energy for the plot, forces for the arrows) cost
// about a force evaluation each, as much as a step for large scenes: they are
// spaced so that each takes at most this share of the worker's time.
constexpr double kViewerShare = 0.1;

// The panel's parameters in its order (EditableParameter), from parameter_table().
std::vector<EditableParameter> make_editable() {
  std::vector<std::string_view> groups = {"step"};
  for (const ForceKind k : kAllForceKinds) groups.push_back(to_string(k));
  groups.push_back("collisions");
  std::vector<EditableParameter> out;
  for (const std::string_view g : groups)
    for (const ParameterInfo& p : parameter_table())
      if (p.group == g && p.slider_max > 0.0)
        out.push_back({std::string(p.name) + " [" + std::string(p.unit) + "]", p.group, p.member, p.slider_min,
                       p.slider_max, p.range != ParameterInfo::Range::unit_interval});
  return out;
}

// Sets a parameter; per-element copies of it are scaled by new / old (set, if old was 0).
void set_parameter(Scene& s, const EditableParameter& p, double value) {
  double& current = s.params.*p.member;
  const double old = current;
  current = value;
  fields::for_each_following(p.member, s, [&](std::vector<double>& per_element) {
    for (double& e : per_element) e = old != 0.0 ? e * (value / old) : value;
  });
}

}  // namespace

std::span<const EditableParameter> editable_parameters() {
  static const std::vector<EditableParameter> editable = make_editable();
  return editable;
}

SimWorker::SimWorker(Scene scene, WorkerOptions options)
    : opt_(options), initial_(std::move(scene)), back_(std::make_unique<Frame>()), ready_(std::make_unique<Frame>()) {
  stats_.show_forces = opt_.show_forces;
  stats_.paused = opt_.paused;
  stats_.speed = clean_speed(opt_.speed);
  // The integrator is always resolve_integrator(requested, the scene as loaded):
  // one other than the scene's own counts as asked for.
  if (opt_.simulation.integrator != resolve_integrator(opt_.requested_integrator, initial_).kind)
    opt_.requested_integrator = opt_.simulation.integrator;
  adopt(make_simulation(initial_, opt_.simulation.integrator));
}

void SimWorker::start() {
  if (!thread_.joinable() && !finished_) thread_ = std::thread([this] { run(); });
}

SimWorker::~SimWorker() { stop(); }

void SimWorker::stop() {
  if (finished_) return;
  finished_ = true;
  {
    const std::lock_guard lock(mutex_);
    quit_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
  // The worker is gone (or never ran): its state is ours to read.
  last_stats_ = stats_;
  last_stats_.time = sim_->time();
  last_stats_.steps = sim_->steps_taken();
}

const Scene& SimWorker::scene() const { return sim_->scene(); }

std::uint64_t SimWorker::send(Command c) {
  std::uint64_t n;
  {
    const std::lock_guard lock(mutex_);
    queue_.push_back(std::move(c));
    n = ++sent_;
  }
  wake_.notify_all();
  return n;
}

bool SimWorker::take(std::unique_ptr<Frame>& frame) {
  const std::lock_guard lock(mutex_);
  if (!fresh_) return false;
  std::swap(frame, ready_);
  fresh_ = false;
  return true;
}

std::unique_ptr<Simulation> SimWorker::make_simulation(Scene scene, IntegratorKind integrator) const {
  SimulationOptions o = opt_.simulation;
  o.integrator = integrator;
  return std::make_unique<Simulation>(std::move(scene), o);
}

void SimWorker::adopt(std::unique_ptr<Simulation> sim) {
  sim_ = std::move(sim);
  sim_->set_profiler(&profiler_);
  profiler_.reset();
  const Scene& s = sim_->scene();
  stats_.integrator = sim_->integrator();
  stats_.integrator_source = resolve_integrator(opt_.requested_integrator, initial_).source;
  stats_.scene = s.name;
  stats_.particles = s.particles.size();
  stats_.springs = s.springs.size();
  stats_.triangles = s.triangles.size();
  stats_.planes = s.planes.size();
  stats_.toggles = s.toggles;
  stats_.params = s.params;
  stats_.stopped.clear();
  stats_.notice.clear();
  ++topology_;
}

void SimWorker::carry_over(IntegratorKind integrator) {
  SimulationState st = sim_->state();  // the clock goes on: drag paths keep their times
  // Cold, as run --resume with another integrator; after a stop the warm start may be the failed step's.
  st.integrator = IntegratorState{};
  auto next = make_simulation(sim_->scene(), integrator);  // the scene with the drag spring, if any
  next->restore(st);
  adopt(std::move(next));
}

void SimWorker::fail(const std::string& why) {
  stats_.stopped = why;
  stats_.paused = true;
}

void SimWorker::apply(const Command& c) {
  using K = Command::Kind;
  switch (c.kind) {
    case K::integrator:
      opt_.requested_integrator = c.integrator;  // chosen: presets loaded from now on keep it
      stats_.integrator_source = IntegratorSource::option;
      if (c.integrator != sim_->integrator()) carry_over(c.integrator);  // fixed at construction
      break;
    case K::toggles:
      sim_->mutable_scene().toggles = c.toggles;
      stats_.toggles = c.toggles;
      if (halted())
        carry_over(sim_->integrator());  // a stopped Simulation refuses steps: start from its last good state
      else
        sim_->topology_changed();  // the implicit step's matrix pattern depends on the forces in play
      break;
    case K::parameter: {
      const auto editable = editable_parameters();
      const auto& p = editable[std::size_t(std::clamp(c.index, 0, int(editable.size()) - 1))];
      const bool h = p.member == &Parameters::time_step;
      if (!(std::isfinite(c.value) && c.value >= 0.0) || (h && c.value <= 0.0)) break;
      const double value = h ? std::clamp(c.value, kMinTimeStep, kMaxTimeStep) : c.value;  // the CLI's range
      set_parameter(sim_->mutable_scene(), p, value);
      stats_.params = sim_->scene().params;
      if (halted()) carry_over(sim_->integrator());  // as for the toggles
      break;
    }
    case K::show_forces: stats_.show_forces = c.flag; break;
    case K::pause: stats_.paused = c.flag; break;
    case K::step: pending_steps_ += std::max(0, c.count); break;
    case K::speed: stats_.speed = clean_speed(c.value); break;
    case K::reset:
    case K::load: {
      // Everything is built first: a failure leaves the current simulation as it was.
      std::optional<Scene> made;
      std::unique_ptr<Simulation> next;
      IntegratorKind integrator = sim_->integrator();
      const char* what = c.kind == K::load ? "load: " : "reset: ";
      try {
        Scene s;
        if (c.kind == K::load) {
          made = make_preset(c.preset, PresetOptions{c.n});
          if (!made) break;
          // As psys view PRESET: the integrator chosen, else the preset's own.
          integrator = resolve_integrator(opt_.requested_integrator, *made).kind;
          // As on the command line: refused if the run would not fit in memory.
          cli::check_run_size(*made, integrator, 0, opt_.max_memory_gib, c.preset);
          s = *made;
        } else {
          // The scene as loaded, with the settings now in force.
          s = initial_;
          s.toggles = sim_->scene().toggles;
          for (const auto& p : editable_parameters()) set_parameter(s, p, sim_->scene().params.*p.member);
        }
        next = make_simulation(std::move(s), integrator);
      } catch (const std::exception& e) {  // a size out of range, too little memory
        stats_.notice = what + std::string(e.what());
        break;
      }
      if (made) initial_ = std::move(*made);
      drag_ = -1;
      pending_steps_ = 0;
      ++stats_.epoch;
      adopt(std::move(next));
      break;
    }
    case K::drag_begin: {
      if (drag_ >= 0) apply(Command{K::drag_end});
      const Particles& P = sim_->scene().particles;
      Index best = -1;
      double best_d2 = std::numeric_limits<double>::infinity();
      for (Index i = 0; i < P.size(); ++i) {
        if (P.locked[i]) continue;  // it could not follow
        const double d2 = (P.x[i] - c.point).squaredNorm();
        if (d2 < best_d2) best_d2 = d2, best = i;
      }
      if (best < 0) break;
      Scene& scene = sim_->mutable_scene();
      const std::size_t k = fields::add_element(scene, fields::array<DragSprings>(), best);  // at the scene's defaults
      scene.drags.path[k] = {Keyframe{sim_->time(), c.point}};  // one keyframe: held, the target at rest
      drag_ = int(k);
      sim_->topology_changed();
      ++stats_.drag_count;
      stats_.drag_particle_id = P.id[best];
      stats_.drag_target = c.point;
      break;
    }
    case K::drag_move:
      if (drag_ >= 0) {
        sim_->mutable_scene().drags.path[std::size_t(drag_)] = {Keyframe{sim_->time(), c.point}};
        stats_.drag_target = c.point;
      }
      break;
    case K::drag_end:
      if (drag_ >= 0) {
        fields::erase_element(sim_->mutable_scene(), fields::array<DragSprings>(), std::size_t(drag_));
        drag_ = -1;
        sim_->topology_changed();
      }
      break;
  }
}

void SimWorker::sample_energy() {
  const auto t0 = Clock::now();
  sim_->set_profiler(nullptr);  // the viewer's own evaluations are not part of a step
  try {
    const EnergyBreakdown e = sim_->energy();
    ++stats_.energy_sample;
    stats_.energy_time = sim_->time();
    stats_.kinetic = e.kinetic;
    stats_.potential = e.potential_total();
    stats_.total = e.total();
  } catch (const TooManyPairs& e) {
    fail(e.what());
  }
  sim_->set_profiler(&profiler_);
  energy_cost_ = seconds_between(t0, Clock::now());
}

void SimWorker::publish() {
  const auto t0 = Clock::now();
  Frame& f = *back_;
  const Scene& sc = sim_->scene();
  const Particles& P = sc.particles;
  const std::size_t n = P.x.size();
  if (f.topology != topology_) {
    f.radius_locked.resize(2 * n);
    for (std::size_t i = 0; i < n; ++i) {
      f.radius_locked[2 * i] = float(P.radius[i]);
      f.radius_locked[2 * i + 1] = P.locked[i] ? 1.0f : 0.0f;
    }
    f.springs.resize(2 * sc.springs.ij.size());
    for (std::size_t s = 0; s < sc.springs.ij.size(); ++s)
      for (int k = 0; k < 2; ++k) f.springs[2 * s + std::size_t(k)] = std::uint32_t(sc.springs.ij[s][std::size_t(k)]);
    f.triangles.resize(3 * sc.triangles.ijk.size());
    for (std::size_t t = 0; t < sc.triangles.ijk.size(); ++t)
      for (int k = 0; k < 3; ++k)
        f.triangles[3 * t + std::size_t(k)] = std::uint32_t(sc.triangles.ijk[t][std::size_t(k)]);
    f.planes.clear();
    for (Index k = 0; k < sc.planes.size(); ++k)
      f.planes.push_back({sc.planes.normal[k].x(), sc.planes.normal[k].y(), sc.planes.offset[k]});
    f.topology = topology_;
  }
  f.x.resize(2 * n);
  for (std::size_t i = 0; i < n; ++i) {
    f.x[2 * i] = float(P.x[i].x());
    f.x[2 * i + 1] = float(P.x[i].y());
  }
  const Triangles& T = sc.triangles;
  f.strain.resize(T.ijk.size());
  for (std::size_t t = 0; t < T.ijk.size(); ++t) {
    const auto& c = T.ijk[t];
    const double A0 = T.rest_area[t];
    const double s = A0 != 0.0 ? signed_area(P.x[c[0]], P.x[c[1]], P.x[c[2]]) / A0 - 1.0 : 0.0;
    f.strain[t] = std::isfinite(s) ? float(s) : 0.0f;
  }
  f.forces.clear();
  if (stats_.show_forces) {
    const auto tf = Clock::now();
    sim_->set_profiler(nullptr);
    try {
      const std::vector<Vec2> F = sim_->current_forces();
      f.forces.resize(2 * n);
      for (std::size_t i = 0; i < n; ++i) {
        f.forces[2 * i] = float(F[i].x());
        f.forces[2 * i + 1] = float(F[i].y());
      }
    } catch (const TooManyPairs& e) {
      fail(e.what());
    }
    sim_->set_profiler(&profiler_);
    forces_cost_ = seconds_between(tf, Clock::now());
  } else {
    forces_cost_ = 0.0;
  }
  f.drag = drag_ >= 0;
  if (f.drag) {
    const auto d = std::size_t(drag_);
    const Vec2 from = P.x[sc.drags.particle[d]];
    const Vec2 to = drag_target(sc.drags.path[d], sim_->time()).y;
    f.drag_from = {float(from.x()), float(from.y())};
    f.drag_to = {float(to.x()), float(to.y())};
  }
  stats_.time = sim_->time();
  stats_.steps = sim_->steps_taken();
  stats_.frame_build_seconds = seconds_between(t0, Clock::now());
  stats_.energy_seconds = energy_cost_;
  f.stats = stats_;
  {
    const std::lock_guard lock(mutex_);
    std::swap(back_, ready_);
    fresh_ = true;
  }
}

void SimWorker::run() {
  auto now = Clock::now();
  Clock::time_point last_publish = now - std::chrono::hours(1), last_energy = last_publish;
  Clock::time_point window_start = now;
  std::int64_t window_steps = 0;
  double window_sim = 0.0;
  bool window_behind = false;
  // Pacing: simulated time should be anchor_sim + speed (wall - anchor_wall).
  Clock::time_point anchor_wall = now;
  double anchor_sim = 0.0;
  auto sim_time = [&] { return sim_->time(); };
  auto reanchor = [&] {
    anchor_wall = Clock::now();
    anchor_sim = sim_time();
  };
  bool dirty = true;  // something to show since the last frame
  std::int64_t reorders = sim_->reorders();
  std::vector<Command> local;
  const double frame_seconds = 1.0 / std::max(1.0, opt_.frames_per_second);

  for (;;) {
    local.clear();
    bool quitting = false;
    {
      const std::lock_guard lock(mutex_);
      std::swap(local, queue_);
      quitting = quit_;
    }
    // Applied even when quitting: what was sent last (a pause, a drag's end) is in the final settings.
    for (const Command& c : local) {
      const bool was_paused = stats_.paused;
      const std::uint64_t epoch = stats_.epoch;
      const double speed = stats_.speed;
      try {
        apply(c);
      } catch (const std::exception& e) {
        fail(std::string("error: ") + e.what());
      }
      ++stats_.commands_done;  // also a failed one: the panel waits for the count
      if (was_paused != stats_.paused || epoch != stats_.epoch || speed != stats_.speed) reanchor();
      dirty = true;
    }
    if (quitting) break;
    try {
      const bool running = !stats_.paused && stats_.stopped.empty();
      std::int64_t stepped = 0;
      if ((running || pending_steps_ > 0) && stats_.stopped.empty()) {
        const auto batch_start = Clock::now();
        const double h = sim_->scene().params.time_step;
        for (;;) {
          if (running && stats_.speed > 0.0) {
            const double target = anchor_sim + stats_.speed * seconds_between(anchor_wall, Clock::now());
            if (sim_time() + 0.5 * h > target) break;  // ahead of the clock
            if (target - sim_time() > stats_.speed * kMaxLagSeconds) {
              window_behind = true;
              anchor_wall = Clock::now();  // drop the backlog
              anchor_sim = sim_time() - stats_.speed * kMaxLagSeconds;
            }
          }
          if (!sim_->step()) {
            const BlowUp& b = *sim_->blow_up();
            fail("blow-up at step " + std::to_string(b.step) + ": " +
                 (b.particle_id >= 0 ? "particle " + std::to_string(b.particle_id) + ": " : "") + b.reason +
                 " (the last good state is shown; reset, or change the integrator, a parameter or a force toggle)");
            break;
          }
          ++stepped;
          if (!running && --pending_steps_ <= 0) break;
          if (seconds_between(batch_start, Clock::now()) > kBatchSeconds) break;
        }
        window_steps += stepped;
        dirty = dirty || stepped > 0;
      }
      if (sim_->reorders() != reorders) {  // the particle arrays were sorted: indices changed
        reorders = sim_->reorders();
        ++topology_;
      }

      now = Clock::now();
      const double window = seconds_between(window_start, now);
      if (window >= kStatsWindowSeconds) {
        stats_.steps_per_second = double(window_steps) / window;
        stats_.sim_seconds_per_second = (sim_time() - window_sim) / window;
        stats_.behind = window_behind;
        if (profiler_.steps() > 0) {
          for (int p = 0; p < kPhaseCount; ++p)
            stats_.phase_seconds[std::size_t(p)] = profiler_.seconds(Phase(p)) / double(profiler_.steps());
          stats_.step_seconds = profiler_.step_seconds() / double(profiler_.steps());
        }
        profiler_.reset();
        window_start = now;
        window_steps = 0;
        window_sim = sim_time();
        window_behind = false;
        dirty = true;
      }
      const double spacing = std::max(frame_seconds, forces_cost_ / kViewerShare);
      if (dirty && seconds_between(last_publish, now) >= spacing) {
        if (seconds_between(last_energy, now) >= std::max(kEnergyEverySeconds, energy_cost_ / kViewerShare) ||
            !running) {
          sample_energy();
          last_energy = now;
        }
        publish();
        last_publish = now;
        dirty = false;
      }
    } catch (const std::exception& e) {
      fail(std::string("error: ") + e.what());
      dirty = true;
    }

    // Nothing to do right now: sleep until a command comes, the next step is due or a frame is.
    const bool running = !stats_.paused && stats_.stopped.empty();
    const double h = sim_->scene().params.time_step;
    const bool due_now =
        running && (stats_.speed == 0.0 ||
                    sim_time() + 0.5 * h <= anchor_sim + stats_.speed * seconds_between(anchor_wall, Clock::now()));
    const bool busy = due_now || (pending_steps_ > 0 && stats_.stopped.empty());
    if (!busy) {
      const auto wake = Clock::now();
      auto until = wake + std::chrono::milliseconds(100);  // nothing due: a look now and then (the stats window)
      if (dirty)                                           // the next frame, as spaced above
        until = std::min(until, last_publish + wall(std::max(frame_seconds, forces_cost_ / kViewerShare)));
      if (running) {
        const double due = (sim_time() + 0.5 * h - anchor_sim) / stats_.speed;  // wall seconds after anchor_wall
        until = std::min(until, anchor_wall + wall(due));
      }
      // Never in the past (no spinning); running, a few steps a wake-up rather than
      // one: a small scene at 1000 steps/s would otherwise wake the thread 1000 times a second.
      until = std::max(until, wake + std::chrono::milliseconds(running ? 2 : 1));
      std::unique_lock lock(mutex_);
      wake_.wait_until(lock, until, [&] { return quit_ || !queue_.empty(); });
    }
  }
}

}  // namespace psys::viewer
