#include "psys/integrator.hpp"

#include <stdexcept>

#include "integrators/methods.hpp"

namespace psys {

std::string_view to_string(IntegratorKind k) {
  switch (k) {
    case IntegratorKind::explicit_euler: return "euler";
    case IntegratorKind::symplectic_euler: return "symplectic-euler";
    case IntegratorKind::midpoint: return "midpoint";
    case IntegratorKind::verlet: return "verlet";
    case IntegratorKind::implicit_euler: return "implicit-euler";
  }
  return "?";
}

std::string_view to_string(ImplicitSettings::WarmStart w) {
  switch (w) {
    case ImplicitSettings::WarmStart::none: return "none";
    case ImplicitSettings::WarmStart::previous: return "previous";
    case ImplicitSettings::WarmStart::extrapolated: return "extrapolated";
  }
  return "?";
}

void Integrator::restore_carried_state(const IntegratorState& s) {
  if (!s.per_particle.empty() || !s.scalars.empty())
    throw std::invalid_argument(std::string(to_string(kind())) + " carries no state from step to step");
}

std::optional<IntegratorKind> parse_integrator(std::string_view name) {
  for (IntegratorKind k : kAllIntegrators)
    if (to_string(k) == name) return k;
  return std::nullopt;
}

int order_of_accuracy(IntegratorKind k) {
  switch (k) {
    case IntegratorKind::explicit_euler:
    case IntegratorKind::symplectic_euler:
    case IntegratorKind::implicit_euler: return 1;
    case IntegratorKind::midpoint:
    case IntegratorKind::verlet: return 2;
  }
  return 0;
}

std::unique_ptr<Integrator> make_integrator(IntegratorKind kind, const ImplicitSettings& implicit) {
  switch (kind) {
    case IntegratorKind::explicit_euler: return std::make_unique<detail::ExplicitEuler>();
    case IntegratorKind::symplectic_euler: return std::make_unique<detail::SymplecticEuler>();
    case IntegratorKind::midpoint: return std::make_unique<detail::Midpoint>();
    case IntegratorKind::verlet: return std::make_unique<detail::Verlet>();
    case IntegratorKind::implicit_euler: return std::make_unique<detail::ImplicitEuler>(implicit);
  }
  return nullptr;
}

}  // namespace psys
