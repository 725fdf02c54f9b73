// Runs the octagon for 100 steps through the installed (or add_subdirectory) psys.
#include <psys/presets.hpp>
#include <psys/simulation.hpp>

#include <cstdio>

int main() {
  psys::Simulation sim(*psys::make_preset("octagon"), {psys::IntegratorKind::verlet});
  for (int i = 0; i < 100; ++i)
    if (!sim.step()) return 1;
  std::printf("consumer ok: E = %g\n", sim.energy().total());
  return 0;
}
