// Cost of one integrator step on the course presets, and of one force evaluation.
// items_per_second counts particle-steps. Run: build/release/bench/psys_bench
#include <benchmark/benchmark.h>

#include "psys/presets.hpp"
#include "psys/simulation.hpp"

namespace {

using namespace psys;

const char* kPresetNames[] = {"octagon", "chain", "circle"};

// Args: integrator index (kAllIntegrators), preset index (kPresetNames).
void BM_Step(benchmark::State& state) {
  const IntegratorKind kind = kAllIntegrators[state.range(0)];
  const char* preset = kPresetNames[state.range(1)];
  SimulationOptions opts{kind};
  opts.threads = 1;
  opts.keep_last_good = false;
  const Scene initial = *make_preset(preset);
  auto sim = std::make_unique<Simulation>(initial, opts);
  std::int64_t restarts = 0;
  for (auto _ : state) {
    if (!sim->step()) {  // explicit Euler blows up on springs at h = 0.001: start over
      state.PauseTiming();
      sim = std::make_unique<Simulation>(initial, opts);
      ++restarts;
      state.ResumeTiming();
    }
  }
  state.SetLabel(std::string(preset) + "/" + std::string(to_string(kind)));
  state.SetItemsProcessed(state.iterations() * initial.particles.size());
  state.counters["restarts"] = double(restarts);
}
BENCHMARK(BM_Step)->ArgsProduct({{0, 1, 2, 3}, {0, 1, 2}});

// One evaluation of every active force on a preset (circle: repulsion all-pairs on).
void BM_Forces(benchmark::State& state) {
  Scene scene = *make_preset(kPresetNames[state.range(0)]);
  scene.toggles.repulsion = state.range(1) != 0;
  ForceSystem fs(scene);
  std::vector<Vec2> f(scene.particles.x.size());
  for (auto _ : state) {
    fs.forces(ForceState{0.0, scene.particles.x, scene.particles.v}, f);
    benchmark::DoNotOptimize(f.data());
  }
  state.SetLabel(std::string(kPresetNames[state.range(0)]) + (state.range(1) ? "+repulsion" : ""));
  state.SetItemsProcessed(state.iterations() * scene.particles.size());
}
BENCHMARK(BM_Forces)->ArgsProduct({{0, 1, 2}, {0, 1}});

}  // namespace
