#include "forces/table.hpp"

#include <array>

namespace psys {

// Each kind's file defines its row as `const detail::ForceKindOps NAME::kind`.
#define PSYS_DECLARE_KIND_ROW(name)       \
  namespace name {                        \
  extern const detail::ForceKindOps kind; \
  }
PSYS_FORCE_KINDS(PSYS_DECLARE_KIND_ROW)
#undef PSYS_DECLARE_KIND_ROW

namespace detail {
namespace {

// In ForceKind order (test ForceKinds.TheTableIsInKindOrder).
#define PSYS_KIND_ROW(name) &::psys::name::kind,
const std::array<const ForceKindOps*, kForceKindCount> kTable = {PSYS_FORCE_KINDS(PSYS_KIND_ROW)};
#undef PSYS_KIND_ROW

}  // namespace

std::span<const ForceKindOps* const> force_kinds() { return kTable; }

}  // namespace detail
}  // namespace psys
