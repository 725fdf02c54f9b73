// The step loop shared by psys run and psys.run (run_loop.hpp).
#include "cli/run_loop.hpp"

#include <chrono>

namespace psys::cli {

namespace {

std::atomic<int> g_stop_signal{0};
extern "C" void on_stop_signal(int sig) { g_stop_signal.store(sig); }

}  // namespace

StopOnSignals::StopOnSignals() {
  g_stop_signal.store(0);
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESETHAND;
  sigaction(SIGINT, &sa, &old_int_);
  sigaction(SIGTERM, &sa, &old_term_);
}

StopOnSignals::~StopOnSignals() {
  sigaction(SIGINT, &old_int_, nullptr);
  sigaction(SIGTERM, &old_term_, nullptr);
}

int StopOnSignals::signal() const { return g_stop_signal.load(); }

bool EnergyTrack::measure(Simulation& sim) {
  try {
    last = sim.energy();
    last_step = sim.steps_taken();
    return true;
  } catch (const TooManyPairs& e) {
    failure = BlowUp{sim.steps_taken(), sim.time(), -1, -1, e.what(), std::nullopt, 0.0};
    return false;
  }
}

double run_steps(Simulation& sim, const LoopSettings& s, EnergyTrack& energy, StepHooks& hooks) {
  // Profiling covers the step loop, with its energy rows and output writes.
  sim.set_profiler(s.profiler);
  const auto start = std::chrono::steady_clock::now();
  while (sim.steps_taken() < s.steps && !hooks.stop_requested()) {
    if (!sim.step()) break;
    const std::int64_t k = sim.steps_taken();
    hooks.stepped(sim);
    if (s.energy_rows && ((s.energy_every > 0 && k % s.energy_every == 0) || k == s.steps)) {
      if (!energy.measure(sim)) break;
      const PhaseScope timed(s.profiler, Phase::output);
      hooks.energy_row(k, sim.time(), energy.last);
      energy.last_row = k;
    }
    if (!hooks.after_step(sim, energy)) break;
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  sim.set_profiler(nullptr);
  return wall;
}

void close_energy(Simulation& sim, const LoopSettings& s, EnergyTrack& energy, StepHooks& hooks) {
  // The final energy (printed, summary.json, the closing row) is that of the last
  // state, with or without energy rows: without them nothing measured it during
  // the loop.
  const bool final_energy = !energy.failure && (energy.last_step == sim.steps_taken() || energy.measure(sim));
  if (energy.last_row != sim.steps_taken() && final_energy && s.energy_rows)
    hooks.energy_row(sim.steps_taken(), sim.time(), energy.last);
}

std::optional<BlowUp> run_blow_up(const Simulation& sim, const EnergyTrack& energy) {
  return sim.blow_up() ? sim.blow_up() : energy.failure;
}

}  // namespace psys::cli
