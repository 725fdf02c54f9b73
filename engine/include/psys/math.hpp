// Basic types shared by every part of psys.
#pragma once

#include <Eigen/Core>
#include <cstdint>

namespace psys {

using Vec2 = Eigen::Vector2d;  // a position, velocity or force of one particle
using Mat2 = Eigen::Matrix2d;  // one 2x2 block of a Jacobian
using Index = std::int32_t;    // particle and element indices (2^31 particles is far beyond 24 GiB)

}  // namespace psys
