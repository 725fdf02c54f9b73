#include "cli/render.hpp"

#include "cli/palette.hpp"
#include "psys/atomic_file.hpp"

#include <cairo.h>
#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <memory>
#include <numbers>
#include <stdexcept>
#include <string_view>
#include <system_error>
#include <vector>

extern char** environ;

namespace psys::cli {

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

bool finite(const Vec2& p) { return std::isfinite(p.x()) && std::isfinite(p.y()); }

struct SurfaceDeleter {
  void operator()(cairo_surface_t* s) const { cairo_surface_destroy(s); }
};
struct ContextDeleter {
  void operator()(cairo_t* c) const { cairo_destroy(c); }
};

// Device-space geometry: everything is drawn in pixels (identity matrix), so that
// line widths, hatch spacing and the half-pixel test are in pixels whatever the view.
struct Px {
  double x, y;
};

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

FrameRenderer::FrameRenderer(RenderOptions o) : opt_(std::move(o)) {
  if (opt_.width < 1 || opt_.width > 16384 || opt_.height < 1 || opt_.height > 16384)
    throw std::invalid_argument("render: image size must be within 1..16384 px, got " + std::to_string(opt_.width) +
                                "x" + std::to_string(opt_.height));
  if (opt_.view) {
    const auto& v = *opt_.view;
    if (!(v[2] > v[0]) || !(v[3] > v[1]) || !std::isfinite(v[2] - v[0]) || !std::isfinite(v[3] - v[1]))
      throw std::invalid_argument("render: the view box needs xmin < xmax and ymin < ymax");
    set_view(v);
  }
}

void FrameRenderer::set_view(const std::array<double, 4>& v) {
  view_ = v;
  // One scale for both axes (circles stay round), the box centred in the image.
  scale_ = std::min(opt_.width / (v[2] - v[0]), opt_.height / (v[3] - v[1]));
  x0_ = 0.5 * opt_.width - scale_ * 0.5 * (v[0] + v[2]);
  y0_ = 0.5 * opt_.height + scale_ * 0.5 * (v[1] + v[3]);
}

std::array<double, 2> FrameRenderer::to_pixel(const Vec2& w) const {
  return {x0_ + scale_ * w.x(), y0_ - scale_ * w.y()};
}

void FrameRenderer::render_png(const Scene& scene, std::span<const Vec2> forces, const FrameInfo& info,
                               const std::filesystem::path& png) {
  const Particles& P = scene.particles;
  const Index n = P.size();
  if (!forces.empty() && forces.size() != P.x.size())
    throw std::invalid_argument("render: " + std::to_string(forces.size()) + " forces for " + std::to_string(n) +
                                " particles");

  if (!view_) {
    // The course box with a margin, grown only for what sticks out beyond that
    // margin (a particle pressed into a wall does not move the view); then kept,
    // so that a video holds still.
    const double margin = 0.12;
    double lo_x = -1 - margin, lo_y = -1 - margin, hi_x = 1 + margin, hi_y = 1 + margin;
    double blo_x = lo_x, blo_y = lo_y, bhi_x = hi_x, bhi_y = hi_y;
    auto grow = [&](const Vec2& p, double r) {
      if (!finite(p) || !std::isfinite(r)) return;
      blo_x = std::min(blo_x, p.x() - r), bhi_x = std::max(bhi_x, p.x() + r);
      blo_y = std::min(blo_y, p.y() - r), bhi_y = std::max(bhi_y, p.y() + r);
    };
    for (Index i = 0; i < n; ++i) grow(P.x[i], P.radius[i]);
    for (Index d = 0; d < scene.drags.size(); ++d) grow(drag_target(scene.drags.path[d], info.time).y, 0.0);
    const double pad = 0.03 * std::max(bhi_x - blo_x, bhi_y - blo_y);  // room around what stuck out
    if (blo_x < lo_x) lo_x = blo_x - pad;
    if (blo_y < lo_y) lo_y = blo_y - pad;
    if (bhi_x > hi_x) hi_x = bhi_x + pad;
    if (bhi_y > hi_y) hi_y = bhi_y + pad;
    set_view({lo_x, lo_y, hi_x, hi_y});
  }

  const int W = opt_.width, H = opt_.height;
  const double s = scale_;
  auto px = [&](const Vec2& w) { return Px{x0_ + s * w.x(), y0_ - s * w.y()}; };
  // Whether a disc (or segment end) of pixel radius r around p can touch the image.
  auto visible = [&](const Px& p, double r) { return p.x + r >= 0 && p.x - r <= W && p.y + r >= 0 && p.y - r <= H; };

  std::unique_ptr<cairo_surface_t, SurfaceDeleter> surface(cairo_image_surface_create(CAIRO_FORMAT_ARGB32, W, H));
  if (cairo_surface_status(surface.get()) != CAIRO_STATUS_SUCCESS)
    throw std::runtime_error("render: cannot create a " + std::to_string(W) + "x" + std::to_string(H) + " image");
  std::unique_ptr<cairo_t, ContextDeleter> context(cairo_create(surface.get()));
  cairo_t* cr = context.get();

  set_colour(cr, kBackground);
  cairo_paint(cr);

  // Planes: shade the forbidden side, hatch it along the line, then the line. All
  // fills first so that one plane's fill does not cover another's hatching.
  {
    const double reach = std::hypot(double(W), double(H));  // longer than any line across the image
    struct Line {
      Px q, n, t;  // a point near the image centre, the unit normal into the allowed side, the tangent
    };
    std::vector<Line> lines;
    const Vec2 centre_w((W * 0.5 - x0_) / s, (y0_ - H * 0.5) / s);
    for (Index k = 0; k < scene.planes.size(); ++k) {
      const Vec2 nw = scene.planes.normal[k];
      const double d = nw.dot(centre_w) + scene.planes.offset[k];  // signed distance of the centre [m]
      const Px nd{nw.x(), -nw.y()};                                // y flips; the scale is uniform
      if (std::abs(d * s) > 0.5 * reach + kWallWidth) {
        // The line misses the image: all of it is allowed, or all forbidden.
        if (d < 0) {
          set_colour(cr, kWallFill);
          cairo_paint(cr);
        }
        continue;
      }
      lines.push_back({px(centre_w - d * nw), nd, Px{-nd.y, nd.x}});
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

  // Triangles, sorted by colour level so that a batch is one colour.
  const Triangles& T = scene.triangles;
  if (T.size() > 0) {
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
        const Px a = px(P.x[c[0]]), bb = px(P.x[c[1]]), cc = px(P.x[c[2]]);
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
  const Springs& S = scene.springs;
  if (S.size() > 0) {
    set_colour(cr, kSpring);
    cairo_set_line_width(cr, kSpringWidth);
    Batch batch{[&] { cairo_stroke(cr); }};
    for (const auto& ij : S.ij) {
      const Px a = px(P.x[ij[0]]), b = px(P.x[ij[1]]);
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

  // Particles: discs of their radius, outlined once they are a few pixels wide
  // (overlapping discs stay apart).
  {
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
      const Px c = px(P.x[i]);
      const double r = P.radius[i] * s;
      if (!std::isfinite(c.x + c.y + r) || !visible(c, r)) continue;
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
      cairo_surface_flush(surface.get());
      unsigned char* data = cairo_image_surface_get_data(surface.get());
      const int stride = cairo_image_surface_get_stride(surface.get());
      const double colour[3] = {kParticle.r * 255.0, kParticle.g * 255.0, kParticle.b * 255.0};
      for (const Index i : dots) {
        const Px c = px(P.x[i]);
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
      cairo_surface_mark_dirty(surface.get());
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
      const Px c = px(P.x[i]);
      const double r = std::max(P.radius[i] * s, 2.5);
      if (!std::isfinite(c.x + c.y + r) || !visible(c, r)) continue;
      disc.add(cr, c.x, c.y, r);
      locked.added();
    }
    locked.done();
  }

  // Drag springs: a dashed line to the target (the engine's own target at this
  // time), the target a cross.
  const DragSprings& D = scene.drags;
  if (D.size() > 0) {
    set_colour(cr, kDrag);
    for (Index d = 0; d < D.size(); ++d) {
      const Px a = px(P.x[D.particle[d]]), y = px(drag_target(D.path[d], info.time).y);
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

  // Force arrows, scaled so that the largest is a tenth of the image's smaller
  // side. Beyond max_arrows particles only every arrow_stride-th gets one (the
  // caption says so): a million arrows would be a purple blur taking a minute.
  const Index max_arrows = std::max<Index>(1, static_cast<Index>(std::int64_t{W} * H / kPixelsPerArrow));
  const Index arrow_stride = n > max_arrows ? (n + max_arrows - 1) / max_arrows : 1;
  const bool arrows = opt_.show_forces && !forces.empty();
  if (arrows) {
    double fmax = 0.0;
    for (const Vec2& f : forces)
      if (finite(f)) fmax = std::max(fmax, f.norm());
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
        const Vec2& f = forces[i];
        const Px a = px(P.x[i]);
        if (!finite(f) || !std::isfinite(a.x + a.y)) continue;
        const double len = f.norm() * k;
        if (len < 0.5 || !visible(a, len)) continue;
        const double ux = f.x() / f.norm(), uy = -f.y() / f.norm();
        const Px tip{a.x + ux * len, a.y + uy * len};
        cairo_move_to(cr, a.x, a.y);
        cairo_line_to(cr, tip.x, tip.y);
        if (len >= 4.0) {
          // Head: two barbs at +-25 degrees.
          const double h = std::min(7.0, 0.35 * len), c = std::cos(0.436), sn = std::sin(0.436);
          cairo_move_to(cr, tip.x - h * (c * ux - sn * uy), tip.y - h * (sn * ux + c * uy));
          cairo_line_to(cr, tip.x, tip.y);
          cairo_line_to(cr, tip.x - h * (c * ux + sn * uy), tip.y - h * (-sn * ux + c * uy));
        }
        batch.added();
      }
      batch.done();
      cairo_set_antialias(cr, CAIRO_ANTIALIAS_DEFAULT);
    }
  }

  // Caption, on a translucent panel so that it stays readable over the scene.
  {
    char line1[512], line2[256];
    std::snprintf(line1, sizeof line1, "%s  |  %s  |  dt = %g s", info.scene.c_str(), info.integrator.c_str(), info.dt);
    std::snprintf(line2, sizeof line2, "step %lld   t = %.4f s   E = %.6g J", static_cast<long long>(info.step),
                  info.time, info.energy);
    // Small enough that two lines fit in the default view's margin of a square image.
    const double size = std::clamp(std::min(W, H) / 60.0, 10.0, 14.0), pad = 0.4 * size;
    cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
    cairo_set_font_size(cr, size);
    cairo_font_extents_t fe;
    cairo_font_extents(cr, &fe);
    char line3[96] = "";
    if (arrows && arrow_stride > 1)
      std::snprintf(line3, sizeof line3, "force arrows on 1 particle in %d", static_cast<int>(arrow_stride));
    const char* text[] = {line1, line2, line3};
    const int lines = line3[0] ? 3 : 2;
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

  cairo_surface_flush(surface.get());
  if (cairo_status(cr) != CAIRO_STATUS_SUCCESS)
    throw std::runtime_error("render: drawing failed: " + std::string(cairo_status_to_string(cairo_status(cr))));
  const std::filesystem::path tmp = temporary_path(png);
  const cairo_status_t st = cairo_surface_write_to_png(surface.get(), tmp.c_str());
  std::error_code ec;
  if (st == CAIRO_STATUS_SUCCESS) std::filesystem::rename(tmp, png, ec);
  if (st != CAIRO_STATUS_SUCCESS || ec) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    throw std::runtime_error(png.string() + ": cannot write the PNG (" +
                             (ec ? ec.message() : std::string(cairo_status_to_string(st))) + ")");
  }
}

std::filesystem::path frame_path(const std::filesystem::path& dir, std::int64_t frame) {
  char name[40];
  std::snprintf(name, sizeof name, "frame_%06lld.png", static_cast<long long>(frame));
  return dir / name;
}

// ---------------------------------------------------------------------------
// Video assembly

std::optional<std::filesystem::path> find_ffmpeg() {
  const char* env = std::getenv("PATH");
  // No PATH: the search path execvp would use.
  const std::string_view path = env ? env : "/usr/local/bin:/usr/bin:/bin";
  std::size_t begin = 0;
  while (begin <= path.size()) {
    std::size_t end = path.find(':', begin);
    if (end == std::string_view::npos) end = path.size();
    std::filesystem::path dir(std::string(path.substr(begin, end - begin)));
    if (dir.empty()) dir = ".";  // an empty PATH entry is the current directory
    std::filesystem::path candidate = dir / "ffmpeg";
    std::error_code ec;
    if (std::filesystem::is_regular_file(candidate, ec) && ::access(candidate.c_str(), X_OK) == 0) return candidate;
    begin = end + 1;
  }
  return std::nullopt;
}

namespace {

// Runs `argv` (argv[0] a path) with stdin from /dev/null and stdout and stderr
// into `output`. Returns the exit status, or -1 if it could not start or died
// from a signal (then `output` says so).
int run_program(const std::vector<std::string>& argv, std::string& output) {
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) {
    output = std::string("pipe: ") + std::strerror(errno);
    return -1;
  }
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_adddup2(&actions, fds[1], 1);
  posix_spawn_file_actions_adddup2(&actions, fds[1], 2);
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = 0;
  const int err = posix_spawn(&pid, argv[0].c_str(), &actions, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  ::close(fds[1]);
  if (err != 0) {
    ::close(fds[0]);
    output = "cannot start " + argv[0] + ": " + std::strerror(err);
    return -1;
  }
  output.clear();
  char buf[4096];
  for (;;) {
    const ssize_t got = ::read(fds[0], buf, sizeof buf);
    if (got > 0) {
      output.append(buf, static_cast<std::size_t>(got));
    } else if (got == 0 || errno != EINTR) {
      break;
    }
  }
  ::close(fds[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  output += "\n(killed by signal " + std::to_string(WTERMSIG(status)) + ")";
  return -1;
}

// The last `lines` lines of `text` (ffmpeg's last words are the ones that matter).
std::string tail(const std::string& text, int lines) {
  const std::size_t end = text.find_last_not_of(" \n\r\t");
  if (end == std::string::npos) return "(no output)";
  std::size_t begin = end + 1;
  for (int k = 0; k < lines && begin > 0; ++k) {
    const std::size_t nl = text.rfind('\n', begin - 1);
    begin = nl == std::string::npos ? 0 : nl;
  }
  if (text[begin] == '\n') ++begin;
  return text.substr(begin, end + 1 - begin);
}

// frame_NNNNNN.png -> NNNNNN (any number of digits, at least 6), else -1.
std::int64_t frame_number(const std::string& name) {
  constexpr std::string_view prefix = "frame_", suffix = ".png";
  if (name.size() < prefix.size() + 6 + suffix.size() || !name.starts_with(prefix) || !name.ends_with(suffix))
    return -1;
  const std::string digits = name.substr(prefix.size(), name.size() - prefix.size() - suffix.size());
  if (digits.size() > 15 || !std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; }))
    return -1;
  return std::stoll(digits);
}

}  // namespace

bool assemble_video(const std::filesystem::path& frames_dir, const std::filesystem::path& out, int fps,
                    std::string& why) {
  std::string ext = out.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  if (ext != ".mp4" && ext != ".gif") {
    why = out.string() + ": unsupported video format '" + ext + "' (use .mp4 or .gif)";
    return false;
  }
  if (fps < 1) {
    why = "the frame rate must be at least 1 per second, got " + std::to_string(fps);
    return false;
  }
  // ffmpeg's image2 input stops at the first missing number: check up front and say which.
  std::vector<std::int64_t> numbers;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(frames_dir, ec)) {
    const std::int64_t k = frame_number(entry.path().filename().string());
    if (k >= 0) numbers.push_back(k);
  }
  if (ec) {
    why = frames_dir.string() + ": " + ec.message();
    return false;
  }
  if (numbers.empty()) {
    why = frames_dir.string() + ": no frames (frame_NNNNNN.png) to assemble";
    return false;
  }
  std::sort(numbers.begin(), numbers.end());
  for (std::size_t k = 1; k < numbers.size(); ++k)
    if (numbers[k] != numbers[k - 1] + 1) {
      why = frames_dir.string() + ": frames are not numbered consecutively (" +
            frame_path(frames_dir, numbers[k - 1] + 1).filename().string() + " is missing)";
      return false;
    }

  const std::optional<std::filesystem::path> ffmpeg = find_ffmpeg();
  if (!ffmpeg) {
    why = "ffmpeg is not installed (not found on PATH), so no video was made; the PNG frames are in " +
          frames_dir.string() + " (on Debian: apt-get install ffmpeg)";
    return false;
  }

  // The input pattern; a '%' in the directory itself must not read as a format.
  std::string pattern;
  for (char c : frames_dir.string()) pattern += c == '%' ? std::string("%%") : std::string(1, c);
  pattern = (std::filesystem::path(pattern) / "frame_%06d.png").string();

  std::filesystem::path tmp = out;
  tmp.replace_extension(".partial" + ext);  // keeps the extension ffmpeg picks the format from
  if (out.has_parent_path()) std::filesystem::create_directories(out.parent_path(), ec);

  std::vector<std::string> argv = {ffmpeg->string(),
                                   "-nostdin",
                                   "-hide_banner",
                                   "-loglevel",
                                   "error",
                                   "-y",
                                   "-framerate",
                                   std::to_string(fps),
                                   "-start_number",
                                   std::to_string(numbers.front()),
                                   "-i",
                                   pattern};
  std::string output;
  if (ext == ".mp4") {
    std::string encoders;
    const bool x264 = run_program({ffmpeg->string(), "-hide_banner", "-encoders"}, encoders) == 0 &&
                      encoders.find(" libx264 ") != std::string::npos;
    // yuv420p (what players expect) needs even sides: pad with the background.
    argv.insert(argv.end(), {"-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2:color=white", "-pix_fmt", "yuv420p"});
    if (x264)
      argv.insert(argv.end(), {"-c:v", "libx264", "-crf", "20", "-preset", "medium"});
    else
      argv.insert(argv.end(), {"-c:v", "mpeg4", "-q:v", "3"});
    argv.insert(argv.end(), {"-movflags", "+faststart"});
  } else {
    // One palette from all frames; ordered dithering keeps flat colours flat and
    // does not crawl from frame to frame.
    argv.insert(argv.end(),
                {"-vf", "split[a][b];[a]palettegen[p];[b][p]paletteuse=dither=bayer:bayer_scale=4", "-loop", "0"});
  }
  argv.push_back(tmp.string());
  const int status = run_program(argv, output);
  if (status != 0) {
    std::filesystem::remove(tmp, ec);
    why = "ffmpeg failed" + (status > 0 ? " (exit status " + std::to_string(status) + ")" : std::string()) +
          " making " + out.string() + ":\n" + tail(output, 12);
    return false;
  }
  std::filesystem::rename(tmp, out, ec);
  if (ec) {
    why = out.string() + ": " + ec.message();
    return false;
  }
  why.clear();
  return true;
}

}  // namespace psys::cli
