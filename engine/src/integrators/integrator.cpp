#include "psys/integrator.hpp"

#include <cstddef>
#include <iterator>
#include <stdexcept>
#include <string>

namespace psys {

namespace detail {
// Each integrator's file defines its factory, make_<kind>.
#define PSYS_INTEGRATOR_FACTORY(kind) std::unique_ptr<Integrator> make_##kind(const ImplicitSettings& implicit);
PSYS_INTEGRATORS(PSYS_INTEGRATOR_FACTORY)
#undef PSYS_INTEGRATOR_FACTORY
}  // namespace detail

namespace {

// The integrators: one row each, in IntegratorKind order. The help texts are
// docs/cli.md's table of integrators (test CliDocs.HelpIntegratorsIsTheDocsTable).
constexpr IntegratorInfo kIntegrators[] = {
    {.kind = IntegratorKind::explicit_euler,
     .name = "euler",
     .title = "explicit Euler",
     .order = 1,
     .implicit = false,
     .symplectic = false,
     .force_evaluations = 1,
     .help = "x' = x + h v, v' = v + h a; gains energy on every oscillation, the least stable",
     .make = detail::make_explicit_euler},
    {.kind = IntegratorKind::symplectic_euler,
     .name = "symplectic-euler",
     .title = "symplectic Euler",
     .order = 1,
     .implicit = false,
     .symplectic = true,
     .force_evaluations = 1,
     .help = "v' = v + h a, x' = x + h v'; a bounded energy error (the course framework's Euler)",
     .make = detail::make_symplectic_euler},
    {.kind = IntegratorKind::midpoint,
     .name = "midpoint",
     .title = "midpoint",
     .order = 2,
     .implicit = false,
     .symplectic = false,
     .force_evaluations = 2,
     .help = "second-order Runge-Kutta: a half step, then the whole step with the midpoint's rates",
     .make = detail::make_midpoint},
    {.kind = IntegratorKind::verlet,
     .name = "verlet",
     .title = "velocity Verlet",
     .order = 2,
     .implicit = false,
     .symplectic = true,
     .force_evaluations = 1,
     .help = "the end's acceleration at the new positions; the most stable of the explicit ones",
     .make = detail::make_verlet},
    {.kind = IntegratorKind::rk4,
     .name = "rk4",
     .title = "Runge-Kutta 4",
     .order = 4,
     .implicit = false,
     .symplectic = false,
     .force_evaluations = 4,
     .help = "classic fourth-order Runge-Kutta: four evaluations a step, the most accurate per step",
     .make = detail::make_rk4},
    {.kind = IntegratorKind::forest_ruth,
     .name = "forest-ruth",
     .title = "Forest-Ruth",
     .order = 4,
     .implicit = false,
     .symplectic = true,
     .force_evaluations = 3,
     .help = "fourth-order symplectic: three Verlet substeps, w h, (1 - 2w) h and w h with w = 1/(2 - 2^(1/3))",
     .make = detail::make_forest_ruth},
    {.kind = IntegratorKind::implicit_euler,
     .name = "implicit-euler",
     .title = "implicit Euler",
     .order = 1,
     .implicit = true,
     .symplectic = false,
     .force_evaluations = 1,
     .help = "backward Euler: linear solves (CG) and Newton iterations (--newton) every step; stable at large steps",
     .make = detail::make_implicit_euler},
};

// The table's own checks: a row per kind in its order, every name distinct.
constexpr bool rows_in_kind_order() {
  if (std::size(kIntegrators) != std::size(kAllIntegrators)) return false;
  for (std::size_t i = 0; i < std::size(kIntegrators); ++i) {
    if (kIntegrators[i].kind != kAllIntegrators[i] || kIntegrators[i].name.empty()) return false;
    for (std::size_t j = 0; j < i; ++j)
      if (kIntegrators[j].name == kIntegrators[i].name) return false;
  }
  return true;
}
static_assert(rows_in_kind_order(), "kIntegrators: one row per IntegratorKind, in its order, with distinct names");

const IntegratorInfo* row_of(IntegratorKind k) {
  const auto i = std::size_t(k);
  return i < std::size(kIntegrators) ? &kIntegrators[i] : nullptr;
}

}  // namespace

std::span<const IntegratorInfo> integrators() { return kIntegrators; }

const IntegratorInfo& integrator_info(IntegratorKind kind) {
  if (const IntegratorInfo* row = row_of(kind)) return *row;
  throw std::invalid_argument("no integrator " + std::to_string(int(kind)));
}

std::string_view to_string(IntegratorKind k) {
  const IntegratorInfo* row = row_of(k);
  return row ? row->name : "?";
}

std::optional<IntegratorKind> parse_integrator(std::string_view name) {
  for (const IntegratorInfo& row : kIntegrators)
    if (row.name == name) return row.kind;
  return std::nullopt;
}

int order_of_accuracy(IntegratorKind k) {
  const IntegratorInfo* row = row_of(k);
  return row ? row->order : 0;
}

std::unique_ptr<Integrator> make_integrator(IntegratorKind kind, const ImplicitSettings& implicit) {
  const IntegratorInfo* row = row_of(kind);
  return row ? row->make(implicit) : nullptr;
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

}  // namespace psys
