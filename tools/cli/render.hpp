// Rendered frames of a run (PNG, drawn with cairo); their assembly into a video
// is in cli/video.hpp.
//
// A frame shows, back to front: the planes (a line across the view, the side a
// particle may not enter shaded and hatched), the triangles coloured by area
// strain A/A0 - 1 (blue compressed, white at rest, red stretched, full colour at
// +-30%), the springs (thin grey lines), the particles (discs of their radius;
// locked ones dark and outlined), the drag springs (a dashed line from the
// particle to its target, the target a cross), optional force arrows and a
// caption (scene, integrator, dt, step, t, energy) in the top-left corner.
// World y points up. Discs under half a pixel in radius become single pixels
// blended with their coverage, springs under half a pixel are left out, and
// paths are drawn in small batches, so that a million particles take about a
// tenth of a second (most of it the PNG encoding). The header does not expose
// cairo. Each kind of element is one layer (cli/render_layers.hpp).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>

#include "psys/math.hpp"
#include "psys/scene.hpp"

namespace psys::cli {

struct RenderOptions {
  int width = 800, height = 800;  // image size [px]
  bool show_forces = false;       // force arrows (the course framework's "show forces")
  // World box xmin, ymin, xmax, ymax [m], fitted into the image with one scale for x
  // and y and centred (the box grows along the axis that has room to spare).
  // Default: the course box [-1, 1]^2 with a margin of 0.12 m, grown to fit the
  // particles (and drag targets) of the first frame that stick out beyond it; then
  // kept, so that a video does not jump.
  std::optional<std::array<double, 4>> view;
};

// What the caption says.
struct FrameInfo {
  std::string scene, integrator;
  double dt = 0, time = 0, energy = 0;  // [s], [s], total energy [J]
  std::int64_t step = 0;
};

class FrameRenderer {
 public:
  // Throws std::invalid_argument for a size outside [1, 16384] or an empty view box.
  explicit FrameRenderer(RenderOptions o);

  // Draws the scene's current state at info.time (drag targets move with time)
  // and writes it as a PNG of width x height pixels, through a temporary file and
  // a rename, so a reader never sees half a frame. `forces`: one per particle, or
  // empty (no arrows); drawn only with show_forces, the largest a tenth of the
  // image's smaller side long, and on at most one particle per 256 pixels of image
  // (every k-th particle beyond that; the caption then says so). Throws
  // std::invalid_argument if `forces` has another size, std::runtime_error if the
  // file cannot be written (its directory must exist).
  void render_png(const Scene& scene, std::span<const Vec2> forces, const FrameInfo& info,
                  const std::filesystem::path& png);

  // The view box in use: the option's, or the one the first frame chose (nullopt
  // before it).
  const std::optional<std::array<double, 4>>& view() const { return view_; }
  // Where a world point lands in the image, in pixels from the top-left corner
  // (pixel (i, j) covers [i, i + 1) x [j, j + 1)). Requires view().
  std::array<double, 2> to_pixel(const Vec2& world) const;

 private:
  RenderOptions opt_;
  std::optional<std::array<double, 4>> view_;
  double scale_ = 1.0, x0_ = 0.0, y0_ = 0.0;  // px = x0 + scale x, py = y0 - scale y
  void set_view(const std::array<double, 4>& v);
};

// Frame file name in a frame directory: frame_%06d.png.
std::filesystem::path frame_path(const std::filesystem::path& dir, std::int64_t frame);

}  // namespace psys::cli
