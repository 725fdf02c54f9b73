// The step loop of `psys run` and `psys.run`: steps to the run's end, the energy
// measured at energy.csv's steps (step 0, every energy_every steps, the last
// step), a blow-up or a too-dense state stopping it. What a run does besides
// (rows into files, frames, checkpoints, progress, signals) goes through
// StepHooks, so that psys.run has the same loop without the files.
#pragma once

#include <atomic>
#include <csignal>
#include <cstdint>
#include <optional>

#include "psys/profile.hpp"
#include "psys/simulation.hpp"

namespace psys::cli {

// SIGINT / SIGTERM while it lives (psys run's step loop): the current step
// finishes, the loop stops, and every output is written as at a normal end. The
// handler is reset by the first signal, so a second one kills at once.
class StopOnSignals {
 public:
  StopOnSignals();
  ~StopOnSignals();
  StopOnSignals(const StopOnSignals&) = delete;
  StopOnSignals& operator=(const StopOnSignals&) = delete;
  // The signal received (0: none).
  int signal() const;

 private:
  struct sigaction old_int_ {
  }, old_term_{};
};

// The energy as a run tracks it: at its start, the last measured and where the
// energy rows stand.
struct EnergyTrack {
  EnergyBreakdown e0, last;
  std::int64_t last_step = 0;  // the step `last` was measured at
  std::int64_t last_row = 0;   // the step of the last energy row
  // An energy evaluation can meet a state packed too densely for the pair sweep
  // before the next step does: that stops the run as a blow-up would.
  std::optional<BlowUp> failure;

  // Measures the current state into `last`; false (with `failure` set) if the
  // state is too dense to measure.
  bool measure(Simulation& sim);
};

// What a run does besides stepping. Every hook but energy_row has a default that
// does nothing.
class StepHooks {
 public:
  virtual ~StepHooks() = default;
  // Asked before every step: true stops the loop (a signal).
  virtual bool stop_requested() { return false; }
  // Right after every step.
  virtual void stepped(const Simulation& sim) { (void)sim; }
  // An energy row: energy.csv's step, time, kinetic, potential, total.
  virtual void energy_row(std::int64_t step, double time, const EnergyBreakdown& e) = 0;
  // After the step's energy row (if any): the other outputs; false stops the loop.
  virtual bool after_step(Simulation& sim, EnergyTrack& energy) {
    (void)sim, (void)energy;
    return true;
  }
};

struct LoopSettings {
  std::int64_t steps = 0;         // the run's end, counted from step 0
  std::int64_t energy_every = 1;  // energy rows every K steps (0: first and last step only)
  bool energy_rows = true;        // false: none (psys run without --out)
  Profiler* profiler = nullptr;   // attached to the simulation while the loop runs (null: none)
};

// Steps until the end, a blow-up, a too-dense energy measurement, a hook's stop
// or stop_requested(). Returns the loop's wall time [s].
double run_steps(Simulation& sim, const LoopSettings& s, EnergyTrack& energy, StepHooks& hooks);

// After the loop (and anything that must see the state before the closing row,
// such as a stop checkpoint): the final energy, that of the last state (measured
// now if nothing did at that step), and its closing row if the last step has none.
void close_energy(Simulation& sim, const LoopSettings& s, EnergyTrack& energy, StepHooks& hooks);

// The blow-up that stopped a run: the simulation's, else the energy measurement's.
std::optional<BlowUp> run_blow_up(const Simulation& sim, const EnergyTrack& energy);

}  // namespace psys::cli
