#include "forces/table.hpp"

#include <array>

#include "forces/area.hpp"
#include "forces/bend.hpp"
#include "forces/center.hpp"
#include "forces/damping.hpp"
#include "forces/drag.hpp"
#include "forces/gravity.hpp"
#include "forces/plane.hpp"
#include "forces/repulsion.hpp"
#include "forces/spring.hpp"

namespace psys::detail {

namespace {
// In ForceKind order (test ForceKinds.TheTableIsInKindOrder).
const std::array<const ForceKindOps*, kForceKindCount> kTable = {
    &gravity::kind, &center::kind, &damping::kind, &plane::kind,     &spring::kind,
    &drag::kind,    &area::kind,   &bend::kind,    &repulsion::kind,
};

}  // namespace

std::span<const ForceKindOps* const> force_kinds() { return kTable; }

}  // namespace psys::detail
