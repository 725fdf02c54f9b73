// The layers of a rendered frame (render_layers.hpp).
#include "cli/render_layers.hpp"

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <numbers>

#include "cli/palette.hpp"
#include "psys/forces.hpp"

namespace psys::cli::layers {

namespace {

using namespace palette;
constexpr int kStrainLevels = 16;  // colour levels on each side of rest (triangles are batched by level)
constexpr double kWallWidth = 2.0, kSpringWidth = 1.0, kForceWidth = 1.5;  // [px]

void set_colour(cairo_t* cr, const Rgb& c) { cairo_set_source_rgb(cr, c.r, c.g, c.b); }

Rgb mix(const Rgb& a, const Rgb& b, double t) {
  return {a.r + (b.r - a.r) * t, a.g + (b.g - a.g) * t, a.b + (b.b - a.b) * t};
}

// Level in [-kStrainLevels, kStrainLevels] -> white towards blue (compressed) or red (stretched).
Rgb strain_colour(int level) {
  const double t = double(level) / kStrainLevels;
  return t < 0 ? mix(kBackground, kCompressed, -t) : mix(kBackground, kStretched, t);
}

// cairo's scan conversion of a path costs about its edges times the rows it
// spans, so one path of a whole scene is several times slower than many small
// ones: paths are filled or stroked every kBatch elements. Consecutive elements
// mostly lie close together (presets are built in order, and the simulation sorts
// its particles by grid cell), so each batch spans few rows.
constexpr int kBatch = 64;
struct Batch {
  std::function<void()> flush;
  int pending = 0;
  void added() {
    if (++pending == kBatch) done();
  }
  void done() {
    if (pending > 0) flush();
    pending = 0;
  }
};

// A disc as a polygon whose chords stray from the circle by at most cairo's default
// tolerance (0.1 px): a few times cheaper than cairo_arc's curves, and looks the
// same. Vertices of the unit polygons are computed once per vertex count.
class DiscPaths {
 public:
  void add(cairo_t* cr, double cx, double cy, double r) {
    const double k = std::numbers::pi / std::acos(std::max(-1.0, 1.0 - 0.1 / r));
    if (!(k <= kMaxVertices)) {  // a large disc: cairo's own arc
      cairo_new_sub_path(cr);
      cairo_arc(cr, cx, cy, r, 0.0, 2.0 * std::numbers::pi);
      return;
    }
    const auto& unit = polygon(std::max(6, static_cast<int>(std::ceil(k))));
    cairo_move_to(cr, cx + r * unit[0].x, cy + r * unit[0].y);
    for (std::size_t j = 1; j < unit.size(); ++j) cairo_line_to(cr, cx + r * unit[j].x, cy + r * unit[j].y);
    cairo_close_path(cr);
  }

 private:
  static constexpr int kMaxVertices = 64;
  const std::vector<Px>& polygon(int k) {
    std::vector<Px>& p = unit_[static_cast<std::size_t>(k)];
    if (p.empty())
      for (int j = 0; j < k; ++j) {
        const double a = 2.0 * std::numbers::pi * j / k;
        p.push_back({std::cos(a), std::sin(a)});
      }
    return p;
  }
  std::array<std::vector<Px>, kMaxVertices + 1> unit_;
};

// kPixelsPerArrow (palette.hpp): arrows of a crowd overlap into a blur, and cost.
constexpr double kMinDotAlpha = 0.25;  // a sub-pixel particle is at least this opaque

}  // namespace

// The background: white.
void background(const Canvas& cv, Frame&) {
  set_colour(cv.cr, kBackground);
  cairo_paint(cv.cr);
}

// Planes: a line across the view, the side a particle may not enter shaded and
// hatched. All fills first so that one plane's fill does not cover another's hatching.
void planes(const Canvas& cv, Frame& f) {
  cairo_t* cr = cv.cr;
  const int W = cv.W, H = cv.H;
  const double s = cv.s;
  const double reach = std::hypot(double(W), double(H));  // longer than any line across the image
  struct Line {
    Px q, n, t;  // a point near the image centre, the unit normal into the allowed side, the tangent
  };
  std::vector<Line> lines;
  const Vec2 centre_w((W * 0.5 - cv.x0) / s, (cv.y0 - H * 0.5) / s);
  for (Index k = 0; k < f.scene.planes.size(); ++k) {
    const Vec2 nw = f.scene.planes.normal[k];
    const double d = nw.dot(centre_w) + f.scene.planes.offset[k];  // signed distance of the centre [m]
    const Px nd{nw.x(), -nw.y()};                                  // y flips; the scale is uniform
    if (std::abs(d * s) > 0.5 * reach + kWallWidth) {
      // The line misses the image: all of it is allowed, or all forbidden.
      if (d < 0) {
        set_colour(cr, kWallFill);
        cairo_paint(cr);
      }
      continue;
    }
    lines.push_back({cv.px(centre_w - d * nw), nd, Px{-nd.y, nd.x}});
  }
  set_colour(cr, kWallFill);
  for (const Line& l : lines) {
    cairo_move_to(cr, l.q.x + l.t.x * reach, l.q.y + l.t.y * reach);
    cairo_line_to(cr, l.q.x - l.t.x * reach, l.q.y - l.t.y * reach);
    // Every quad turns the same way (t is n turned by +90 degrees), so that
    // overlapping ones add up under the nonzero rule rather than cancel.
    cairo_line_to(cr, l.q.x - l.t.x * reach - 2 * l.n.x * reach, l.q.y - l.t.y * reach - 2 * l.n.y * reach);
    cairo_line_to(cr, l.q.x + l.t.x * reach - 2 * l.n.x * reach, l.q.y + l.t.y * reach - 2 * l.n.y * reach);
    cairo_close_path(cr);
  }
  cairo_fill(cr);
  constexpr double spacing = 9.0, tick = 7.0;  // [px]
  for (const Line& l : lines)
    for (double a = -reach; a <= reach; a += spacing) {
      const double x = l.q.x + l.t.x * a, y = l.q.y + l.t.y * a;
      cairo_move_to(cr, x, y);
      cairo_line_to(cr, x + (l.t.x - l.n.x) * tick, y + (l.t.y - l.n.y) * tick);
    }
  set_colour(cr, kWallHatch);
  cairo_set_line_width(cr, 1.0);
  cairo_stroke(cr);
  for (const Line& l : lines) {
    cairo_move_to(cr, l.q.x + l.t.x * reach, l.q.y + l.t.y * reach);
    cairo_line_to(cr, l.q.x - l.t.x * reach, l.q.y - l.t.y * reach);
  }
  set_colour(cr, kWallLine);
  cairo_set_line_width(cr, kWallWidth);
  cairo_stroke(cr);
}

// Triangles coloured by area strain A/A0 - 1 (blue compressed, white at rest, red
// stretched), sorted by colour level so that a batch is one colour.
void triangles(const Canvas& cv, Frame& f) {
  const Particles& P = f.scene.particles;
  cairo_t* cr = cv.cr;
  const Triangles& T = f.scene.triangles;
  if (T.size() == 0) return;
  std::vector<std::int8_t> level(T.ijk.size());
  std::vector<Index> count(2 * kStrainLevels + 2, 0);
  for (Index t = 0; t < T.size(); ++t) {
    const auto& c = T.ijk[t];
    const double A0 = T.rest_area[t];
    const double A = signed_area(P.x[c[0]], P.x[c[1]], P.x[c[2]]);
    double strain = A0 != 0 ? A / A0 - 1.0 : 0.0;
    if (!std::isfinite(strain)) strain = 0.0;
    const double u = std::clamp(strain / kStrainFull, -1.0, 1.0);
    level[t] = static_cast<std::int8_t>(std::lround(u * kStrainLevels));
    ++count[level[t] + kStrainLevels + 1];
  }
  // Counting sort of the triangles by level.
  for (std::size_t b = 1; b < count.size(); ++b) count[b] += count[b - 1];
  std::vector<Index> order(T.ijk.size());
  std::vector<Index> next(count.begin(), count.end() - 1);
  for (Index t = 0; t < T.size(); ++t) order[next[level[t] + kStrainLevels]++] = t;
  Batch batch{[&] { cairo_fill(cr); }};
  for (int b = 0; b <= 2 * kStrainLevels; ++b) {
    if (count[b] == count[b + 1]) continue;
    set_colour(cr, strain_colour(b - kStrainLevels));
    for (Index k = count[b]; k < count[b + 1]; ++k) {
      const auto& c = T.ijk[order[k]];
      const Px a = cv.px(P.x[c[0]]), bb = cv.px(P.x[c[1]]), cc = cv.px(P.x[c[2]]);
      if (!std::isfinite(a.x + a.y + bb.x + bb.y + cc.x + cc.y)) continue;
      cairo_move_to(cr, a.x, a.y);
      cairo_line_to(cr, bb.x, bb.y);
      cairo_line_to(cr, cc.x, cc.y);
      cairo_close_path(cr);
      batch.added();
    }
    batch.done();
  }
}

// Springs: thin grey lines. One shorter than half a pixel hides under its
// particles' discs anyway (and a million of them would cost seconds).
void springs(const Canvas& cv, Frame& f) {
  const Particles& P = f.scene.particles;
  cairo_t* cr = cv.cr;
  const int W = cv.W, H = cv.H;
  const Springs& S = f.scene.springs;
  if (S.size() == 0) return;
  set_colour(cr, kSpring);
  cairo_set_line_width(cr, kSpringWidth);
  Batch batch{[&] { cairo_stroke(cr); }};
  for (const auto& ij : S.ij) {
    const Px a = cv.px(P.x[ij[0]]), b = cv.px(P.x[ij[1]]);
    if (!std::isfinite(a.x + a.y + b.x + b.y)) continue;
    if (std::abs(a.x - b.x) + std::abs(a.y - b.y) < 0.5) continue;
    // Skip springs wholly beyond one edge of the image.
    if ((a.x < 0 && b.x < 0) || (a.x > W && b.x > W) || (a.y < 0 && b.y < 0) || (a.y > H && b.y > H)) continue;
    cairo_move_to(cr, a.x, a.y);
    cairo_line_to(cr, b.x, b.y);
    batch.added();
  }
  batch.done();
}

// Bending springs that act: a brace between the midpoints of the hinge's two arms,
// white at the rest angle towards red at 0.5 rad from it.
void bends(const Canvas& cv, Frame& f) {
  const Bends& B = f.scene.bends;
  if (B.size() == 0 || !active_forces(f.scene).has(ForceKind::bend)) return;
  const Particles& P = f.scene.particles;
  cairo_t* cr = cv.cr;
  cairo_set_line_width(cr, kSpringWidth);
  constexpr double kFull = 0.5;  // [rad] from rest: full colour
  for (Index e = 0; e < B.size(); ++e) {
    if (B.stiffness[e] == 0.0 && B.damping[e] == 0.0) continue;
    const auto& c = B.ijk[e];
    const Vec2 xi = P.x[c[0]], xj = P.x[c[1]], xk = P.x[c[2]];
    const double delta = wrap_angle(bend_angle(xi, xj, xk) - B.rest_angle[e]);
    const Px a = cv.px(0.5 * (xi + xj)), b = cv.px(0.5 * (xk + xj));
    if (!std::isfinite(a.x + a.y + b.x + b.y + delta)) continue;
    set_colour(cr, mix(kBackground, kStretched, std::min(1.0, 0.25 + std::abs(delta) / kFull)));
    cairo_move_to(cr, a.x, a.y);
    cairo_line_to(cr, b.x, b.y);
    cairo_stroke(cr);
  }
}

// Particles: discs of their radius (sub-pixel ones as blended pixels), outlined once
// they are a few pixels wide (overlapping discs stay apart); locked ones dark.
void particles(const Canvas& cv, Frame& f) {
  const Particles& P = f.scene.particles;
  const Index n = P.size();
  cairo_t* cr = cv.cr;
  const int W = cv.W, H = cv.H;
  const double s = cv.s;
  set_colour(cr, kParticle);
  cairo_set_line_width(cr, 1.0);
  Batch discs{[&] { cairo_fill(cr); }};
  Batch outlined{[&] {
    set_colour(cr, kParticle);
    cairo_fill_preserve(cr);
    set_colour(cr, kParticleEdge);
    cairo_stroke(cr);
  }};
  std::vector<Index> dots;
  DiscPaths disc;
  for (Index i = 0; i < n; ++i) {
    if (P.locked[i]) continue;
    const Px c = cv.px(P.x[i]);
    const double r = P.radius[i] * s;
    if (!std::isfinite(c.x + c.y + r) || !cv.visible(c, r)) continue;
    if (r < 0.5) {
      dots.push_back(i);
      continue;
    }
    // A batch holds discs of one kind: finish the other kind's first.
    (r >= 2.5 ? discs : outlined).done();
    disc.add(cr, c.x, c.y, r);
    (r >= 2.5 ? outlined : discs).added();
  }
  discs.done();
  outlined.done();

  // Discs under half a pixel in radius: one pixel each, blended with the share
  // of it the disc covers (pi r^2, at least kMinDotAlpha so that a lone particle
  // shows), written straight into the image: a million take milliseconds where
  // cairo would take a second.
  if (!dots.empty()) {
    cairo_surface_flush(cv.surface);
    unsigned char* data = cairo_image_surface_get_data(cv.surface);
    const int stride = cairo_image_surface_get_stride(cv.surface);
    const double colour[3] = {kParticle.r * 255.0, kParticle.g * 255.0, kParticle.b * 255.0};
    for (const Index i : dots) {
      const Px c = cv.px(P.x[i]);
      const double fx = std::floor(c.x), fy = std::floor(c.y);
      if (fx < 0 || fy < 0 || fx >= W || fy >= H) continue;
      const double r = P.radius[i] * s;
      const double a = std::clamp(std::numbers::pi * r * r, kMinDotAlpha, 1.0);
      // ARGB32 is native-endian 0xAARRGGBB; the image is opaque, so premultiplied
      // values are plain.
      auto* pixel = reinterpret_cast<std::uint32_t*>(data + static_cast<std::ptrdiff_t>(fy) * stride) +
                    static_cast<std::ptrdiff_t>(fx);
      const std::uint32_t old = *pixel;
      std::uint32_t out = 0xFF000000u;
      for (int ch = 0; ch < 3; ++ch) {
        const int shift = 16 - 8 * ch;
        const double v = double((old >> shift) & 0xFFu) * (1.0 - a) + colour[ch] * a;
        out |= static_cast<std::uint32_t>(std::lround(v)) << shift;
      }
      *pixel = out;
    }
    cairo_surface_mark_dirty(cv.surface);
  }

  // Locked particles: few, so always at least a small visible disc.
  set_colour(cr, kLocked);
  cairo_set_line_width(cr, 1.5);
  Batch locked{[&] {
    set_colour(cr, kLocked);
    cairo_fill_preserve(cr);
    set_colour(cr, kLockedEdge);
    cairo_stroke(cr);
  }};
  for (Index i = 0; i < n; ++i) {
    if (!P.locked[i]) continue;
    const Px c = cv.px(P.x[i]);
    const double r = std::max(P.radius[i] * s, 2.5);
    if (!std::isfinite(c.x + c.y + r) || !cv.visible(c, r)) continue;
    disc.add(cr, c.x, c.y, r);
    locked.added();
  }
  locked.done();
}

// Drag springs: a dashed line from the particle to its target (the engine's own
// target at this time), the target a cross.
void drag_springs(const Canvas& cv, Frame& f) {
  const Particles& P = f.scene.particles;
  cairo_t* cr = cv.cr;
  const DragSprings& D = f.scene.drags;
  if (D.size() == 0) return;
  set_colour(cr, kDrag);
  for (Index d = 0; d < D.size(); ++d) {
    const Px a = cv.px(P.x[D.particle[d]]), y = cv.px(drag_target(D.path[d], f.info.time).y);
    if (!std::isfinite(a.x + a.y + y.x + y.y)) continue;
    const double dash[] = {5.0, 3.0};
    cairo_set_dash(cr, dash, 2, 0.0);
    cairo_set_line_width(cr, 1.5);
    cairo_move_to(cr, a.x, a.y);
    cairo_line_to(cr, y.x, y.y);
    cairo_stroke(cr);
    cairo_set_dash(cr, nullptr, 0, 0.0);
    cairo_set_line_width(cr, 2.0);
    constexpr double arm = 5.0;  // [px]
    cairo_move_to(cr, y.x - arm, y.y - arm);
    cairo_line_to(cr, y.x + arm, y.y + arm);
    cairo_move_to(cr, y.x - arm, y.y + arm);
    cairo_line_to(cr, y.x + arm, y.y - arm);
    cairo_stroke(cr);
  }
}

// Force arrows (with show_forces and forces given), scaled so that the largest is a
// tenth of the image's smaller side. Beyond max_arrows particles only every
// arrow_stride-th gets one (the caption says so): a million arrows would be a
// purple blur taking a minute.
void force_arrows(const Canvas& cv, Frame& f) {
  const Particles& P = f.scene.particles;
  const Index n = P.size();
  cairo_t* cr = cv.cr;
  const int W = cv.W, H = cv.H;
  const Index max_arrows = std::max<Index>(1, static_cast<Index>(std::int64_t{W} * H / kPixelsPerArrow));
  const Index arrow_stride = n > max_arrows ? (n + max_arrows - 1) / max_arrows : 1;
  if (!f.show_forces || f.forces.empty()) return;
  if (arrow_stride > 1) {
    char note[96];
    std::snprintf(note, sizeof note, "force arrows on 1 particle in %d", static_cast<int>(arrow_stride));
    f.notes.emplace_back(note);
  }
  {
    double fmax = 0.0;
    for (const Vec2& force : f.forces)
      if (finite(force)) fmax = std::max(fmax, force.norm());
    if (fmax > 0.0) {
      const double k = 0.1 * std::min(W, H) / fmax;  // [px/N]
      set_colour(cr, kForce);
      cairo_set_line_width(cr, kForceWidth);
      cairo_set_line_join(cr, CAIRO_LINE_JOIN_ROUND);
      // Thousands of arrows take cairo's coarser anti-aliasing: 2.3 times as fast,
      // and in a crowd of arrows the difference does not show.
      if (n / arrow_stride > 2000) cairo_set_antialias(cr, CAIRO_ANTIALIAS_FAST);
      Batch batch{[&] { cairo_stroke(cr); }};
      for (Index i = 0; i < n; i += arrow_stride) {
        const Vec2& force = f.forces[i];
        const Px a = cv.px(P.x[i]);
        if (!finite(force) || !std::isfinite(a.x + a.y)) continue;
        const double len = force.norm() * k;
        if (len < 0.5 || !cv.visible(a, len)) continue;
        const double ux = force.x() / force.norm(), uy = -force.y() / force.norm();
        const Px tip{a.x + ux * len, a.y + uy * len};
        cairo_move_to(cr, a.x, a.y);
        cairo_line_to(cr, tip.x, tip.y);
        if (len >= 4.0) {
          // Head: two barbs at +-25 degrees.
          const double h = std::min(7.0, 0.35 * len), cs = std::cos(0.436), sn = std::sin(0.436);
          cairo_move_to(cr, tip.x - h * (cs * ux - sn * uy), tip.y - h * (sn * ux + cs * uy));
          cairo_line_to(cr, tip.x, tip.y);
          cairo_line_to(cr, tip.x - h * (cs * ux + sn * uy), tip.y - h * (-sn * ux + cs * uy));
        }
        batch.added();
      }
      batch.done();
      cairo_set_antialias(cr, CAIRO_ANTIALIAS_DEFAULT);
    }
  }
}

// The caption: scene, integrator, dt, step, t, energy and the notes, top left, on a
// translucent panel so that it stays readable over the scene.
void caption(const Canvas& cv, Frame& f) {
  cairo_t* cr = cv.cr;
  const int W = cv.W, H = cv.H;
  char line1[512], line2[256];
  std::snprintf(line1, sizeof line1, "%s  |  %s  |  dt = %g s", f.info.scene.c_str(), f.info.integrator.c_str(),
                f.info.dt);
  std::snprintf(line2, sizeof line2, "step %lld   t = %.4f s   E = %.6g J", static_cast<long long>(f.info.step),
                f.info.time, f.info.energy);
  // Small enough that two lines fit in the default view's margin of a square image.
  const double size = std::clamp(std::min(W, H) / 60.0, 10.0, 14.0), pad = 0.4 * size;
  cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_font_size(cr, size);
  cairo_font_extents_t fe;
  cairo_font_extents(cr, &fe);
  std::vector<const char*> text = {line1, line2};
  for (const std::string& note : f.notes) text.push_back(note.c_str());
  const int lines = static_cast<int>(text.size());
  double width = 0.0;
  for (int k = 0; k < lines; ++k) {
    cairo_text_extents_t e;
    cairo_text_extents(cr, text[k], &e);
    width = std::max(width, e.x_advance);
  }
  cairo_rectangle(cr, 0.0, 0.0, width + 3 * pad, lines * fe.height + 1.5 * pad);
  cairo_set_source_rgba(cr, 1.0, 1.0, 1.0, 0.8);
  cairo_fill(cr);
  set_colour(cr, kCaption);
  for (int k = 0; k < lines; ++k) {
    cairo_move_to(cr, 1.5 * pad, pad + k * fe.height + fe.ascent);
    cairo_show_text(cr, text[k]);
  }
}

// Back to front. A new kind of element is a new function above, put here where it
// belongs in the stacking order.
constexpr Layer kLayers[] = {background, planes,       triangles,    springs, bends,
                             particles,  drag_springs, force_arrows, caption};

std::span<const Layer> back_to_front() { return kLayers; }

}  // namespace psys::cli::layers
