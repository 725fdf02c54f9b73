// The layers of a rendered frame (cli/render.hpp), back to front: each draws one
// kind of element with cairo in device space (pixels, y down). A new kind of
// element is a new function of the Layer signature in render_layers.cpp, put into
// its kLayers where it belongs in the stacking order. Internal to cli/render.cpp.
#pragma once

#include <cairo.h>

#include <cmath>
#include <span>
#include <string>
#include <vector>

#include "cli/render.hpp"
#include "psys/math.hpp"
#include "psys/scene.hpp"

namespace psys::cli::layers {

// Device-space geometry: everything is drawn in pixels (identity matrix), so that
// line widths, hatch spacing and the half-pixel test are in pixels whatever the view.
struct Px {
  double x, y;
};

inline bool finite(const Vec2& p) { return std::isfinite(p.x()) && std::isfinite(p.y()); }

// The image being drawn and the world-to-pixel map: px = x0 + s x, py = y0 - s y.
struct Canvas {
  cairo_t* cr;
  cairo_surface_t* surface;
  int W, H;  // image size [px]
  double s, x0, y0;
  Px px(const Vec2& w) const { return Px{x0 + s * w.x(), y0 - s * w.y()}; }
  // Whether a disc (or segment end) of pixel radius r around p can touch the image.
  bool visible(const Px& p, double r) const { return p.x + r >= 0 && p.x - r <= W && p.y + r >= 0 && p.y - r <= H; }
};

// What a frame shows.
struct Frame {
  const Scene& scene;
  std::span<const Vec2> forces;  // one per particle, or empty
  const FrameInfo& info;
  bool show_forces = false;
  std::vector<std::string> notes;  // further caption lines, added by the layers below the caption
};

using Layer = void (*)(const Canvas& cv, Frame& f);

// The layers, back to front (render_layers.cpp).
std::span<const Layer> back_to_front();

}  // namespace psys::cli::layers
