// Random draws, exact comparisons and the sanitizer builds' sizes that several
// test files share.
#pragma once

#include <cmath>
#include <cstring>
#include <numbers>
#include <random>
#include <vector>

#include "psys/forces.hpp"
#include "psys/math.hpp"

namespace psys::test {

// The relative tolerance of the finite-difference checks of Jacobian blocks
// (test_kernels_fd.cpp, test_forces_fd.cpp).
inline constexpr double kTol = 1e-5;

// A size or step count for the build the test runs in: `sanitized` under the
// sanitizers (PSYS_SANITIZED, tests/CMakeLists.txt), which run 10-50x slower,
// `full` elsewhere. A test that takes the smaller one still runs the same paths
// (parallel splits, AMG levels, list rebuilds and reorders) as at its full size.
#ifdef PSYS_SANITIZED
inline constexpr bool kSanitized = true;
#else
inline constexpr bool kSanitized = false;
#endif
template <class T>
constexpr T under_sanitizers(T sanitized, T full) {
  return kSanitized ? sanitized : full;
}

// Only the radius-limited repulsion.
inline constexpr ForceMask kRepulsion = ForceMask::only(ForceKind::repulsion);

// Uniform in [a, b); log-uniform in [a, b); a unit vector of uniform direction;
// uniform in the box [-a, a]^2.
inline double uni(std::mt19937& g, double a, double b) { return std::uniform_real_distribution<double>(a, b)(g); }
inline double log_uni(std::mt19937& g, double a, double b) { return std::exp(uni(g, std::log(a), std::log(b))); }
inline Vec2 unit_vec(std::mt19937& g) {
  const double t = uni(g, 0.0, 2.0 * std::numbers::pi);
  return {std::cos(t), std::sin(t)};
}
inline Vec2 box_vec(std::mt19937& g, double a) { return {uni(g, -a, a), uni(g, -a, a)}; }

// The same vectors, bit for bit.
inline bool same_bits(const std::vector<Vec2>& a, const std::vector<Vec2>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(Vec2)) == 0;
}

}  // namespace psys::test
