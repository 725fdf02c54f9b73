#include "viewer/gl_renderer.hpp"

#include "cli/palette.hpp"

#define GL_GLEXT_PROTOTYPES 1
#include <GL/gl.h>
#include <GL/glext.h>
#include <cairo.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <string>

namespace psys::viewer {

namespace {

using namespace cli::palette;

// clip = world * u_view.xy + u_view.zw
constexpr const char* kLineVs = R"(#version 330 core
layout(location = 0) in vec2 a_pos;
uniform vec4 u_view;
void main() { gl_Position = vec4(a_pos * u_view.xy + u_view.zw, 0.0, 1.0); }
)";
constexpr const char* kLineFs = R"(#version 330 core
uniform vec3 u_colour;
out vec4 o_colour;
void main() { o_colour = vec4(u_colour, 1.0); }
)";

// Triangles: the strain of primitive k is texel k of a buffer texture.
constexpr const char* kTriFs = R"(#version 330 core
uniform samplerBuffer u_strain;
uniform float u_strain_full;
uniform vec3 u_rest, u_compressed, u_stretched;
out vec4 o_colour;
void main() {
  float t = clamp(texelFetch(u_strain, gl_PrimitiveID).r / u_strain_full, -1.0, 1.0);
  vec3 c = t < 0.0 ? mix(u_rest, u_compressed, -t) : mix(u_rest, u_stretched, t);
  o_colour = vec4(c, 1.0);
}
)";

// Particles: one quad per instance (gl_VertexID 0..3 as a strip), one pixel wider
// than the disc for the antialiased edge; a disc under half a pixel is drawn one
// pixel wide with its coverage as opacity (at least 0.25), as the PNG renderer.
constexpr const char* kParticleVs = R"(#version 330 core
layout(location = 0) in vec2 a_pos;
layout(location = 1) in vec2 a_radius_locked;
uniform vec4 u_view;
uniform float u_scale;
out vec2 v_px;
out float v_half;
out float v_rpx;
flat out float v_locked;
void main() {
  v_half = 0.0;
  vec2 corner = vec2((gl_VertexID & 1) != 0 ? 1.0 : -1.0, (gl_VertexID & 2) != 0 ? 1.0 : -1.0);
  v_rpx = a_radius_locked.x * u_scale;
  v_locked = a_radius_locked.y;
  float half_px = max(v_rpx, 0.5) + 1.0;
  v_px = corner * half_px;
  gl_Position = vec4((a_pos + corner * (half_px / u_scale)) * u_view.xy + u_view.zw, 0.0, 1.0);
}
)";
// The same as one point each (gl_PointSize): a quarter of the vertices, which
// matters for a software rasteriser; used while the largest disc fits the
// implementation's largest point.
constexpr const char* kPointVs = R"(#version 330 core
layout(location = 0) in vec2 a_pos;
layout(location = 1) in vec2 a_radius_locked;
uniform vec4 u_view;
uniform float u_scale;
out vec2 v_px;
out float v_half;
out float v_rpx;
flat out float v_locked;
void main() {
  v_px = vec2(0.0);
  v_rpx = a_radius_locked.x * u_scale;
  v_locked = a_radius_locked.y;
  v_half = max(v_rpx, 0.5) + 1.0;
  gl_PointSize = 2.0 * v_half;
  gl_Position = vec4(a_pos * u_view.xy + u_view.zw, 0.0, 1.0);
}
)";
// Both particle programs: the disc, its edge and the sub-pixel coverage, from
// the pixel offset to the centre (interpolated for quads, from gl_PointCoord for
// points).
constexpr const char* kParticleFs = R"(#version 330 core
in vec2 v_px;
in float v_half;
in float v_rpx;
flat in float v_locked;
uniform bool u_points;
uniform vec3 u_fill, u_edge, u_locked_fill, u_locked_edge;
out vec4 o_colour;
void main() {
  vec2 px = u_points ? (2.0 * gl_PointCoord - 1.0) * v_half : v_px;
  float d = length(px);
  float r = max(v_rpx, 0.5);
  float alpha = clamp(r + 0.5 - d, 0.0, 1.0);
  if (alpha <= 0.0) discard;
  bool locked = v_locked > 0.5;
  vec3 fill = locked ? u_locked_fill : u_fill;
  vec3 edge = locked ? u_locked_edge : u_edge;
  vec3 c = v_rpx >= 2.5 ? mix(fill, edge, clamp(d - (v_rpx - 1.5), 0.0, 1.0)) : fill;
  float cover = v_rpx < 0.5 ? clamp(3.14159265 * v_rpx * v_rpx, 0.25, 1.0) : 1.0;
  o_colour = vec4(c, alpha * cover);
}
)";

// Force arrows: 6 vertices an instance as GL_LINES: the shaft and the two sides
// of the head.
constexpr const char* kArrowVs = R"(#version 330 core
layout(location = 0) in vec2 a_pos;
layout(location = 1) in vec2 a_force;
uniform vec4 u_view;
uniform float u_scale;
uniform float u_force_scale;
void main() {
  vec2 tip = a_pos + a_force * u_force_scale;
  vec2 d = tip - a_pos;
  float len = length(d);
  vec2 u = len > 0.0 ? d / len : vec2(0.0);
  vec2 n = vec2(-u.y, u.x);
  float head = min(0.3 * len, 8.0 / u_scale);
  vec2 p = tip;
  if (gl_VertexID == 0) p = a_pos;
  else if (gl_VertexID == 2) p = tip - head * u + 0.5 * head * n;
  else if (gl_VertexID == 4) p = tip - head * u - 0.5 * head * n;
  gl_Position = vec4(p * u_view.xy + u_view.zw, 0.0, 1.0);
}
)";

// Walls, hatching, the drag spring: a few coloured vertices.
constexpr const char* kColourVs = R"(#version 330 core
layout(location = 0) in vec2 a_pos;
layout(location = 1) in vec3 a_colour;
uniform vec4 u_view;
out vec3 v_colour;
void main() {
  v_colour = a_colour;
  gl_Position = vec4(a_pos * u_view.xy + u_view.zw, 0.0, 1.0);
}
)";
constexpr const char* kColourFs = R"(#version 330 core
in vec3 v_colour;
out vec4 o_colour;
void main() { o_colour = vec4(v_colour, 1.0); }
)";

unsigned compile(GLenum kind, const char* src) {
  const GLuint s = glCreateShader(kind);
  glShaderSource(s, 1, &src, nullptr);
  glCompileShader(s);
  GLint ok = 0;
  glGetShaderiv(s, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[2048];
    glGetShaderInfoLog(s, sizeof log, nullptr, log);
    glDeleteShader(s);
    throw std::runtime_error(std::string("viewer: shader does not compile: ") + log);
  }
  return s;
}

void set_view(GLuint prog, const DrawArea& a, const ViewTransform& v) {
  const double W = a.fb_width, H = a.fb_height;
  glUniform4f(glGetUniformLocation(prog, "u_view"), float(2.0 * v.scale / W), float(2.0 * v.scale / H),
              float(2.0 * v.x0 / W - 1.0), float(1.0 - 2.0 * v.y0 / H));
  const GLint scale = glGetUniformLocation(prog, "u_scale");
  if (scale >= 0) glUniform1f(scale, float(v.scale));
}

void set_colour(GLuint prog, const char* name, const Rgb& c) {
  glUniform3f(glGetUniformLocation(prog, name), float(c.r), float(c.g), float(c.b));
}

// Uploads `data` into `buffer`, letting the driver orphan the old storage (no
// stall on a buffer the GPU may still read).
template <class T>
void upload_buffer(GLenum target, GLuint buffer, const std::vector<T>& data) {
  glBindBuffer(target, buffer);
  glBufferData(target, GLsizeiptr(data.size() * sizeof(T)), data.empty() ? nullptr : data.data(), GL_STREAM_DRAW);
}

}  // namespace

unsigned GlRenderer::program(const char* vs, const char* fs) {
  const GLuint v = compile(GL_VERTEX_SHADER, vs);
  GLuint f = 0;
  try {
    f = compile(GL_FRAGMENT_SHADER, fs);
  } catch (...) {
    glDeleteShader(v);
    throw;
  }
  const GLuint p = glCreateProgram();
  glAttachShader(p, v);
  glAttachShader(p, f);
  glLinkProgram(p);
  glDeleteShader(v);
  glDeleteShader(f);
  GLint ok = 0;
  glGetProgramiv(p, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[2048];
    glGetProgramInfoLog(p, sizeof log, nullptr, log);
    glDeleteProgram(p);
    throw std::runtime_error(std::string("viewer: shaders do not link: ") + log);
  }
  return p;
}

GlRenderer::GlRenderer() {
  try {  // no destructor runs if the constructor throws: the programs built so far go here
    particle_prog_ = program(kParticleVs, kParticleFs);
    point_prog_ = program(kPointVs, kParticleFs);
    line_prog_ = program(kLineVs, kLineFs);
    tri_prog_ = program(kLineVs, kTriFs);
    arrow_prog_ = program(kArrowVs, kLineFs);
    colour_prog_ = program(kColourVs, kColourFs);
  } catch (...) {
    for (GLuint p : {particle_prog_, point_prog_, line_prog_, tri_prog_, arrow_prog_})
      glDeleteProgram(p);  // 0: ignored
    throw;
  }
  GLfloat range[2] = {1.0f, 1.0f};
  glGetFloatv(GL_ALIASED_POINT_SIZE_RANGE, range);
  max_point_size_ = range[1];

  GLuint buffers[8];
  glGenBuffers(8, buffers);
  pos_vbo_ = buffers[0], attr_vbo_ = buffers[1], force_vbo_ = buffers[2], colour_vbo_ = buffers[3];
  spring_ebo_ = buffers[4], tri_ebo_ = buffers[5], strain_vbo_ = buffers[6];
  glDeleteBuffers(1, &buffers[7]);
  GLuint vaos[6];
  glGenVertexArrays(6, vaos);
  particle_vao_ = vaos[0], spring_vao_ = vaos[1], tri_vao_ = vaos[2], arrow_vao_ = vaos[3], colour_vao_ = vaos[4];
  point_vao_ = vaos[5];
  // Points: the same two attributes per vertex.
  glBindVertexArray(point_vao_);
  glBindBuffer(GL_ARRAY_BUFFER, pos_vbo_);
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 2, GL_FLOAT, GL_FALSE, 0, nullptr);
  glBindBuffer(GL_ARRAY_BUFFER, attr_vbo_);
  glEnableVertexAttribArray(1);
  glVertexAttribPointer(1, 2, GL_FLOAT, GL_FALSE, 0, nullptr);

  // Particles: position and (radius, locked) per instance.
  glBindVertexArray(particle_vao_);
  glBindBuffer(GL_ARRAY_BUFFER, pos_vbo_);
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 2, GL_FLOAT, GL_FALSE, 0, nullptr);
  glVertexAttribDivisor(0, 1);
  glBindBuffer(GL_ARRAY_BUFFER, attr_vbo_);
  glEnableVertexAttribArray(1);
  glVertexAttribPointer(1, 2, GL_FLOAT, GL_FALSE, 0, nullptr);
  glVertexAttribDivisor(1, 1);
  // Springs and triangles: the same positions as vertices, with their index buffers.
  for (auto [vao, ebo] : {std::pair{spring_vao_, spring_ebo_}, std::pair{tri_vao_, tri_ebo_}}) {
    glBindVertexArray(vao);
    glBindBuffer(GL_ARRAY_BUFFER, pos_vbo_);
    glEnableVertexAttribArray(0);
    glVertexAttribPointer(0, 2, GL_FLOAT, GL_FALSE, 0, nullptr);
    glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, ebo);
  }
  glBindVertexArray(colour_vao_);
  glBindBuffer(GL_ARRAY_BUFFER, colour_vbo_);
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 2, GL_FLOAT, GL_FALSE, 5 * sizeof(float), nullptr);
  glEnableVertexAttribArray(1);
  glVertexAttribPointer(1, 3, GL_FLOAT, GL_FALSE, 5 * sizeof(float), reinterpret_cast<void*>(2 * sizeof(float)));
  // Arrows: position and force per instance, packed (draw() picks the particles).
  glBindVertexArray(arrow_vao_);
  glBindBuffer(GL_ARRAY_BUFFER, force_vbo_);
  glEnableVertexAttribArray(0);
  glVertexAttribPointer(0, 2, GL_FLOAT, GL_FALSE, 4 * sizeof(float), nullptr);
  glVertexAttribDivisor(0, 1);
  glEnableVertexAttribArray(1);
  glVertexAttribPointer(1, 2, GL_FLOAT, GL_FALSE, 4 * sizeof(float), reinterpret_cast<void*>(2 * sizeof(float)));
  glVertexAttribDivisor(1, 1);
  glBindVertexArray(0);

  glGenTextures(1, &strain_tex_);
  glBindTexture(GL_TEXTURE_BUFFER, strain_tex_);
  glBindBuffer(GL_TEXTURE_BUFFER, strain_vbo_);
  glBufferData(GL_TEXTURE_BUFFER, sizeof(float), nullptr, GL_STREAM_DRAW);
  glTexBuffer(GL_TEXTURE_BUFFER, GL_R32F, strain_vbo_);
  glBindTexture(GL_TEXTURE_BUFFER, 0);
}

GlRenderer::~GlRenderer() {
  const GLuint buffers[] = {pos_vbo_, attr_vbo_, force_vbo_, colour_vbo_, spring_ebo_, tri_ebo_, strain_vbo_};
  glDeleteBuffers(GLsizei(std::size(buffers)), buffers);
  const GLuint vaos[] = {particle_vao_, spring_vao_, tri_vao_, arrow_vao_, colour_vao_, point_vao_};
  glDeleteVertexArrays(GLsizei(std::size(vaos)), vaos);
  glDeleteTextures(1, &strain_tex_);
  for (GLuint p : {particle_prog_, point_prog_, line_prog_, tri_prog_, arrow_prog_, colour_prog_}) glDeleteProgram(p);
}

void GlRenderer::upload(const Frame& f) {
  if (f.topology != topology_) {
    upload_buffer(GL_ARRAY_BUFFER, attr_vbo_, f.radius_locked);
    glBindVertexArray(0);  // element buffers bind to the current VAO: bind through each VAO
    glBindVertexArray(spring_vao_);
    upload_buffer(GL_ELEMENT_ARRAY_BUFFER, spring_ebo_, f.springs);
    glBindVertexArray(tri_vao_);
    upload_buffer(GL_ELEMENT_ARRAY_BUFFER, tri_ebo_, f.triangles);
    glBindVertexArray(0);
    max_radius_ = 0.0f;
    for (std::size_t i = 0; i < f.radius_locked.size(); i += 2) max_radius_ = std::max(max_radius_, f.radius_locked[i]);
    spring_indices_ = f.springs.size();
    tri_indices_ = f.triangles.size();
    topology_ = f.topology;
  }
  upload_buffer(GL_ARRAY_BUFFER, pos_vbo_, f.x);
  particles_ = f.x.size() / 2;
  if (!f.strain.empty()) {
    glBindBuffer(GL_TEXTURE_BUFFER, strain_vbo_);
    glBufferData(GL_TEXTURE_BUFFER, GLsizeiptr(f.strain.size() * sizeof(float)), f.strain.data(), GL_STREAM_DRAW);
  }
  ++uploads_;  // the arrows are packed from it when drawn
}

// A frame is drawn in layers, bottom to top, one function each (as the PNG
// renderer, cli/render_layers.cpp): walls, triangles by strain, springs,
// particles, the drag spring, force arrows.
void GlRenderer::draw(const Frame& f, const DrawArea& a, const ViewTransform& v) {
  draw_calls_ = 0;
  begin_canvas(a);
  const ColourRanges colour = pack_colour_vertices(f, a, v);
  draw_walls(colour, a, v);
  draw_triangles(a, v);
  draw_springs(a, v);
  draw_particles(a, v);
  draw_drag_spring(colour);
  draw_force_arrows(f, a, v);
  glBindVertexArray(0);
  glUseProgram(0);
  glDisable(GL_SCISSOR_TEST);
}

void GlRenderer::begin_canvas(const DrawArea& a) {
  glViewport(0, 0, a.fb_width, a.fb_height);
  glEnable(GL_SCISSOR_TEST);
  glScissor(a.x, a.fb_height - a.y - a.height, a.width, a.height);  // GL counts rows from the bottom
  glClearColor(1.0f, 1.0f, 1.0f, 1.0f);
  glClear(GL_COLOR_BUFFER_BIT);
  glDisable(GL_DEPTH_TEST);
  glEnable(GL_BLEND);
  glBlendFunc(GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA);
}

GlRenderer::ColourRanges GlRenderer::pack_colour_vertices(const Frame& f, const DrawArea& a, const ViewTransform& v) {
  // The canvas in world coordinates.
  const Vec2 lo = v.to_world(a.x, a.y + a.height), hi = v.to_world(a.x + a.width, a.y);
  const Vec2 centre = 0.5 * (lo + hi);
  const double reach = (hi - lo).norm();  // longer than any line across the canvas

  // Walls: the forbidden side filled, hatched along the line, then the line (as cli/render.cpp).
  colour_vertices_.clear();
  auto vertex = [&](const Vec2& p, const Rgb& c) {
    colour_vertices_.insert(colour_vertices_.end(), {float(p.x()), float(p.y()), float(c.r), float(c.g), float(c.b)});
  };
  struct Line {
    Vec2 q, n, t;
    double depth;  // how far the forbidden side is filled from the line
  };
  std::vector<Line> lines;
  for (const auto& pl : f.planes) {
    const Vec2 n(pl[0], pl[1]);
    const double d = n.dot(centre) + pl[2];  // signed distance of the canvas centre
    if (d > reach) continue;                 // the whole canvas is allowed
    lines.push_back({centre - d * n, n, Vec2(-n.y(), n.x()), std::abs(d) + 2 * reach});
  }
  for (const Line& l : lines) {
    const Vec2 a0 = l.q + reach * l.t, a1 = l.q - reach * l.t, b0 = a0 - l.depth * l.n, b1 = a1 - l.depth * l.n;
    for (const Vec2& p : {a0, a1, b1, a0, b1, b0}) vertex(p, kWallFill);
  }
  ColourRanges r;
  r.fill = colour_vertices_.size() / 5;
  const double spacing = 9.0 / v.scale, tick = 7.0 / v.scale;  // [px] as world lengths
  for (const Line& l : lines) {
    for (double s = -reach; s <= reach; s += spacing) {
      const Vec2 p = l.q + s * l.t;
      vertex(p, kWallHatch);
      vertex(p + tick * (l.t - l.n), kWallHatch);
    }
  }
  r.hatch = colour_vertices_.size() / 5 - r.fill;
  for (const Line& l : lines) {
    vertex(l.q + reach * l.t, kWallLine);
    vertex(l.q - reach * l.t, kWallLine);
  }
  r.wall_line = colour_vertices_.size() / 5 - r.fill - r.hatch;
  // The drag spring: a line from the particle to its target, the target a cross.
  if (f.drag) {
    const Vec2 from(f.drag_from[0], f.drag_from[1]), to(f.drag_to[0], f.drag_to[1]);
    const double c = 6.0 / v.scale;
    for (const Vec2& p :
         {from, to, Vec2(to + Vec2(-c, -c)), Vec2(to + Vec2(c, c)), Vec2(to + Vec2(-c, c)), Vec2(to + Vec2(c, -c))})
      vertex(p, kDrag);
    r.drag = 6;
  }
  upload_buffer(GL_ARRAY_BUFFER, colour_vbo_, colour_vertices_);
  return r;
}

// Walls: the forbidden side filled, hatched along the line, then the line.
void GlRenderer::draw_walls(const ColourRanges& r, const DrawArea& a, const ViewTransform& v) {
  glUseProgram(colour_prog_);
  set_view(colour_prog_, a, v);
  glBindVertexArray(colour_vao_);
  if (r.fill > 0) glDrawArrays(GL_TRIANGLES, 0, GLsizei(r.fill)), ++draw_calls_;
  glLineWidth(1.0f);
  if (r.hatch > 0) glDrawArrays(GL_LINES, GLint(r.fill), GLsizei(r.hatch)), ++draw_calls_;
  glLineWidth(2.0f);
  if (r.wall_line > 0) glDrawArrays(GL_LINES, GLint(r.fill + r.hatch), GLsizei(r.wall_line)), ++draw_calls_;
  glLineWidth(1.0f);
}

// Triangles coloured by their strain.
void GlRenderer::draw_triangles(const DrawArea& a, const ViewTransform& v) {
  if (tri_indices_ == 0) return;
  glUseProgram(tri_prog_);
  set_view(tri_prog_, a, v);
  glActiveTexture(GL_TEXTURE0);
  glBindTexture(GL_TEXTURE_BUFFER, strain_tex_);
  glUniform1i(glGetUniformLocation(tri_prog_, "u_strain"), 0);
  glUniform1f(glGetUniformLocation(tri_prog_, "u_strain_full"), float(kStrainFull));
  set_colour(tri_prog_, "u_rest", kBackground);
  set_colour(tri_prog_, "u_compressed", kCompressed);
  set_colour(tri_prog_, "u_stretched", kStretched);
  glBindVertexArray(tri_vao_);
  glDrawElements(GL_TRIANGLES, GLsizei(tri_indices_), GL_UNSIGNED_INT, nullptr);
  ++draw_calls_;
}

void GlRenderer::draw_springs(const DrawArea& a, const ViewTransform& v) {
  if (spring_indices_ == 0) return;
  glUseProgram(line_prog_);
  set_view(line_prog_, a, v);
  set_colour(line_prog_, "u_colour", kSpring);
  glBindVertexArray(spring_vao_);
  glDrawElements(GL_LINES, GLsizei(spring_indices_), GL_UNSIGNED_INT, nullptr);
  ++draw_calls_;
}

void GlRenderer::draw_particles(const DrawArea& a, const ViewTransform& v) {
  if (particles_ == 0) return;
  // Points while the largest disc (and its edge pixel) fits the largest point size.
  const bool points = 2.0 * (double(max_radius_) * v.scale + 1.5) <= double(max_point_size_);
  const GLuint prog = points ? point_prog_ : particle_prog_;
  glUseProgram(prog);
  set_view(prog, a, v);
  glUniform1i(glGetUniformLocation(prog, "u_points"), prog == point_prog_ ? 1 : 0);
  set_colour(prog, "u_fill", kParticle);
  set_colour(prog, "u_edge", kParticleEdge);
  set_colour(prog, "u_locked_fill", kLocked);
  set_colour(prog, "u_locked_edge", kLockedEdge);
  if (points) {
    glEnable(GL_PROGRAM_POINT_SIZE);
    glBindVertexArray(point_vao_);
    glDrawArrays(GL_POINTS, 0, GLsizei(particles_));
    glDisable(GL_PROGRAM_POINT_SIZE);
  } else {
    glBindVertexArray(particle_vao_);
    glDrawArraysInstanced(GL_TRIANGLE_STRIP, 0, 4, GLsizei(particles_));
  }
  ++draw_calls_;
}

// The drag spring, over the particles: a line from the particle to its target, the target a cross.
void GlRenderer::draw_drag_spring(const ColourRanges& r) {
  if (r.drag == 0) return;
  glUseProgram(colour_prog_);
  glBindVertexArray(colour_vao_);
  glLineWidth(2.0f);
  glDrawArrays(GL_LINES, GLint(r.fill + r.hatch + r.wall_line), GLsizei(r.drag));
  glLineWidth(1.0f);
  ++draw_calls_;
}

// Force arrows: every k-th particle, so that they do not blur into a crowd;
// packed here and uploaded alone (a stride of k would pass GL's limit).
void GlRenderer::draw_force_arrows(const Frame& f, const DrawArea& a, const ViewTransform& v) {
  if (f.forces.empty() || f.forces.size() != 2 * particles_ || f.x.size() != 2 * particles_) return;
  const double area_px = double(a.width) * double(a.height);
  const std::size_t max_arrows = std::max<std::size_t>(1, std::size_t(area_px / kPixelsPerArrow));
  const std::size_t stride = (particles_ + max_arrows - 1) / max_arrows;
  if (arrows_upload_ != uploads_ || arrows_stride_ != stride) {  // a new frame or canvas
    arrows_.clear();
    arrows_fmax_ = 0.0f;
    for (std::size_t i = 0; i < particles_; i += stride) {
      arrows_.insert(arrows_.end(), {f.x[2 * i], f.x[2 * i + 1], f.forces[2 * i], f.forces[2 * i + 1]});
      arrows_fmax_ = std::max(arrows_fmax_, std::hypot(f.forces[2 * i], f.forces[2 * i + 1]));
    }
    upload_buffer(GL_ARRAY_BUFFER, force_vbo_, arrows_);
    arrows_upload_ = uploads_, arrows_stride_ = stride;
  }
  const float fmax = arrows_fmax_;
  const std::size_t count = arrows_.size() / 4;
  if (!(fmax > 0.0f && std::isfinite(fmax))) return;
  // The largest arrow a tenth of the canvas's smaller side.
  const double longest = 0.1 * std::min(a.width, a.height) / v.scale;
  glBindVertexArray(arrow_vao_);
  glUseProgram(arrow_prog_);
  set_view(arrow_prog_, a, v);
  set_colour(arrow_prog_, "u_colour", kForce);
  glUniform1f(glGetUniformLocation(arrow_prog_, "u_force_scale"), float(longest / fmax));
  glLineWidth(1.5f);
  glDrawArraysInstanced(GL_LINES, 0, 6, GLsizei(count));
  glLineWidth(1.0f);
  ++draw_calls_;
}

void write_screenshot(int width, int height, const std::filesystem::path& png) {
  std::vector<unsigned char> rgba(std::size_t(width) * std::size_t(height) * 4);
  glPixelStorei(GL_PACK_ALIGNMENT, 1);
  glReadBuffer(GL_BACK);
  glReadPixels(0, 0, width, height, GL_RGBA, GL_UNSIGNED_BYTE, rgba.data());
  cairo_surface_t* s = cairo_image_surface_create(CAIRO_FORMAT_RGB24, width, height);
  std::unique_ptr<cairo_surface_t, decltype(&cairo_surface_destroy)> surface(s, &cairo_surface_destroy);
  if (cairo_surface_status(s) != CAIRO_STATUS_SUCCESS) throw std::runtime_error("screenshot: cannot create an image");
  cairo_surface_flush(s);
  unsigned char* data = cairo_image_surface_get_data(s);
  const int stride = cairo_image_surface_get_stride(s);
  for (int y = 0; y < height; ++y) {
    const unsigned char* src =
        rgba.data() + std::size_t(height - 1 - y) * std::size_t(width) * 4;  // GL: bottom row first
    auto* dst = reinterpret_cast<std::uint32_t*>(data + std::ptrdiff_t(y) * stride);
    for (int x = 0; x < width; ++x, src += 4)
      dst[x] = 0xff000000u | (std::uint32_t(src[0]) << 16) | (std::uint32_t(src[1]) << 8) | std::uint32_t(src[2]);
  }
  cairo_surface_mark_dirty(s);
  std::filesystem::path tmp = png;
  tmp += ".tmp";
  const cairo_status_t st = cairo_surface_write_to_png(s, tmp.c_str());
  if (st != CAIRO_STATUS_SUCCESS)
    throw std::runtime_error(png.string() + ": cannot write the screenshot (" + cairo_status_to_string(st) + ")");
  std::filesystem::rename(tmp, png);
}

}  // namespace psys::viewer
