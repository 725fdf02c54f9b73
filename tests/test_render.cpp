// Rendered frames and video assembly (tools/cli/render.*, render_layers.*, video.*). Frames are read back
// with cairo and checked by the colours of a few pixels whose places follow from
// the scene, not against a golden image.
#include <cairo.h>
#include <gtest/gtest.h>
#include <stdlib.h>

#include <algorithm>
#include <array>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <optional>
#include <string>
#include <vector>

#include "cli/render.hpp"
#include "cli/video.hpp"
#include "psys/scene.hpp"

namespace psys::cli {
namespace {

namespace fs = std::filesystem;

// A fresh directory, removed with everything in it at the end of the test.
class TempDir {
 public:
  TempDir() {
    std::string t = (fs::temp_directory_path() / "psys_render_XXXXXX").string();
    if (!::mkdtemp(t.data())) throw std::runtime_error("mkdtemp failed");
    path_ = t;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

struct Colour {
  int r, g, b;
};

// A PNG read back through cairo.
class Image {
 public:
  explicit Image(const fs::path& png) : surface_(cairo_image_surface_create_from_png(png.c_str())) {}
  ~Image() { cairo_surface_destroy(surface_); }
  Image(const Image&) = delete;
  Image& operator=(const Image&) = delete;

  bool ok() const { return cairo_surface_status(surface_) == CAIRO_STATUS_SUCCESS; }
  int width() const { return cairo_image_surface_get_width(surface_); }
  int height() const { return cairo_image_surface_get_height(surface_); }
  // The pixel covering [x, x + 1) x [y, y + 1); the frames are opaque, so
  // premultiplied ARGB is plain RGB.
  Colour at(int x, int y) const {
    const unsigned char* row = cairo_image_surface_get_data(surface_) + y * cairo_image_surface_get_stride(surface_);
    const std::uint32_t v = reinterpret_cast<const std::uint32_t*>(row)[x];
    return {int((v >> 16) & 255), int((v >> 8) & 255), int(v & 255)};
  }
  bool same_pixels(const Image& o) const {
    if (width() != o.width() || height() != o.height()) return false;
    for (int y = 0; y < height(); ++y)
      for (int x = 0; x < width(); ++x) {
        const Colour a = at(x, y), b = o.at(x, y);
        if (a.r != b.r || a.g != b.g || a.b != b.b) return false;
      }
    return true;
  }

 private:
  cairo_surface_t* surface_;
};

// The renderer's palette (cli/palette.hpp), in 8-bit channels.
constexpr Colour kBackground{255, 255, 255};
constexpr Colour kParticle{26, 128, 115};
constexpr Colour kLocked{77, 77, 87};
constexpr Colour kWallLine{64, 64, 71};
constexpr Colour kWallFill{237, 237, 240};

::testing::AssertionResult near(const Colour& got, const Colour& want, int tol = 3) {
  if (std::abs(got.r - want.r) <= tol && std::abs(got.g - want.g) <= tol && std::abs(got.b - want.b) <= tol)
    return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "got (" << got.r << ", " << got.g << ", " << got.b << "), want (" << want.r
                                       << ", " << want.g << ", " << want.b << ")";
}

// The known scene: the box walls; two free particles joined by a spring and a
// locked one, radius 0.1, along y = 0.6; a triangle stretched to 1.5 times its
// rest area left of the origin and one compressed to 0.6 times right of it
// (corners of radius 0.02).
Scene known_scene() {
  Scene s;
  s.name = "known";
  s.add_box_walls();
  s.particles.add({-0.8, 0.6}, Vec2::Zero(), 1.0, 0.1, false);  // 0
  s.particles.add({-0.2, 0.6}, Vec2::Zero(), 1.0, 0.1, false);  // 1
  s.particles.add({0.6, 0.6}, Vec2::Zero(), 1.0, 0.1, true);    // 2, locked
  s.add_spring(0, 1);
  for (const double x : {-0.5, 0.5}) {
    const Index first = s.particles.size();
    s.particles.add({x - 0.3, -0.2}, Vec2::Zero(), 1.0, 0.02, false);
    s.particles.add({x + 0.3, -0.2}, Vec2::Zero(), 1.0, 0.02, false);
    s.particles.add({x, 0.2}, Vec2::Zero(), 1.0, 0.02, false);
    s.add_triangle(first, first + 1, first + 2);
  }
  s.triangles.rest_area[0] /= 1.5;  // now at A / A0 = 1.5: stretched
  s.triangles.rest_area[1] /= 0.6;  // now at A / A0 = 0.6: compressed
  return s;
}

// 320 x 240 px over [-1.6, 1.6] x [-1.2, 1.2]: 100 px per metre, pixel x = 160 + 100 x,
// pixel y = 120 - 100 y (y up).
RenderOptions known_options() {
  RenderOptions o;
  o.width = 320;
  o.height = 240;
  o.view = std::array<double, 4>{-1.6, -1.2, 1.6, 1.2};
  return o;
}

FrameInfo info() { return {"known", "verlet", 0.001, 0.5, 1.25, 500}; }

TEST(Render, KnownSceneHasItsColoursWhereItsElementsAre) {
  TempDir dir;
  const fs::path png = dir.path() / "known.png";
  FrameRenderer r(known_options());
  r.render_png(known_scene(), {}, info(), png);

  // Written atomically: the frame and nothing else.
  EXPECT_EQ(std::distance(fs::directory_iterator(dir.path()), fs::directory_iterator()), 1);
  const Image img(png);
  ASSERT_TRUE(img.ok());
  EXPECT_EQ(img.width(), 320);
  EXPECT_EQ(img.height(), 240);

  const auto p0 = r.to_pixel({-0.8, 0.6});
  EXPECT_DOUBLE_EQ(p0[0], 80.0);
  EXPECT_DOUBLE_EQ(p0[1], 60.0);
  EXPECT_TRUE(near(img.at(80, 60), kParticle)) << "free particle 0";
  EXPECT_TRUE(near(img.at(140, 60), kParticle)) << "free particle 1";
  EXPECT_TRUE(near(img.at(220, 60), kLocked)) << "locked particle";
  EXPECT_TRUE(near(img.at(88, 60), kParticle)) << "inside the disc of radius 10 px";
  EXPECT_TRUE(near(img.at(80, 72), kBackground)) << "just outside that disc";

  // The spring between them: a 1 px grey line on y = 0.6 (rows 59 and 60 half covered).
  const Colour spring = img.at(110, 60);
  EXPECT_LT(spring.r, 245);
  EXPECT_NEAR(spring.r, spring.g, 3);
  EXPECT_NEAR(spring.r, spring.b, 3);

  EXPECT_TRUE(near(img.at(160, 120), kBackground)) << "the origin, between the triangles";
  EXPECT_TRUE(near(img.at(60, 120), kWallLine)) << "left wall x = -1";
  EXPECT_TRUE(near(img.at(259, 120), kWallLine)) << "right wall x = 1";
  EXPECT_TRUE(near(img.at(160, 220), kWallLine)) << "floor y = -1";
  EXPECT_TRUE(near(img.at(20, 120), kWallFill)) << "beyond the left wall";
  EXPECT_TRUE(near(img.at(300, 150), kWallFill)) << "beyond the right wall";

  // Triangle interiors at their centroids (y = -1/15).
  const Colour stretched = img.at(110, 126), compressed = img.at(210, 126);
  EXPECT_GT(stretched.r, 200);
  EXPECT_LT(stretched.g, 100);
  EXPECT_LT(stretched.b, 100);
  EXPECT_GT(compressed.b, 200);
  EXPECT_LT(compressed.r, 100);
}

TEST(Render, StrainColourGrowsWithStrainAndIsWhiteAtRest) {
  TempDir dir;
  std::vector<Colour> seen;
  for (const double ratio : {1.0, 1.1, 1.3}) {
    Scene s = known_scene();
    s.triangles.rest_area[0] = signed_area(s.particles.x[3], s.particles.x[4], s.particles.x[5]) / ratio;
    FrameRenderer r(known_options());
    r.render_png(s, {}, info(), dir.path() / "f.png");
    seen.push_back(Image(dir.path() / "f.png").at(110, 126));
  }
  EXPECT_TRUE(near(seen[0], kBackground)) << "at rest";
  EXPECT_GT(seen[1].r, 240) << "red stays high while green and blue fall";
  EXPECT_LT(seen[1].g, 250);
  EXPECT_GT(seen[1].g, seen[2].g) << "10% is paler than 30%";
}

TEST(Render, ForceArrowsOnlyWhenAsked) {
  TempDir dir;
  const Scene s = known_scene();
  std::vector<Vec2> f(s.particles.x.size(), Vec2::Zero());
  f[0] = Vec2(0.0, -10.0);  // straight down from (80, 60); the largest, so 24 px long (10% of 240)
  FrameRenderer off(known_options());
  off.render_png(s, f, info(), dir.path() / "off.png");
  FrameRenderer none(known_options());
  none.render_png(s, {}, info(), dir.path() / "none.png");
  RenderOptions o = known_options();
  o.show_forces = true;
  FrameRenderer on(o);
  on.render_png(s, f, info(), dir.path() / "on.png");

  const Image img_off(dir.path() / "off.png"), img_none(dir.path() / "none.png"), img_on(dir.path() / "on.png");
  EXPECT_TRUE(img_off.same_pixels(img_none)) << "forces given but not shown change nothing";
  for (int y : {74, 78, 82}) {
    EXPECT_TRUE(near(img_off.at(80, y), kBackground)) << y;
    const Colour c = img_on.at(80, y);
    EXPECT_LT(c.g, 150) << "arrow at row " << y;
    EXPECT_GT(c.b, c.g) << "arrow at row " << y;
  }
  EXPECT_TRUE(near(img_on.at(80, 92), kBackground)) << "the arrow ends at 24 px";
}

TEST(Render, DefaultViewFitsTheFirstFrameAndThenHolds) {
  TempDir dir;
  Scene s;
  s.name = "wide";
  s.add_box_walls();
  s.particles.add({2.5, 0.0}, Vec2::Zero(), 1.0, 0.05, false);
  RenderOptions o;
  o.width = 400;
  o.height = 300;
  FrameRenderer r(o);
  EXPECT_FALSE(r.view());
  r.render_png(s, {}, info(), dir.path() / "a.png");
  ASSERT_TRUE(r.view());
  const auto v = *r.view();
  EXPECT_LT(v[0], -1.0);
  EXPECT_LT(v[1], -1.0);
  EXPECT_GT(v[2], 2.55);
  EXPECT_GT(v[3], 1.0);
  const auto p = r.to_pixel(s.particles.x[0]);
  ASSERT_GE(p[0], 0.0);
  ASSERT_LT(p[0], 400.0);
  EXPECT_TRUE(near(Image(dir.path() / "a.png").at(int(p[0]), int(p[1])), kParticle));

  s.particles.x[0] = Vec2(8.0, 0.0);
  r.render_png(s, {}, info(), dir.path() / "b.png");
  EXPECT_EQ(*r.view(), v) << "the view does not follow later frames";
}

TEST(Render, DragSpringLineAndTarget) {
  TempDir dir;
  Scene s = known_scene();
  // Target moves from (0, -0.8) at t = 0 to (1, -0.8) at t = 1: at t = 0.5 it is at
  // (0.5, -0.8), pixel (210, 200).
  s.drags.particle.push_back(0);
  s.drags.stiffness.push_back(1.0);
  s.drags.damping.push_back(0.0);
  s.drags.path.push_back({{0.0, Vec2(0.0, -0.8)}, {1.0, Vec2(1.0, -0.8)}});
  FrameRenderer r(known_options());
  r.render_png(s, {}, info(), dir.path() / "drag.png");
  const Colour c = Image(dir.path() / "drag.png").at(210, 200);
  EXPECT_GT(c.r, 200) << "orange cross at the target";
  EXPECT_LT(c.b, 100);
}

TEST(Render, SlantedPlaneIsALineAcrossTheView) {
  TempDir dir;
  Scene s;
  s.name = "slanted";
  s.planes.add(1.0, 1.0, 0.0);  // x + y = 0, particles allowed above it
  FrameRenderer r(known_options());
  r.render_png(s, {}, info(), dir.path() / "plane.png");
  const Image img(dir.path() / "plane.png");
  // Pixel (190, 150) has its centre at (0.305, -0.305), on the line; so has (270, 230).
  EXPECT_TRUE(near(img.at(190, 150), kWallLine));
  EXPECT_TRUE(near(img.at(270, 230), kWallLine));
  EXPECT_TRUE(near(img.at(160, 200), kWallFill)) << "below the line: the forbidden side";
  EXPECT_TRUE(near(img.at(200, 60), kBackground)) << "above it";
}

TEST(Render, SubPixelParticlesAreBlendedPixels) {
  TempDir dir;
  Scene s;
  s.name = "dust";
  for (int k = 0; k < 3; ++k) s.particles.add({0.0 + 0.5 * k, 0.0}, Vec2::Zero(), 1.0, 0.001, false);  // 0.1 px
  FrameRenderer r(known_options());
  r.render_png(s, {}, info(), dir.path() / "dust.png");
  const Image img(dir.path() / "dust.png");
  for (const int x : {160, 210, 260}) {
    const Colour c = img.at(x, 120);  // the pixel holding (0.5 k, 0)
    EXPECT_LT(c.r, 230) << x;
    EXPECT_GT(c.r, kParticle.r) << x << ": a share of the particle colour, not all of it";
    EXPECT_GT(c.g, c.r) << x;
    EXPECT_TRUE(near(img.at(x + 1, 120), kBackground)) << x;
  }
}

TEST(Render, BadInput) {
  EXPECT_THROW(FrameRenderer(RenderOptions{0, 100, false, std::nullopt}), std::invalid_argument);
  EXPECT_THROW(FrameRenderer(RenderOptions{100, 100, false, std::array<double, 4>{1, 0, 0, 1}}), std::invalid_argument);
  TempDir dir;
  FrameRenderer r(known_options());
  const Scene s = known_scene();
  const std::vector<Vec2> wrong(2, Vec2::Zero());
  EXPECT_THROW(r.render_png(s, wrong, info(), dir.path() / "x.png"), std::invalid_argument);
  EXPECT_THROW(r.render_png(s, {}, info(), dir.path() / "no" / "such" / "x.png"), std::runtime_error);
}

// Five frames of a particle crossing the box, at an odd size (the MP4 is padded to even).
void write_frames(const fs::path& dir, int count, int first = 0) {
  RenderOptions o;
  o.width = 101;
  o.height = 75;
  FrameRenderer r(o);
  Scene s;
  s.name = "moving";
  s.add_box_walls();
  s.particles.add({-0.8, 0.0}, Vec2::Zero(), 1.0, 0.1, false);
  for (int k = 0; k < count; ++k) {
    s.particles.x[0] = Vec2(-0.8 + 0.4 * k, 0.0);
    r.render_png(s, {}, {"moving", "verlet", 0.01, 0.01 * k, 0.0, k}, frame_path(dir, first + k));
  }
}

std::string head(const fs::path& p, std::size_t n) {
  std::ifstream in(p, std::ios::binary);
  std::string s(n, '\0');
  in.read(s.data(), static_cast<std::streamsize>(n));
  s.resize(static_cast<std::size_t>(in.gcount()));
  return s;
}

TEST(Video, AssemblesMp4AndGif) {
  if (!find_ffmpeg()) GTEST_SKIP() << "ffmpeg is not installed (apt-get install ffmpeg): video assembly not tested";
  TempDir dir;
  write_frames(dir.path(), 5, 1);  // any first number
  std::string why;
  const fs::path mp4 = dir.path() / "video" / "run.mp4", gif = dir.path() / "run.gif";
  ASSERT_TRUE(assemble_video(dir.path(), mp4, 10, why)) << why;
  ASSERT_TRUE(assemble_video(dir.path(), gif, 10, why)) << why;
  ASSERT_TRUE(fs::exists(mp4));
  ASSERT_TRUE(fs::exists(gif));
  EXPECT_GT(fs::file_size(mp4), 0u);
  EXPECT_GT(fs::file_size(gif), 0u);
  EXPECT_EQ(head(mp4, 8).substr(4), "ftyp") << "an ISO media file";
  EXPECT_EQ(head(gif, 6), "GIF89a");
  EXPECT_FALSE(fs::exists(dir.path() / "video" / "run.partial.mp4"));
}

// Sets PATH for the scope of a test, and puts it back.
class PathGuard {
 public:
  explicit PathGuard(const std::string& path) {
    if (const char* old = std::getenv("PATH")) saved_ = old;
    ::setenv("PATH", path.c_str(), 1);
  }
  ~PathGuard() {
    if (saved_)
      ::setenv("PATH", saved_->c_str(), 1);
    else
      ::unsetenv("PATH");
  }

 private:
  std::optional<std::string> saved_;
};

// An executable `ffmpeg` shell script in `bin` with the given body.
void fake_ffmpeg(const fs::path& bin, const std::string& body) {
  const fs::path script = bin / "ffmpeg";
  std::ofstream(script) << "#!/bin/sh\n" << body;
  fs::permissions(script, fs::perms::owner_all);
}

TEST(Video, SaysSoWhenFfmpegIsMissing) {
  TempDir dir, empty;
  write_frames(dir.path(), 2);
  std::string why;
  bool made = true, found = true;
  {
    PathGuard path(empty.path().string());
    made = assemble_video(dir.path(), dir.path() / "run.mp4", 10, why);
    found = find_ffmpeg().has_value();
  }
  EXPECT_FALSE(found);
  EXPECT_FALSE(made);
  EXPECT_NE(why.find("ffmpeg is not installed"), std::string::npos) << why;
  EXPECT_FALSE(fs::exists(dir.path() / "run.mp4"));
}

TEST(Video, ReportsTheTailOfAFailingFfmpeg) {
  TempDir dir, bin;
  write_frames(dir.path(), 2);
  fake_ffmpeg(bin.path(), "echo 'early chatter'\necho 'Error: no such encoder' >&2\nexit 1\n");
  std::string why;
  bool made = true;
  {
    PathGuard path(bin.path().string());
    made = assemble_video(dir.path(), dir.path() / "run.gif", 10, why);
  }
  EXPECT_FALSE(made);
  EXPECT_NE(why.find("ffmpeg failed (exit status 1)"), std::string::npos) << why;
  EXPECT_NE(why.find("Error: no such encoder"), std::string::npos) << why;
  EXPECT_FALSE(fs::exists(dir.path() / "run.gif"));
}

TEST(Video, FallsBackToMpeg4WithoutLibx264) {
  TempDir dir, bin;
  write_frames(dir.path(), 3, 7);
  const fs::path args = bin.path() / "args.txt";
  // Lists no encoders; otherwise records its arguments and writes the output (the last one).
  fake_ffmpeg(bin.path(),
              "for a; do last=$a; done\n"
              "[ \"$2\" = -encoders ] && exit 0\n"
              "printf '%s\\n' \"$@\" > '" +
                  args.string() + "'\n: > \"$last\"\n");
  std::string why;
  bool made = false;
  {
    PathGuard path(bin.path().string());
    made = assemble_video(dir.path(), dir.path() / "run.mp4", 12, why);
  }
  ASSERT_TRUE(made) << why;
  EXPECT_TRUE(fs::exists(dir.path() / "run.mp4"));
  std::ifstream in(args);
  std::vector<std::string> argv;
  for (std::string line; std::getline(in, line);) argv.push_back(line);
  auto after = [&](const std::string& flag) {
    const auto it = std::find(argv.begin(), argv.end(), flag);
    return it != argv.end() && it + 1 != argv.end() ? *(it + 1) : std::string("(none)");
  };
  EXPECT_EQ(after("-c:v"), "mpeg4");
  EXPECT_EQ(after("-pix_fmt"), "yuv420p");
  EXPECT_EQ(after("-framerate"), "12");
  EXPECT_EQ(after("-start_number"), "7");
  EXPECT_EQ(after("-i"), (dir.path() / "frame_%06d.png").string());
}

TEST(Video, RefusesWhatItCannotAssemble) {
  TempDir dir;
  std::string why;
  EXPECT_FALSE(assemble_video(dir.path(), dir.path() / "run.mp4", 10, why));
  EXPECT_NE(why.find("no frames"), std::string::npos) << why;
  write_frames(dir.path(), 2);
  write_frames(dir.path(), 1, 3);  // frames 0, 1, 3
  EXPECT_FALSE(assemble_video(dir.path(), dir.path() / "run.mp4", 10, why));
  EXPECT_NE(why.find("frame_000002.png is missing"), std::string::npos) << why;
  EXPECT_FALSE(assemble_video(dir.path(), dir.path() / "run.avi", 10, why));
  EXPECT_NE(why.find("unsupported video format"), std::string::npos) << why;
  EXPECT_FALSE(assemble_video(dir.path(), dir.path() / "run.gif", 0, why));
}

}  // namespace
}  // namespace psys::cli
