// Forest-Ruth: the fourth-order composition (Yoshida's triple jump) of a
// symmetric second-order kick-drift-kick step S,
//   step(h) = S(w1 h) S(w0 h) S(w1 h),  w1 = 1 / (2 - 2^(1/3)),  w0 = 1 - 2 w1 (< 0),
// with S(tau) from (t, x, v):
//   v_half = v + tau/2 a(t, x, v)
//   x'     = x + tau v_half
//   v'     = v_half + tau/2 a(t + tau, x', v')
// The composition cancels the h^3 error term of a symmetric S only. With
// velocity-dependent forces (every kind of damping) S is symmetric only if its
// last kick reads the end velocity v' itself (it is then its own adjoint), so v'
// is found by fixed-point iteration on the velocity forces, which damping makes a
// contraction for tau |dv a| < 2:
//   v^0 = v_half + tau/2 a(t, x, v),  v^(k+1) = v_half + tau/2 a(t + tau, x', v^k)
// Each iteration gains a power of tau; after kFixedPointIterations the error is
// O(tau^5), below the method's local error. Without velocity forces the first
// iterate is exact and S is velocity Verlet.
//
// A step evaluates the position forces (ForcePart::position) three times, at the
// end of each substep, and the velocity forces (damping; springs, drags and bends
// whole) 3 (kFixedPointIterations + 1) times: each substep's end acceleration is
// the next one's start, and the last one the next step's, kept while (t, x, v)
// are still its own bit for bit (as velocity Verlet keeps its position part).
// Symplectic for conservative forces; order 4 with damping too.
#include <cmath>

#include "integrators/common.hpp"

namespace psys::detail {

class ForestRuth final : public Integrator {
 public:
  static constexpr int kFixedPointIterations = 3;
  IntegratorKind kind() const override { return IntegratorKind::forest_ruth; }
  void step(const StepContext& c) override;
  void reset() override { cached_ = false; }
  void scene_edited() override { cached_ = false; }
  void permute(std::span<const Index>) override { cached_ = false; }

 private:
  // The acceleration's two parts at the current (t, x, v); the half-kicked
  // velocity; the fixed point's iterate.
  std::vector<Vec2> f_position_, f_velocity_, v_half_, v_iterate_;
  // f_position_ and f_velocity_ hold the acceleration at (cached_t_, cached_x_,
  // p.v) when cached_.
  bool cached_ = false;
  double cached_t_ = 0.0;
  std::vector<Vec2> cached_x_, cached_v_;
};

void ForestRuth::step(const StepContext& c) {
  auto& p = c.scene.particles;
  const std::size_t n = p.x.size();
  const double w1 = 1.0 / (2.0 - std::cbrt(2.0)), w0 = 1.0 - 2.0 * w1;
  const double weights[3] = {w1, w0, w1};
  v_half_.resize(n);
  v_iterate_ = p.v;  // locked particles keep v = 0 in every iterate
  const bool reuse = cached_ && cached_t_ == c.t && same_bits(c, p.x, cached_x_) && same_bits(c, p.v, cached_v_);
  cached_ = false;
  if (!reuse) {
    evaluate_part(c, c.t, p.x, p.v, ForcePart::position, f_position_);
    evaluate_part(c, c.t, p.x, p.v, ForcePart::velocity, f_velocity_);
  }
  double t = c.t;
  for (int s = 0; s < 3; ++s) {
    const double tau = weights[s] * c.h;
    // The end time: t_end exactly on the last substep (the next step's t).
    t = s == 2 ? c.t_end : t + tau;
    // Kick, drift, and the start of the fixed point (the start's acceleration for the end's).
    for_free_particles(
        c, [k = 0.5 * tau, tau, x = p.x.data(), v = p.v.data(), w = p.inv_mass.data(), fp = f_position_.data(),
            fv = f_velocity_.data(), vh = v_half_.data(), vi = v_iterate_.data()](std::size_t i) {
          const Vec2 kick = (k * w[i]) * (fp[i] + fv[i]);
          vh[i] = v[i] + kick;
          x[i] += tau * vh[i];
          vi[i] = vh[i] + kick;
        });
    evaluate_part(c, t, p.x, p.v, ForcePart::position, f_position_);
    for (int k = 0; k <= kFixedPointIterations; ++k) {
      evaluate_part(c, t, p.x, v_iterate_, ForcePart::velocity, f_velocity_);
      if (k == kFixedPointIterations) break;  // f_velocity_ is at the end's v
      for_free_particles(c, [kk = 0.5 * tau, w = p.inv_mass.data(), fp = f_position_.data(), fv = f_velocity_.data(),
                             vh = v_half_.data(),
                             vi = v_iterate_.data()](std::size_t i) { vi[i] = vh[i] + (kk * w[i]) * (fp[i] + fv[i]); });
    }
    for_free_particles(c, [v = p.v.data(), vi = v_iterate_.data()](std::size_t i) { v[i] = vi[i]; });
  }
  cached_x_ = p.x;
  cached_v_ = p.v;
  cached_t_ = c.t_end;
  cached_ = true;
}

std::unique_ptr<Integrator> make_forest_ruth(const ImplicitSettings&) { return std::make_unique<ForestRuth>(); }

}  // namespace psys::detail
