// Triangle area preservation (stiffness k_A, signed rest area A0):
//   A = 1/2 (x1 - x0) x (x2 - x0),  U = 1/2 k_A (A - A0)^2,
//   f_a = -k_A (A - A0) g_a with g_a = dA/dx_a:
//     g_0 = 1/2 (y1 - y2, x2 - x1), g_1 = 1/2 (y2 - y0, x0 - x2), g_2 = 1/2 (y0 - y1, x1 - x0)
//   K_ab = -k_A [g_a g_b^T + (A - A0) H_ab], H = d^2A/dx_a dx_b constant:
//     H_aa = 0, H_01 = H_12 = H_20 = 1/2 [[0, 1], [-1, 0]], H_ba = H_ab^T.
// A0 stays signed, so an inverted triangle is pushed back out.
#pragma once
#include <array>

#include "forces/table.hpp"

namespace psys::area {

struct Gradient {
  double A;               // signed area
  std::array<Vec2, 3> g;  // dA/dx_a
};

inline Gradient gradient(const Vec2& x0, const Vec2& x1, const Vec2& x2) {
  Gradient r;
  r.A = signed_area(x0, x1, x2);
  r.g[0] = 0.5 * Vec2(x1.y() - x2.y(), x2.x() - x1.x());
  r.g[1] = 0.5 * Vec2(x2.y() - x0.y(), x0.x() - x2.x());
  r.g[2] = 0.5 * Vec2(x0.y() - x1.y(), x1.x() - x0.x());
  return r;
}

inline std::array<Vec2, 3> forces(const Vec2& x0, const Vec2& x1, const Vec2& x2, double kA, double A0) {
  const Gradient G = gradient(x0, x1, x2);
  const double c = -kA * (G.A - A0);
  return {c * G.g[0], c * G.g[1], c * G.g[2]};
}

// K_ab at index 3a + b. Mode solver drops the (A - A0) H term (forces.hpp).
inline std::array<Mat2, 9> blocks(const Vec2& x0, const Vec2& x1, const Vec2& x2, double kA, double A0,
                                  JacobianMode mode = JacobianMode::exact) {
  const Gradient G = gradient(x0, x1, x2);
  const double e = mode == JacobianMode::solver ? 0.0 : G.A - A0;
  Mat2 H01;  // H_01 = H_12 = H_20
  H01 << 0.0, 0.5, -0.5, 0.0;
  std::array<Mat2, 9> K;
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      Mat2 H = Mat2::Zero();
      if (b == (a + 1) % 3)
        H = H01;
      else if (a == (b + 1) % 3)
        H = H01.transpose();
      K[3 * a + b] = -kA * (G.g[a] * G.g[b].transpose() + e * H);
    }
  return K;
}

inline double energy(const Vec2& x0, const Vec2& x1, const Vec2& x2, double kA, double A0) {
  const double e = signed_area(x0, x1, x2) - A0;
  return 0.5 * kA * e * e;
}

// Range functions over triangles [begin, end); slot[3t + a] = force on corner a.
void element_forces(const Scene& scene, const ForceState& s, Index begin, Index end, Vec2* slot);
void element_blocks(const Scene& scene, const ForceState& s, Index begin, Index end, JacobianMode mode, Mat2* K,
                    Mat2* D);  // only K, 9 per triangle
double range_energy(const Scene& scene, const ForceState& s, Index begin, Index end);
extern const detail::ForceKindOps kind;

}  // namespace psys::area
