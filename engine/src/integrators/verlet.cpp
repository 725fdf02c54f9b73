// Velocity Verlet:
//   x' = x + h v + h^2/2 a(t, x, v)
//   v' = v + h/2 [a(t, x, v) + a(t + h, x', v*)],  v* = v + h a(t, x, v)
// The end's forces read the predicted velocity v*: with the old velocity v the
// velocity-dependent forces (every kind of damping) would be first-order
// accurate there, and the method with them (v* is an O(h^2) estimate of v').
// The force kinds split into those that read positions only and those that read
// velocities too (ForcePart). The position part of a(t + h, x', v*) is also that of
// the next step's a(t + h, x', v'), so it is evaluated once and kept: a step costs
// one evaluation of the position forces (the repulsion, triangles, planes, ...) and
// two of the velocity forces (damping; springs, drags and bends whole, as their
// damping needs their geometry anyway). Both accelerations are always summed from
// the two parts, cached or not, so a step's bits do not depend on whether the cache
// was used (a resumed run equals an uninterrupted one). The cache is used only at
// the very (t, x) it was computed at, and dropped on any edit of the scene
// (Integrator::scene_edited).
#include <algorithm>

#include "integrators/common.hpp"

namespace psys::detail {

// Velocity Verlet: x' = x + h v + h^2/2 a(x, v); v' = v + h/2 (a + a(x', v*)),
// v* = v + h a (above). Order 2, symplectic for conservative forces. One evaluation
// of the position forces per step: the position part at (t + h, x') serves both a'
// and the next step's a.
class Verlet final : public Integrator {
 public:
  IntegratorKind kind() const override { return IntegratorKind::verlet; }
  void step(const StepContext& c) override;
  void reset() override { cached_ = false; }
  void scene_edited() override { cached_ = false; }
  void permute(std::span<const Index>) override { cached_ = false; }

 private:
  std::vector<Vec2> f0_, f_position_, f_velocity_;
  std::vector<Vec2> v_predicted_;  // v + h a(t, x, v): where the end's velocity forces are read
  // f_position_ holds the position part at (cached_t_, cached_x_) when cached_.
  bool cached_ = false;
  double cached_t_ = 0.0;
  std::vector<Vec2> cached_x_;
};

void Verlet::step(const StepContext& c) {
  auto& p = c.scene.particles;
  const double h = c.h, hh2 = 0.5 * h * h;
  const Execution& ex = c.forces.execution();
  const bool reuse = cached_ && cached_t_ == c.t && same_bits(c, p.x, cached_x_);
  if (!reuse) evaluate_part(c, c.t, p.x, p.v, ForcePart::position, f_position_);
  evaluate_part(c, c.t, p.x, p.v, ForcePart::velocity, f_velocity_);
  f0_.resize(p.x.size());
  v_predicted_.resize(p.x.size());
  for_ranges(
      ex, p.x.size(),
      [h, hh2, x = p.x.data(), v = p.v.data(), w = p.inv_mass.data(), locked = p.locked.data(), fp = f_position_.data(),
       fv = f_velocity_.data(), f0 = f0_.data(), vp = v_predicted_.data()](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) {
          f0[i] = fp[i] + fv[i];
          vp[i] = v[i];
          if (!locked[i]) {
            x[i] += h * v[i] + (hh2 * w[i]) * f0[i];
            vp[i] += (h * w[i]) * f0[i];
          }
        }
      });
  cached_ = false;  // f_position_ is overwritten next
  // At t_end, the next step's t exactly (t + h may differ from it in the last bit).
  evaluate_part(c, c.t_end, p.x, p.v, ForcePart::position, f_position_);
  evaluate_part(c, c.t_end, p.x, v_predicted_, ForcePart::velocity, f_velocity_);
  // The velocities, and the positions the cache is valid at, in one pass.
  cached_x_.resize(p.x.size());
  for_ranges(
      ex, p.x.size(),
      [h, x = p.x.data(), v = p.v.data(), w = p.inv_mass.data(), locked = p.locked.data(), fp = f_position_.data(),
       fv = f_velocity_.data(), f0 = f0_.data(), cx = cached_x_.data()](std::size_t b, std::size_t e) {
        for (std::size_t i = b; i < e; ++i) {
          if (!locked[i]) v[i] += (0.5 * h * w[i]) * (f0[i] + (fp[i] + fv[i]));
          cx[i] = x[i];
        }
      });
  cached_t_ = c.t_end;
  cached_ = true;
}

std::unique_ptr<Integrator> make_verlet(const ImplicitSettings&) { return std::make_unique<Verlet>(); }

}  // namespace psys::detail
