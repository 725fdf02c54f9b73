// Draws a Frame with OpenGL 3.3 core, in a fixed number of draw calls whatever
// the scene's size: the particle positions are one vertex buffer (uploaded once a
// frame) that serves as per-instance data for the particles (one instanced draw of
// a quad each, the disc cut out in the fragment shader; one GL_POINTS draw while
// the discs fit the largest point size, a quarter of the vertices) and as vertices for the
// springs (one indexed GL_LINES draw) and the triangles (one indexed draw, the
// strain colour looked up per primitive from a buffer texture). Force arrows are
// one instanced draw (6 vertices an arrow, the arrows packed on the CPU from every
// k-th particle). Index buffers are uploaded only when the topology changes.
// Walls, drag line and target are a few immediate vertices.
//
// Colours and conventions follow the PNG renderer (cli/render.hpp): white
// background, the forbidden side of a plane shaded and hatched, triangles white
// at rest towards blue (compressed) or red (stretched), full at +-30%, grey
// springs, teal particles outlined once a few pixels wide, locked ones dark, the
// drag spring orange to a cross at its target, force arrows purple.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <vector>

#include "psys/math.hpp"
#include "viewer/sim_worker.hpp"

namespace psys::viewer {

// World to framebuffer pixels (from the top-left corner): px = x0 + scale x,
// py = y0 - scale y.
struct ViewTransform {
  double scale = 1.0, x0 = 0.0, y0 = 0.0;
  Vec2 to_world(double px, double py) const { return {(px - x0) / scale, (y0 - py) / scale}; }
  std::array<double, 2> to_pixel(const Vec2& w) const { return {x0 + scale * w.x(), y0 - scale * w.y()}; }
};

struct DrawArea {
  int fb_width = 1, fb_height = 1;          // the whole framebuffer [px]
  int x = 0, y = 0, width = 1, height = 1;  // the canvas within it, y from the top [px]
};

class GlRenderer {
 public:
  GlRenderer();  // needs a current OpenGL 3.3 core context; throws if a shader does not build
  ~GlRenderer();
  GlRenderer(const GlRenderer&) = delete;
  GlRenderer& operator=(const GlRenderer&) = delete;

  // Uploads the frame's arrays (the topology only when its version changed).
  void upload(const Frame& f);
  // Draws the last uploaded frame into the canvas.
  void draw(const Frame& f, const DrawArea& area, const ViewTransform& view);
  // Draw calls of the last draw() (to show that they do not grow with the scene).
  int draw_calls() const { return draw_calls_; }

 private:
  unsigned program(const char* vs, const char* fs);
  // draw()'s layers, in its order. The walls and the drag spring share one vertex
  // buffer: the ranges of its parts.
  struct ColourRanges {
    std::size_t fill = 0, hatch = 0, wall_line = 0, drag = 0;
  };
  void begin_canvas(const DrawArea& a);
  ColourRanges pack_colour_vertices(const Frame& f, const DrawArea& a, const ViewTransform& v);
  void draw_walls(const ColourRanges& r, const DrawArea& a, const ViewTransform& v);
  void draw_triangles(const DrawArea& a, const ViewTransform& v);
  void draw_springs(const DrawArea& a, const ViewTransform& v);
  void draw_particles(const DrawArea& a, const ViewTransform& v);
  void draw_drag_spring(const ColourRanges& r);
  void draw_force_arrows(const Frame& f, const DrawArea& a, const ViewTransform& v);
  unsigned particle_prog_ = 0, point_prog_ = 0, line_prog_ = 0, tri_prog_ = 0, arrow_prog_ = 0, colour_prog_ = 0;
  unsigned particle_vao_ = 0, spring_vao_ = 0, tri_vao_ = 0, arrow_vao_ = 0, colour_vao_ = 0, point_vao_ = 0;
  unsigned pos_vbo_ = 0, attr_vbo_ = 0, force_vbo_ = 0, colour_vbo_ = 0;
  unsigned spring_ebo_ = 0, tri_ebo_ = 0, strain_vbo_ = 0, strain_tex_ = 0;
  std::uint64_t topology_ = 0;
  std::size_t particles_ = 0, spring_indices_ = 0, tri_indices_ = 0;
  float max_radius_ = 0.0f;             // of any particle [m]
  float max_point_size_ = 1.0f;         // the implementation's largest point [px]
  std::vector<float> colour_vertices_;  // x, y, r, g, b
  std::uint64_t uploads_ = 0;           // frames uploaded
  // The arrows drawn (x, y, fx, fy each), packed from upload uploads_ with that stride.
  std::vector<float> arrows_;
  std::uint64_t arrows_upload_ = ~std::uint64_t(0);
  std::size_t arrows_stride_ = 0;
  float arrows_fmax_ = 0.0f;
  int draw_calls_ = 0;
};

// Reads the framebuffer (after drawing, before the swap) and writes it as a PNG
// through a temporary file and a rename. Throws std::runtime_error on failure.
void write_screenshot(int width, int height, const std::filesystem::path& png);

}  // namespace psys::viewer
