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

// A table's rows filtered by `keep`, in table order.
struct Filtered {
  std::array<const ForceKindOps*, kForceKindCount> rows{};
  std::size_t size = 0;
  template <class Keep>
  explicit Filtered(Keep keep) {
    for (const ForceKindOps* k : kTable)
      if (keep(*k)) rows[size++] = k;
  }
  std::span<const ForceKindOps* const> span() const { return {rows.data(), size}; }
};

// Namespace-scope, not function-local statics (whose guard every call would test):
// dynamically initialised, after the rows, which are constant-initialised. Nothing
// calls these during static initialisation.
const std::array<Filtered, 3> kByShape = {
    Filtered([](const ForceKindOps& k) { return k.shape == Shape::per_particle; }),
    Filtered([](const ForceKindOps& k) { return k.shape == Shape::element; }),
    Filtered([](const ForceKindOps& k) { return k.shape == Shape::pairs; })};
const std::array<Filtered, 2> kElementBySerial = {
    Filtered([](const ForceKindOps& k) { return k.shape == Shape::element && !k.element.serial; }),
    Filtered([](const ForceKindOps& k) { return k.shape == Shape::element && k.element.serial; })};
const std::array<ForceMask, 3> kPartMasks = [] {
  std::array<ForceMask, 3> m{};
  for (int p = 0; p < 3; ++p) {
    m[std::size_t(p)] = ForceMask::all();
    for (const ForceKindOps* k : kTable)
      if (!k->in_part(ForcePart(p))) m[std::size_t(p)] = m[std::size_t(p)].without(k->kind);
  }
  return m;
}();

}  // namespace

std::span<const ForceKindOps* const> kinds_of(Shape shape) { return kByShape[std::size_t(shape)].span(); }
std::span<const ForceKindOps* const> element_kinds(bool serial) { return kElementBySerial[serial ? 1 : 0].span(); }
ForceMask kinds_in(ForcePart part) { return kPartMasks[std::size_t(part)]; }
std::span<const ForceKindOps* const> force_kinds() { return kTable; }

}  // namespace detail
}  // namespace psys
