// Rendered frames (render.hpp): the view, the image and its PNG file; the
// drawing itself is in render_layers.cpp, the video in video.cpp.
#include "cli/render.hpp"

#include <cairo.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <stdexcept>
#include <system_error>

#include "cli/render_layers.hpp"
#include "psys/atomic_file.hpp"

namespace psys::cli {

namespace {

using layers::finite;

struct SurfaceDeleter {
  void operator()(cairo_surface_t* s) const { cairo_surface_destroy(s); }
};
struct ContextDeleter {
  void operator()(cairo_t* c) const { cairo_destroy(c); }
};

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
  std::unique_ptr<cairo_surface_t, SurfaceDeleter> surface(cairo_image_surface_create(CAIRO_FORMAT_ARGB32, W, H));
  if (cairo_surface_status(surface.get()) != CAIRO_STATUS_SUCCESS)
    throw std::runtime_error("render: cannot create a " + std::to_string(W) + "x" + std::to_string(H) + " image");
  std::unique_ptr<cairo_t, ContextDeleter> context(cairo_create(surface.get()));
  cairo_t* cr = context.get();

  const layers::Canvas canvas{cr, surface.get(), W, H, scale_, x0_, y0_};
  layers::Frame frame{scene, forces, info, opt_.show_forces, {}};
  for (const layers::Layer draw : layers::back_to_front()) draw(canvas, frame);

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

}  // namespace psys::cli
