// The ParaView export (tools/cli/vtk_output.cpp). ParaView's readers are not
// installed, so tests/check_vtk.py (python3's xml.etree and struct) checks every
// file against the VTK XML format and decodes it; these tests compare what it
// decoded with the scenes that were written, bit for bit.
#include "cli/vtk_output.hpp"
#include "psys/atomic_file.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <bit>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "psys/presets.hpp"
#include "psys/simulation.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace psys::cli {
namespace {

class Vtk : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("psys_vtk_" + std::to_string(::getpid()) + "_" +
                                        std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  struct Checked {
    int code;
    json out;
    std::string err;
  };
  // Runs tests/check_vtk.py on `files`: exit code, its JSON (if it succeeded), stderr.
  Checked run_checker(const std::vector<fs::path>& files) const {
    std::string cmd = "/usr/bin/python3 '" + std::string(PSYS_SOURCE_DIR) + "/tests/check_vtk.py'";
    for (const auto& f : files) cmd += " '" + f.string() + "'";
    cmd += " > '" + (dir_ / "check.json").string() + "' 2> '" + (dir_ / "check.err").string() + "'";
    const int status = std::system(cmd.c_str());
    Checked r{WIFEXITED(status) ? WEXITSTATUS(status) : -1, {}, read(dir_ / "check.err")};
    if (r.code == 0) r.out = json::parse(read(dir_ / "check.json"));
    return r;
  }
  // The checker's decoding of `files`, which must all be valid.
  json check(const std::vector<fs::path>& files) const {
    Checked r = run_checker(files);
    EXPECT_EQ(r.code, 0) << r.err;
    return r.out;
  }
  json check(const fs::path& file) const {
    json all = check(std::vector<fs::path>{file});
    return all.is_null() ? all : all[file.string()];
  }

  static std::string read(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
  }
  static void write(const fs::path& p, const std::string& text) {
    std::ofstream(p, std::ios::binary | std::ios::trunc) << text;
  }
  static std::size_t tmp_files(const fs::path& dir) {
    std::size_t n = 0;
    for (const auto& e : fs::directory_iterator(dir))
      if (e.path().filename().string().find(".tmp") != std::string::npos) ++n;
    return n;
  }

  fs::path dir_;
};

// Bytes before the appended data: the XML up to and including the '_'.
std::size_t xml_bytes(const std::string& file) {
  const std::string_view start = "<AppendedData encoding=\"raw\">\n   _";
  return file.find(start) + start.size();
}

std::uint64_t bits(double v) { return std::bit_cast<std::uint64_t>(v); }

// `a` (a decoded array) is `type` with `components` and holds exactly `expected`.
void expect_array(const json& a, std::string_view type, int components, const std::vector<std::uint64_t>& expected,
                  std::string_view what) {
  SCOPED_TRACE(std::string(what));
  ASSERT_TRUE(a.is_object());
  EXPECT_EQ(a["type"], type);
  EXPECT_EQ(a["components"], components);
  const auto& v = a["values"];
  ASSERT_EQ(v.size(), expected.size());
  std::size_t wrong = 0;
  for (std::size_t k = 0; k < expected.size(); ++k)
    if (v[k].get<std::uint64_t>() != expected[k] && wrong++ < 5)
      ADD_FAILURE() << "value " << k << ": " << v[k] << " != " << expected[k];
  EXPECT_EQ(wrong, 0u);
}

void expect_ints(const json& v, const std::vector<std::int64_t>& expected, std::string_view what) {
  SCOPED_TRACE(std::string(what));
  ASSERT_EQ(v.size(), expected.size());
  std::size_t wrong = 0;
  for (std::size_t k = 0; k < expected.size(); ++k)
    if (v[k].get<std::int64_t>() != expected[k] && wrong++ < 5)
      ADD_FAILURE() << "entry " << k << ": " << v[k] << " != " << expected[k];
  EXPECT_EQ(wrong, 0u);
}

std::vector<std::uint64_t> xyz_bits(std::span<const Vec2> a) {
  std::vector<std::uint64_t> out;
  for (const Vec2& p : a) out.insert(out.end(), {bits(p.x()), bits(p.y()), bits(0.0)});
  return out;
}

// The decoded frame `f` is exactly `s` with `forces` at (step, time).
void expect_frame(const json& f, const Scene& s, std::span<const Vec2> forces, std::int64_t step, double time) {
  ASSERT_TRUE(f.is_object());
  const Particles& p = s.particles;
  const std::size_t n = p.x.size(), ns = s.springs.ij.size(), nt = s.triangles.ijk.size();
  EXPECT_EQ(f["version"], "1.0");
  EXPECT_EQ(f["header_type"], "UInt64");
  EXPECT_EQ(f["byte_order"], "LittleEndian");  // every machine psys runs on so far
  EXPECT_EQ(f["counts"]["NumberOfPoints"], n);
  EXPECT_EQ(f["counts"]["NumberOfVerts"], n);
  EXPECT_EQ(f["counts"]["NumberOfLines"], ns);
  EXPECT_EQ(f["counts"]["NumberOfStrips"], 0);
  EXPECT_EQ(f["counts"]["NumberOfPolys"], nt);

  expect_array(f["field_data"]["TimeValue"], "Float64", 1, {bits(time)}, "TimeValue");
  expect_array(f["field_data"]["step"], "Int64", 1, {std::uint64_t(step)}, "step");

  expect_array(f["points"], "Float64", 3, xyz_bits(p.x), "points");
  const json& pd = f["point_data"];
  EXPECT_EQ(pd.size(), forces.empty() ? 5u : 6u);
  expect_array(pd["velocity"], "Float64", 3, xyz_bits(p.v), "velocity");
  if (forces.empty()) {
    EXPECT_FALSE(pd.contains("force"));
  } else {
    expect_array(pd["force"], "Float64", 3, xyz_bits(forces), "force");
  }
  std::vector<std::uint64_t> mass, radius, locked, id;
  for (std::size_t i = 0; i < n; ++i) {
    mass.push_back(bits(p.mass[i]));
    radius.push_back(bits(p.radius[i]));
    locked.push_back(p.locked[i]);
    id.push_back(std::uint64_t(p.id[i]));
  }
  expect_array(pd["mass"], "Float64", 1, mass, "mass");
  expect_array(pd["radius"], "Float64", 1, radius, "radius");
  expect_array(pd["locked"], "UInt8", 1, locked, "locked");
  expect_array(pd["id"], "Int64", 1, id, "id");

  std::vector<std::int64_t> conn, off;
  for (std::size_t i = 0; i < n; ++i) conn.push_back(std::int64_t(i)), off.push_back(std::int64_t(i + 1));
  expect_ints(f["verts"]["connectivity"], conn, "verts/connectivity");
  expect_ints(f["verts"]["offsets"], off, "verts/offsets");
  conn.clear(), off.clear();
  for (const auto& e : s.springs.ij) conn.insert(conn.end(), {e[0], e[1]}), off.push_back(std::int64_t(conn.size()));
  expect_ints(f["lines"]["connectivity"], conn, "lines/connectivity");
  expect_ints(f["lines"]["offsets"], off, "lines/offsets");
  conn.clear(), off.clear();
  for (const auto& e : s.triangles.ijk)
    conn.insert(conn.end(), {e[0], e[1], e[2]}), off.push_back(std::int64_t(conn.size()));
  expect_ints(f["polys"]["connectivity"], conn, "polys/connectivity");
  expect_ints(f["polys"]["offsets"], off, "polys/offsets");
  expect_ints(f["strips"]["connectivity"], {}, "strips/connectivity");
  expect_ints(f["strips"]["offsets"], {}, "strips/offsets");
}

// The collection lists exactly `times`, frame k as frame_%06d.vtp.
void expect_collection(const json& c, const std::vector<double>& times) {
  const json& ds = c["datasets"];
  ASSERT_EQ(ds.size(), times.size());
  for (std::size_t k = 0; k < times.size(); ++k) {
    EXPECT_EQ(ds[k]["file"], VtkSeries::frame_file(k));
    const std::string t = ds[k]["timestep"];
    double parsed = 0.0;
    const auto r = std::from_chars(t.data(), t.data() + t.size(), parsed);
    EXPECT_TRUE(r.ec == std::errc() && r.ptr == t.data() + t.size()) << t;
    EXPECT_EQ(bits(parsed), bits(times[k])) << "frame " << k << ": " << t;
    EXPECT_EQ(ds[k]["part"], "0");
  }
}

// Five particles, one of them locked, with springs, two triangles (one clockwise)
// and awkward values: negative zero, a subnormal, huge and tiny magnitudes.
Scene small_scene() {
  Scene s;
  s.name = "small";
  s.particles.add(Vec2(0.1, -0.0), Vec2(1.0 / 3.0, -2.5), 0.1, 0.03, false);
  s.particles.add(Vec2(0.7, 0.2), Vec2(-0.0, 1e300), 0.25, 0.02, true);
  s.particles.add(Vec2(0.3, 0.9), Vec2(4.9e-324, -7.0), 1e-9, 0.05, false);
  s.particles.add(Vec2(-0.4, 0.5), Vec2(0.0, 0.0), 3.5, 0.01, false);
  s.particles.add(Vec2(-1e-310, 1e10), Vec2(2.0, 2.0), 0.1, 0.03, false);
  s.add_spring(0, 1);
  s.add_spring(1, 2);
  s.add_spring(2, 0);
  s.add_spring(2, 3);
  s.add_spring(3, 4);
  s.add_triangle(0, 1, 2);
  s.add_triangle(3, 2, 0);
  return s;
}

std::vector<Vec2> some_forces(const Scene& s, double scale) {
  std::vector<Vec2> f;
  for (Index i = 0; i < s.particles.size(); ++i) f.emplace_back(scale * (i + 0.5), -scale / (i + 1.0));
  if (!f.empty()) f[0].y() = std::numeric_limits<double>::quiet_NaN();  // a blown-up force goes out as it is
  return f;
}

TEST_F(Vtk, SmallSceneRoundTripsBitExact) {
  Scene s = small_scene();
  VtkSeries series(dir_ / "out");
  std::vector<Scene> scenes;
  std::vector<std::vector<Vec2>> forces;
  const std::vector<double> times{0.0, 0.1, 0.30000000000000004};
  for (std::size_t k = 0; k < times.size(); ++k) {
    if (k == 2) {
      // Reordered arrays, as the simulation leaves them: points stay in scene
      // order, ids follow the particles and cells follow the renumbering.
      const std::vector<Index> new_to_old{3, 0, 4, 2, 1};
      permute_particles(s, new_to_old);
    }
    for (auto& x : s.particles.x) x += Vec2(0.01 * double(k), -0.02);
    forces.push_back(some_forces(s, 1.0 + double(k)));
    scenes.push_back(s);
    series.write_frame(s, forces.back(), std::int64_t(100 * k), times[k]);
    EXPECT_EQ(series.frames(), k + 1);
  }
  EXPECT_EQ(tmp_files(dir_ / "out"), 0u);

  std::vector<fs::path> files{series.collection_path()};
  for (std::size_t k = 0; k < times.size(); ++k) files.push_back(dir_ / "out" / VtkSeries::frame_file(k));
  const json all = check(files);
  ASSERT_FALSE(all.is_null());
  expect_collection(all[files[0].string()], times);
  for (std::size_t k = 0; k < times.size(); ++k) {
    SCOPED_TRACE("frame " + std::to_string(k));
    expect_frame(all[files[k + 1].string()], scenes[k], forces[k], std::int64_t(100 * k), times[k]);
  }
}

TEST_F(Vtk, CollectionIsValidAfterEveryFrame) {
  VtkSeries series(dir_ / "out", "octagon");
  EXPECT_EQ(series.collection_path(), dir_ / "out" / "octagon.pvd");
  expect_collection(check(series.collection_path()), {});  // valid before the first frame
  const Scene s = small_scene();
  std::vector<double> times;
  for (int k = 0; k < 4; ++k) {
    times.push_back(1e-3 * 250 * k);
    series.write_frame(s, {}, 250 * k, times.back());
    expect_collection(check(series.collection_path()), times);
  }
  const std::string pvd = read(series.collection_path());
  EXPECT_NE(pvd.find("<DataSet timestep=\"0.25\" group=\"\" part=\"0\" file=\"frame_000001.vtp\"/>"), std::string::npos)
      << pvd;
}

TEST_F(Vtk, OctagonPresetRun) {
  auto preset = make_preset("octagon");
  ASSERT_TRUE(preset);
  Simulation sim(*preset, {.integrator = IntegratorKind::verlet, .threads = 1});
  VtkSeries series(dir_ / "octagon");
  std::vector<Scene> scenes;
  std::vector<std::vector<Vec2>> forces;
  std::vector<std::int64_t> steps;
  std::vector<double> times;
  for (int k = 0; k < 5; ++k) {
    for (int i = 0; k > 0 && i < 40; ++i) {
      ASSERT_TRUE(sim.step());
    }
    forces.push_back(sim.current_forces());
    scenes.push_back(sim.scene());
    steps.push_back(sim.steps_taken());
    times.push_back(sim.time());
    series.write_frame(sim.scene(), forces.back(), sim.steps_taken(), sim.time());
  }
  EXPECT_EQ(scenes[0].particles.size(), 9);
  EXPECT_EQ(scenes[0].springs.size(), 16);
  EXPECT_EQ(scenes[0].triangles.size(), 8);

  std::vector<fs::path> files{series.collection_path()};
  for (std::size_t k = 0; k < scenes.size(); ++k) files.push_back(dir_ / "octagon" / VtkSeries::frame_file(k));
  const json all = check(files);
  ASSERT_FALSE(all.is_null());
  expect_collection(all[files[0].string()], times);
  for (std::size_t k = 0; k < scenes.size(); ++k) {
    SCOPED_TRACE("frame " + std::to_string(k));
    expect_frame(all[files[k + 1].string()], scenes[k], forces[k], steps[k], times[k]);
  }
}

TEST_F(Vtk, EmptyScene) {
  VtkSeries series(dir_ / "out");
  const Scene s;
  series.write_frame(s, {}, 0, 0.0);
  series.write_frame(s, {}, 7, 0.5);
  const json f = check(dir_ / "out" / "frame_000001.vtp");
  expect_frame(f, s, {}, 7, 0.5);
  expect_collection(check(series.collection_path()), {0.0, 0.5});
}

TEST_F(Vtk, ParticlesWithoutSpringsOrTrianglesAndNoForces) {
  Scene s;
  for (int i = 0; i < 10; ++i) s.particles.add(Vec2(0.1 * i, -0.05 * i), Vec2(i, -i), 0.1 + i, 0.03, i == 3);
  VtkSeries series(dir_ / "out");
  series.write_frame(s, {}, 3, 0.003);
  expect_frame(check(dir_ / "out" / "frame_000000.vtp"), s, {}, 3, 0.003);
  // Forces given: the force array appears and the offsets of everything after it move.
  const std::vector<Vec2> f = some_forces(s, 2.0);
  series.write_frame(s, f, 4, 0.004);
  expect_frame(check(dir_ / "out" / "frame_000001.vtp"), s, f, 4, 0.004);
}

// Larger than the 4 MiB write buffer, so items are split across flushes, and
// arrays over half the buffer go out straight from the scene's memory.
TEST_F(Vtk, LargeScenesCrossTheWriteBuffer) {
  Scene jelly = make_jelly(40'000);
  ASSERT_GT(jelly.springs.size(), 100'000);
  const std::vector<Vec2> f = some_forces(jelly, 0.5);
  write_vtp(dir_ / "jelly.vtp", jelly, f, 12, 0.012);
  expect_frame(check(dir_ / "jelly.vtp"), jelly, f, 12, 0.012);

  Scene many;
  const int n = 300'000;  // mass and radius: 2.4 MB each, over half the buffer
  for (int i = 0; i < n; ++i)
    many.particles.add(Vec2(std::sin(i), std::cos(i)), Vec2(1e-3 * i, -1e-3 * i), 0.1 + 1e-7 * i, 0.01, i % 7 == 0);
  write_vtp(dir_ / "many.vtp", many, {}, 1, 1.0);
  expect_frame(check(dir_ / "many.vtp"), many, {}, 1, 1.0);
}

TEST_F(Vtk, FileSizeIsTheDocumentedBytesPerElement) {
  const Scene s = small_scene();
  write_vtp(dir_ / "a.vtp", s, some_forces(s, 1.0), 0, 0.0);
  write_vtp(dir_ / "b.vtp", Scene{}, {}, 0, 0.0);
  // 113 bytes per particle, 24 per spring, 32 per triangle (vtk_output.hpp), plus
  // the XML and the force array's 8-byte header; the rest is the same.
  const auto a = fs::file_size(dir_ / "a.vtp"), b = fs::file_size(dir_ / "b.vtp");
  const std::size_t xml_a = xml_bytes(read(dir_ / "a.vtp")), xml_b = xml_bytes(read(dir_ / "b.vtp"));
  EXPECT_EQ(a - xml_a - 8, b - xml_b + 5 * 113 + 5 * 24 + 2 * 32);
}

TEST_F(Vtk, MismatchedForcesAreRefused) {
  const Scene s = small_scene();
  VtkSeries series(dir_ / "out");
  const std::vector<Vec2> f(3, Vec2::Zero());
  EXPECT_THROW(series.write_frame(s, f, 0, 0.0), std::invalid_argument);
  EXPECT_EQ(series.frames(), 0u);
  EXPECT_FALSE(fs::exists(dir_ / "out" / "frame_000000.vtp"));
  EXPECT_THROW(VtkSeries(dir_ / "x", ""), std::invalid_argument);
  EXPECT_THROW(VtkSeries(dir_ / "x", "a/b"), std::invalid_argument);
}

template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "(no error)";
}

TEST_F(Vtk, UnwritableDirectoryThrowsNamingThePath) {
  // Works as root too: no permission bit stops root, a file in the way does.
  write(dir_ / "file", "x");
  const fs::path below_file = dir_ / "file" / "vtk";
  std::string msg = error_of([&] { VtkSeries s(below_file); });
  EXPECT_NE(msg.find(below_file.string()), std::string::npos) << msg;
  msg = error_of([&] { VtkSeries s(dir_ / "file"); });
  EXPECT_NE(msg.find((dir_ / "file").string()), std::string::npos) << msg;

  if (::geteuid() != 0) {
    fs::create_directories(dir_ / "ro");
    fs::permissions(dir_ / "ro", fs::perms::owner_read | fs::perms::owner_exec);
    msg = error_of([&] { VtkSeries s(dir_ / "ro"); });
    EXPECT_NE(msg.find((dir_ / "ro" / "series.pvd").string()), std::string::npos) << msg;
    fs::permissions(dir_ / "ro", fs::perms::owner_all);
  }
}

TEST_F(Vtk, FailedWritesThrowAndLeaveTheSeriesConsistent) {
  const Scene s = small_scene();
  const fs::path out = dir_ / "out";
  VtkSeries series(out);
  // A directory where the frame's temporary file would go.
  fs::create_directories(temporary_path(out / "frame_000000.vtp"));
  std::string msg = error_of([&] { series.write_frame(s, {}, 0, 0.0); });
  EXPECT_NE(msg.find((out / "frame_000000.vtp").string()), std::string::npos) << msg;
  EXPECT_EQ(series.frames(), 0u);
  fs::remove(temporary_path(out / "frame_000000.vtp"));
  series.write_frame(s, {}, 0, 0.0);

  // The collection cannot be replaced: the frame is not counted and the next
  // write reuses its name.
  fs::create_directories(temporary_path(out / "series.pvd"));
  msg = error_of([&] { series.write_frame(s, {}, 1, 0.1); });
  EXPECT_NE(msg.find((out / "series.pvd").string()), std::string::npos) << msg;
  EXPECT_EQ(series.frames(), 1u);
  expect_collection(check(series.collection_path()), {0.0});
  fs::remove(temporary_path(out / "series.pvd"));
  series.write_frame(s, {}, 2, 0.2);
  expect_collection(check(series.collection_path()), {0.0, 0.2});
  EXPECT_EQ(tmp_files(out), 0u);
}

// The checker is what these tests trust: it must reject broken files.
TEST_F(Vtk, CheckerRejectsBrokenFiles) {
  const Scene s = small_scene();
  VtkSeries series(dir_ / "out");
  series.write_frame(s, some_forces(s, 1.0), 0, 0.0);
  const std::string good = read(dir_ / "out" / "frame_000000.vtp");
  ASSERT_EQ(run_checker({dir_ / "out" / "frame_000000.vtp"}).code, 0);

  auto rejects = [&](std::string text, std::string_view why) {
    write(dir_ / "bad.vtp", text);
    const Checked r = run_checker({dir_ / "bad.vtp"});
    EXPECT_EQ(r.code, 1) << why;
    EXPECT_NE(r.err.find(why), std::string::npos) << r.err;
  };
  std::string t = good;
  t.replace(t.find("offset=\"16\""), 11, "offset=\"24\"");  // the step array's offset
  rejects(t, "step");
  t = good;
  const std::size_t tail = t.rfind("\n  </AppendedData>");
  rejects(t.substr(0, tail - 8) + t.substr(tail), "past the end");
  t = good;
  t.replace(t.find("NumberOfLines=\"5\""), 17, "NumberOfLines=\"4\"");
  rejects(t, "Lines/offsets");
  rejects(good.substr(0, good.find("<AppendedData")) + "</VTKFile>\n", "no AppendedData");
  rejects("<VTKFile type=\"PolyData\"", "not XML");

  write(dir_ / "out" / "missing.pvd",
        "<VTKFile type=\"Collection\"><Collection><DataSet timestep=\"0\" file=\"nope.vtp\"/></Collection></VTKFile>");
  EXPECT_EQ(run_checker({dir_ / "out" / "missing.pvd"}).code, 1);
}

// 1M particles, a frame that should take well under a second; prints the
// time (not asserted: the machine is shared) and checks the file's exact size.
TEST_F(Vtk, MillionParticleFrame) {
  const Scene gas = make_gas(1'000'000);
  const std::vector<Vec2> f(gas.particles.x.size(), Vec2(1.0, -1.0));
  VtkSeries series(dir_ / "big");
  const auto t0 = std::chrono::steady_clock::now();
  series.write_frame(gas, f, 0, 0.0);
  const auto t1 = std::chrono::steady_clock::now();
  series.write_frame(gas, f, 1, 0.001);  // the buffer exists now
  const auto t2 = std::chrono::steady_clock::now();
  const auto bytes = fs::file_size(dir_ / "big" / "frame_000001.vtp");
  std::printf("1M particles: %.1f MB per frame, first %.3f s, second %.3f s\n", double(bytes) / 1e6,
              std::chrono::duration<double>(t1 - t0).count(), std::chrono::duration<double>(t2 - t1).count());
  const std::size_t xml = xml_bytes(read(dir_ / "big" / "frame_000001.vtp").substr(0, 4096));
  const std::size_t trailer = std::string_view("\n  </AppendedData>\n</VTKFile>\n").size();
  // 113 bytes per particle, and the 17 blocks' 8-byte headers with 16 for the field data.
  EXPECT_EQ(bytes, xml + 113u * 1'000'000 + 17 * 8 + 16 + trailer);
}

}  // namespace
}  // namespace psys::cli
