// Time integrators: thin layers over ForceSystem. Each advances the scene's
// positions and velocities from t to t + h; locked particles never move.
#pragma once

#include <memory>
#include <optional>
#include <string_view>
#include <vector>

#include "psys/forces.hpp"
#include "psys/scene.hpp"

namespace psys {

enum class IntegratorKind { explicit_euler, symplectic_euler, midpoint, verlet };
inline constexpr IntegratorKind kAllIntegrators[] = {IntegratorKind::explicit_euler, IntegratorKind::symplectic_euler,
                                                     IntegratorKind::midpoint, IntegratorKind::verlet};

// Command-line names: euler, symplectic-euler, midpoint, verlet.
std::string_view to_string(IntegratorKind k);
std::optional<IntegratorKind> parse_integrator(std::string_view name);
// Global order of accuracy in h.
int order_of_accuracy(IntegratorKind k);

// What one step reads and writes, rebuilt by the caller every step.
struct StepContext {
  Scene& scene;         // x and v are advanced in place
  ForceSystem& forces;  // evaluates the scene's active forces
  double t;             // time at the start of the step
  double h;             // step size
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
};

std::unique_ptr<Integrator> make_integrator(IntegratorKind kind);

}  // namespace psys
