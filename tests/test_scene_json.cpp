// Scene files: round trips, overrides, and every kind of bad input naming the
// element and field at fault.
#include <gtest/gtest.h>
#include <malloc.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include <nlohmann/json.hpp>

#include "psys/atomic_file.hpp"
#include "psys/presets.hpp"
#include "psys/scene_io.hpp"
#include "psys/simulation.hpp"
#include "psys/toggles.hpp"
#include "test_draws.hpp"
#include "test_scenes.hpp"

namespace psys {
namespace {

using test::expect_same_scene;

TEST(SceneJson, EveryPresetRoundTripsAndRunsTheSame) {
  for (const auto& info : presets()) {
    SCOPED_TRACE(std::string(info.name));
    const Scene preset = *make_preset(info.name);
    const std::string text = scene_to_json(preset);
    const Scene loaded = scene_from_json(text, "roundtrip.json");
    expect_same_scene(preset, loaded);
    EXPECT_EQ(scene_to_json(loaded), text);

    // The jelly is too stiff for explicit steps at its default time step.
    const IntegratorKind kind = info.sized ? IntegratorKind::implicit_euler : IntegratorKind::verlet;
    Simulation a(preset, {kind}), b(loaded, {kind});
    const int steps = psys::test::under_sanitizers(50, 200);
    for (int k = 0; k < steps; ++k) {
      ASSERT_TRUE(a.step());
      ASSERT_TRUE(b.step());
    }
    EXPECT_EQ(a.scene().particles.x, b.scene().particles.x);
    EXPECT_EQ(a.scene().particles.v, b.scene().particles.v);
  }
}

TEST(SceneJson, SaveAndLoadFile) {
  const auto path = std::filesystem::temp_directory_path() / "psys_test_octagon.json";
  const Scene preset = *make_preset("octagon");
  save_scene_file(preset, path);
  expect_same_scene(preset, load_scene_file(path));
  std::filesystem::remove(path);
}

Scene parse_full(const std::string& body, const ParameterOverrides& o = {}) {
  return scene_from_json(R"({"version": 1, )" + body + "}", "t.json", o);
}

TEST(SceneJson, ExplicitValuesWinOverDefaultsAndOverrides) {
  const std::string body = R"(
    "parameters": {"spring_stiffness": 50, "particle_mass": 0.5},
    "particles": [{"x": [0, 0], "mass": 2, "locked": true}, {"x": [0.1, 0], "v": [1, 2], "radius": 0.5},
                  {"x": [0, 0.1]}],
    "springs": [{"i": 0, "j": 1, "stiffness": 7, "damping": 0.25, "rest": 0.3}, {"i": 1, "j": 2}],
    "triangles": [{"i": 0, "j": 1, "k": 2, "rest_area": -0.001, "stiffness": 9}],
    "planes": [{"a": 0, "b": 2, "c": 2}],
    "drag_springs": [{"particle": 2, "stiffness": 11, "path": [{"t": 0, "y": [0, 0]}, {"t": 1, "y": [1, 0]}]}])";
  const Scene s = parse_full(body);
  EXPECT_EQ(s.particles.mass, (std::vector<double>{2, 0.5, 0.5}));
  EXPECT_EQ(s.particles.inv_mass[0], 0.0);
  EXPECT_EQ(s.particles.v[0], Vec2::Zero());  // locked particles are at rest
  EXPECT_EQ(s.particles.radius[1], 0.5);
  EXPECT_EQ(s.springs.stiffness, (std::vector<double>{7, 50}));
  EXPECT_EQ(s.springs.rest[0], 0.3);
  EXPECT_DOUBLE_EQ(s.springs.rest[1], std::sqrt(0.02));  // default: the initial distance
  EXPECT_EQ(s.triangles.rest_area[0], -0.001);
  EXPECT_EQ(s.planes.normal[0], Vec2(0, 1));
  EXPECT_EQ(s.planes.offset[0], 1.0);
  EXPECT_EQ(s.drags.stiffness[0], 11);
  expect_same_scene(s, scene_from_json(scene_to_json(s), "again"));

  const Scene o = parse_full(body, {{"spring_stiffness", 80}, {"particle_mass", 0.25}});
  EXPECT_EQ(o.springs.stiffness, (std::vector<double>{7, 80}));
  EXPECT_EQ(o.particles.mass, (std::vector<double>{2, 0.25, 0.25}));
}

TEST(SceneJson, OverridesReachPresetElements) {
  const Scene preset = *make_preset("octagon");
  const Scene s = scene_from_json(scene_to_json(preset), "octagon", {{"spring_stiffness", 123}, {"area_stiffness", 5}});
  for (double k : s.springs.stiffness) EXPECT_EQ(k, 123);
  for (double k : s.triangles.stiffness) EXPECT_EQ(k, 5);
  EXPECT_EQ(s.params.spring_stiffness, 123);
}

struct BadCase {
  const char* name;
  std::string text;
  std::string where;  // expected SceneError::where()
  std::string what;   // expected substring of SceneError::what_failed()
};

void PrintTo(const BadCase& c, std::ostream* os) { *os << c.name; }  // short ctest names

class SceneJsonBadInput : public ::testing::TestWithParam<BadCase> {};

TEST_P(SceneJsonBadInput, IsRejectedNamingTheField) {
  const BadCase& c = GetParam();
  try {
    scene_from_json(c.text, "bad.json");
    FAIL() << "accepted: " << c.text;
  } catch (const SceneError& e) {
    EXPECT_EQ(e.source(), "bad.json");
    EXPECT_EQ(e.where(), c.where) << e.what();
    EXPECT_NE(e.what_failed().find(c.what), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("bad.json: "), std::string::npos);
  }
}

const std::string P3 = R"("particles": [{"x": [0, 0]}, {"x": [0.1, 0]}, {"x": [0, 0.1]}])";
std::string doc(const std::string& extra) {
  return R"({"version": 1, )" + P3 + (extra.empty() ? "" : ", " + extra) + "}";
}

INSTANTIATE_TEST_SUITE_P(
    Cases, SceneJsonBadInput,
    ::testing::Values(
        BadCase{"malformed", R"({"version": 1, "particles": [)", "", "malformed JSON"},
        BadCase{"trailing_comma", R"({"version": 1,})", "", "malformed JSON"},
        BadCase{"overflow", R"({"version": 1, "particles": [{"x": [1e999, 0]}]})", "particles[0].x[0]",
                "not a finite number"},
        BadCase{"not_object", "[1, 2]", "", "expected an object"},
        BadCase{"missing_version", "{" + P3 + "}", "version", "missing"},
        BadCase{"wrong_version", R"({"version": 7, )" + P3 + "}", "version", "unsupported"},
        BadCase{"wrong_format", doc(R"("format": "other")"), "format", "psys-scene"},
        BadCase{"unknown_top_key", doc(R"("sprongs": [])"), "sprongs", "unknown key"},
        BadCase{"no_particles", R"({"version": 1})", "particles", "missing"},
        BadCase{"empty_particles", R"({"version": 1, "particles": []})", "particles", "empty"},
        BadCase{"particle_unknown_key", R"({"version": 1, "particles": [{"x": [0, 0], "colour": 1}]})",
                "particles[0].colour", "unknown key"},
        // A key given twice, in any object: refused while parsing, naming the element and the key.
        BadCase{"duplicate_particle_x", R"({"version": 1, "particles": [{"x": [0, 0]}, {"x": [0, 0], "x": [1, 0]}]})",
                "particles[1].x", "duplicate key \"x\""},
        BadCase{"duplicate_top_name", doc(R"("name": "a", "name": "b")"), "name", "duplicate key"},
        BadCase{"duplicate_top_version", R"({"version": 1, "version": 1, )" + P3 + "}", "version", "duplicate key"},
        BadCase{"duplicate_parameter", doc(R"("parameters": {"gravity": 1, "gravity": 2})"), "parameters.gravity",
                "duplicate key"},
        BadCase{"duplicate_toggle", doc(R"("toggles": {"area": true, "repulsion": false, "area": false})"),
                "toggles.area", "duplicate key"},
        BadCase{"duplicate_spring_j",
                doc(R"("springs": [{"i": 0, "j": 1}, {"i": 1, "j": 2}, {"i": 0, "j": 1, "j": 2}])"), "springs[2].j",
                "duplicate key"},
        BadCase{
            "duplicate_keyframe_t",
            doc(R"("drag_springs": [{"particle": 0, "path": [{"t": 0, "y": [0, 0]}, {"t": 1, "t": 2, "y": [0, 0]}]}])"),
            "drag_springs[0].path[1].t", "duplicate key"},
        BadCase{"duplicate_in_unknown_nested",
                R"({"version": 1, "particles": [{"x": [0, 0]}], "x": [[0, 1], {"k": 1, "k": 2}]})", "x[1].k",
                "duplicate key"},
        BadCase{"particle_missing_x", R"({"version": 1, "particles": [{"v": [0, 0]}]})", "particles[0].x", "missing"},
        BadCase{"particle_x_string", R"({"version": 1, "particles": [{"x": "0,0"}]})", "particles[0].x",
                "expected [x, y]"},
        BadCase{"particle_x_three", R"({"version": 1, "particles": [{"x": [0, 0, 0]}]})", "particles[0].x",
                "expected [x, y]"},
        BadCase{"particle_x_null", R"({"version": 1, "particles": [{"x": [null, 0]}]})", "particles[0].x[0]",
                "expected a number"},
        BadCase{"zero_mass", R"({"version": 1, "particles": [{"x": [0, 0]}, {"x": [1, 0], "mass": 0}]})",
                "particles[1].mass", "must be > 0"},
        BadCase{"negative_mass", R"({"version": 1, "particles": [{"x": [0, 0], "mass": -1}]})", "particles[0].mass",
                "must be > 0"},
        BadCase{"negative_radius", R"({"version": 1, "particles": [{"x": [0, 0], "radius": -1}]})",
                "particles[0].radius", "must be >= 0"},
        BadCase{"locked_number", R"({"version": 1, "particles": [{"x": [0, 0], "locked": 1}]})", "particles[0].locked",
                "expected true or false"},
        BadCase{"spring_missing_particle", doc(R"("springs": [{"i": 0, "j": 1}, {"i": 2, "j": 9}])"), "springs[1].j",
                "particle 9 does not exist"},
        BadCase{"spring_negative_index", doc(R"("springs": [{"i": -1, "j": 1}])"), "springs[0].i", "does not exist"},
        BadCase{"spring_fractional_index", doc(R"("springs": [{"i": 0.5, "j": 1}])"), "springs[0].i", "an integer"},
        BadCase{"spring_same_particle", doc(R"("springs": [{"i": 1, "j": 1}])"), "springs[0].j",
                "two different particles"},
        BadCase{"spring_missing_j", doc(R"("springs": [{"i": 1}])"), "springs[0].j", "missing"},
        BadCase{"spring_negative_stiffness", doc(R"("springs": [{"i": 0, "j": 1, "stiffness": -5}])"),
                "springs[0].stiffness", "must be >= 0"},
        BadCase{"springs_not_array", doc(R"("springs": {"i": 0})"), "springs", "expected an array"},
        BadCase{"triangle_missing_particle", doc(R"("triangles": [{"i": 0, "j": 1, "k": 3}])"), "triangles[0].k",
                "particle 3 does not exist"},
        BadCase{"triangle_repeated", doc(R"("triangles": [{"i": 0, "j": 1, "k": 0}])"), "triangles[0].k",
                "three different particles (k and i are both 0)"},
        BadCase{"plane_degenerate", doc(R"("planes": [{"a": 0, "b": 1, "c": 1}, {"a": 0, "b": 0, "c": 1}])"),
                "planes[1]", "a = b = 0"},
        BadCase{"plane_missing_c", doc(R"("planes": [{"a": 0, "b": 1}])"), "planes[0].c", "missing"},
        BadCase{"drag_bad_particle", doc(R"("drag_springs": [{"particle": 3, "path": [{"t": 0, "y": [0, 0]}]}])"),
                "drag_springs[0].particle", "does not exist"},
        BadCase{"drag_empty_path", doc(R"("drag_springs": [{"particle": 0, "path": []}])"), "drag_springs[0].path",
                "at least one keyframe"},
        BadCase{"drag_time_order",
                doc(R"("drag_springs": [{"particle": 0, "path": [{"t": 1, "y": [0, 0]}, {"t": 1, "y": [1, 0]}]}])"),
                "drag_springs[0].path[1].t", "increase strictly"},
        BadCase{"unknown_parameter", doc(R"("parameters": {"spring_stifness": 5})"), "parameters.spring_stifness",
                "unknown parameter"},
        BadCase{"zero_time_step", doc(R"("parameters": {"time_step": 0})"), "parameters.time_step", "must be > 0"},
        BadCase{"restitution_above_one", doc(R"("parameters": {"restitution": 1.5})"), "parameters.restitution",
                "[0, 1]"},
        BadCase{"parameter_string", doc(R"("parameters": {"gravity": "down"})"), "parameters.gravity",
                "expected a number"},
        BadCase{"unknown_toggle_value", doc(R"("toggles": {"external": "wind"})"), "toggles.external",
                "unknown value \"wind\""},
        BadCase{"unknown_toggle", doc(R"("toggles": {"show_forces": true})"), "toggles.show_forces", "unknown key"},
        BadCase{"toggle_area_string", doc(R"("toggles": {"area": "on"})"), "toggles.area", "expected true or false"},
        BadCase{"unknown_integrator", doc(R"("integrator": "rk9")"), "integrator",
                "unknown value \"rk9\" (expected one of: euler, symplectic-euler, midpoint, verlet, rk4, forest-ruth, "
                "implicit-euler)"},
        BadCase{"integrator_not_a_string", doc(R"("integrator": 3)"), "integrator", "expected a string"},
        // Derived values (1/mass, the plane's offset c / |(a, b)|) refused under the keys the file wrote.
        BadCase{"denormal_mass", R"({"version": 1, "particles": [{"x": [0, 0]}, {"x": [0.2, 0.5], "mass": 1e-320}]})",
                "particles[1].mass", "mass 1e-320 is too small: 1/mass overflows"},
        BadCase{"denormal_plane_normal", doc(R"("planes": [{"a": 1e-320, "b": 0, "c": 1}])"), "planes[0]",
                "(a, b) = (1e-320, 0) is too small for c = 1"},
        BadCase{"denormal_parameter", doc(R"("parameters": {"particle_mass": 1e-320})"), "parameters.particle_mass",
                "1e-320 is too small: its reciprocal overflows"},
        BadCase{"denormal_time_step", doc(R"("parameters": {"time_step": 5e-324})"), "parameters.time_step",
                "too small"},
        BadCase{"rest_from_far_positions",
                R"({"version": 1, "parameters": {"escape_radius": 1.7e308},
                    "particles": [{"x": [1e308, 0]}, {"x": [-1e308, 0]}], "springs": [{"i": 0, "j": 1}]})",
                "springs[0].rest", "computed from its particles' positions"},
        // A particle beyond escape_radius would have escaped at step 1: refused up front.
        BadCase{"beyond_escape_radius", doc(R"("parameters": {"escape_radius": 0.05})"), "particles[1].x",
                "|x| = 0.1 is beyond escape_radius 0.05"}),
    [](const auto& tc) { return std::string(tc.param.name); });

// "integrator": the integrator the scene is meant to run with, written only when
// there is one; the jelly preset names implicit Euler, the other presets none.
TEST(SceneJson, TheRecommendedIntegratorRoundTrips) {
  for (IntegratorKind k : kAllIntegrators) {
    SCOPED_TRACE(std::string(to_string(k)));
    const Scene s = scene_from_json(doc("\"integrator\": \"" + std::string(to_string(k)) + "\""), "t.json");
    ASSERT_EQ(s.recommended_integrator, k);
    EXPECT_EQ(scene_from_json(scene_to_json(s), "again").recommended_integrator, k);
    EXPECT_EQ(resolve_integrator(std::nullopt, s).kind, k);
    EXPECT_EQ(resolve_integrator(std::nullopt, s).source, IntegratorSource::scene);
    EXPECT_EQ(resolve_integrator(IntegratorKind::verlet, s).kind, IntegratorKind::verlet);
    EXPECT_EQ(resolve_integrator(IntegratorKind::verlet, s).source, IntegratorSource::option);
  }
  const Scene none = scene_from_json(doc(""), "t.json");
  EXPECT_FALSE(none.recommended_integrator.has_value());
  EXPECT_EQ(scene_to_json(none).find("\"integrator\""), std::string::npos);
  EXPECT_EQ(resolve_integrator(std::nullopt, none).kind, kDefaultIntegrator);
  EXPECT_EQ(resolve_integrator(std::nullopt, none).source, IntegratorSource::default_integrator);
  EXPECT_EQ(to_string(IntegratorSource::default_integrator), "default");

  const std::string jelly = scene_to_json(*make_preset("jelly", {.n = 16}));
  EXPECT_NE(jelly.find("\"integrator\": \"implicit-euler\""), std::string::npos);
  // --set goes through the scene file: the recommendation stays.
  EXPECT_EQ(scene_from_json(jelly, "jelly", {{"gravity", 1.0}}).recommended_integrator, IntegratorKind::implicit_euler);
  for (const auto& info : presets())
    if (info.name != "jelly") {
      EXPECT_FALSE(make_preset(info.name)->recommended_integrator.has_value()) << info.name;
    }
}

// The toggles table: every value of every toggle round-trips through a scene file
// by name, and switches on exactly the force kinds its row says (the external
// force its kind, force-based collisions the planes, area and repulsion theirs),
// leaving every other kind as it is.
TEST(SceneJson, EveryToggleValueRoundTripsAndSwitchesItsForces) {
  const Scene base = test::make_grid(4, 3);
  const ForceMask others_before = active_forces(base);
  for (const ToggleInfo& t : toggle_table()) {
    EXPECT_EQ(find_toggle(t.name), &t);
    for (int v = 0; v < t.values(); ++v) {
      SCOPED_TRACE(std::string(t.name) + " = " + std::to_string(v));
      Scene s = base;
      t.set(s.toggles, v);
      ASSERT_EQ(t.get(s.toggles), v);
      EXPECT_EQ(t.get(scene_from_json(scene_to_json(s), "again").toggles), v);
      const ForceMask m = active_forces(s);
      for (ForceKind k : kAllForceKinds)
        EXPECT_EQ(m.has(k), t.switched().has(k) ? t.on_at(v).has(k) : others_before.has(k)) << to_string(k);
    }
  }
  EXPECT_EQ(find_toggle("gravity"), nullptr);
  Scene s = base;
  s.toggles = {ExternalForce::center, CollisionMode::impulse, true, false};
  const ForceMask m = active_forces(s);
  EXPECT_TRUE(m.has(ForceKind::center) && m.has(ForceKind::area));
  EXPECT_FALSE(m.has(ForceKind::gravity) || m.has(ForceKind::plane) || m.has(ForceKind::repulsion));
  EXPECT_EQ(to_string(ExternalForce::gravity), "gravity");
  EXPECT_EQ(to_string(CollisionMode::impulse), "impulse");
}

TEST(SceneJson, BadOverridesAreRejected) {
  EXPECT_THROW(scene_from_json(doc(""), "t.json", {{"nonsense", 1}}), SceneError);
  try {
    scene_from_json(doc(""), "t.json", {{"restitution", 3}});
    FAIL();
  } catch (const SceneError& e) {
    EXPECT_EQ(e.source(), "--set");
    EXPECT_EQ(e.where(), "restitution");
  }
}

// The fuzzer's seeds (tests/fuzz/corpus: the small presets) load and write back;
// every input it ever crashed on (tests/fuzz/regressions) now loads or is refused
// with a SceneError, and nothing else.
TEST(FuzzRegressions, SeedsLoadAndSavedInputsAreHandled) {
  const std::filesystem::path fuzz = std::filesystem::path(PSYS_SOURCE_DIR) / "tests" / "fuzz";
  auto read = [](const std::filesystem::path& p) {
    std::ifstream in(p, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  };
  int seeds = 0, saved = 0;
  for (const auto& f : std::filesystem::directory_iterator(fuzz / "corpus")) {
    SCOPED_TRACE(f.path().string());
    const Scene s = scene_from_json(read(f.path()), f.path().string());
    const Scene t = scene_from_json(scene_to_json(s), "written back");
    EXPECT_EQ(t.particles.size(), s.particles.size());
    EXPECT_EQ(t.springs.size(), s.springs.size());
    ++seeds;
  }
  for (const auto& f : std::filesystem::directory_iterator(fuzz / "regressions")) {
    SCOPED_TRACE(f.path().string());
    try {
      const Scene s = scene_from_json(read(f.path()), f.path().string());
      EXPECT_EQ(scene_from_json(scene_to_json(s), "written back").particles.size(), s.particles.size());
    } catch (const SceneError&) {
    }
    ++saved;
  }
  EXPECT_GE(seeds, 6);
  EXPECT_GE(saved, 1);
}

TEST(SceneJson, MissingFileIsASceneError) { EXPECT_THROW(load_scene_file("/nonexistent/psys/scene.json"), SceneError); }

// scene_parse_bytes is a bound the CLI refuses files by (--max-memory): it must be
// at least what parsing holds (the text and the JSON tree, measured here as the
// heap the tree takes), for every shape of document, and not wildly above it.
TEST(SceneParseBytes, BoundsTheTreeOfEveryShape) {
#ifdef PSYS_SANITIZED
  GTEST_SKIP() << "mallinfo2 does not see the sanitizers' allocator: the tree's heap cannot be measured";
#endif
  auto repeated = [](const std::string& head, const std::string& item, std::size_t n, const std::string& tail) {
    std::string s = head;
    for (std::size_t k = 0; k < n; ++k) s += (k ? "," : "") + item;
    return s + tail;
  };
  std::string many_keys = "{";
  for (int k = 0; k < 5000; ++k) many_keys += (k ? ",\"key_number_" : "\"key_number_") + std::to_string(k) + "\":1";
  many_keys += "}";
  const std::vector<std::pair<std::string, std::string>> shapes = {
      {"springs",
       repeated(R"({"version":1,"particles":[{"x":[0,0]},{"x":[1,0]}],"springs":[)", R"({"i":0,"j":1})", 100000, "]}")},
      {"particles", repeated(R"({"version":1,"particles":[)", R"({"x":[0.5,0.25],"v":[0,0],"mass":1})", 50000, "]}")},
      {"numbers", repeated(R"({"version":1,"particles":[{"x":[)", "0", 200000, "]}]}")},
      {"long strings", repeated("[", "\"" + std::string(100, 'a') + "\"", 20000, "]")},
      {"nested", std::string(20000, '[') + std::string(20000, ']')},
      {"object of many keys", many_keys},
  };
  for (const auto& [name, text] : shapes) {
    SCOPED_TRACE(name);
    const std::size_t before = mallinfo2().uordblks;
    std::size_t tree = 0;
    {
      const auto doc = nlohmann::ordered_json::parse(text);
      tree = mallinfo2().uordblks - before;
    }
    const std::uint64_t estimate = scene_parse_bytes(text);
    EXPECT_GE(estimate, text.size() + tree);
    EXPECT_LE(estimate, 3 * (text.size() + tree));
  }
}

// A refused or failed write leaves neither a half file nor its temporary.
TEST(AtomicFile, AFailedWriteLeavesNothingBehind) {
  const auto dir = std::filesystem::temp_directory_path() / ("psys_atomic_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir / "a_directory");
  // The rename onto a directory fails: an error naming the path, and no temporary.
  EXPECT_THROW(save_scene_file(make_preset("octagon").value(), dir / "a_directory"), std::runtime_error);
  EXPECT_THROW(write_file_atomically(dir / "a_directory", "text"), std::runtime_error);
  {
    AtomicFile f(dir / "abandoned.txt");
    f.put("never committed");
  }
  std::vector<std::string> names;
  for (const auto& e : std::filesystem::directory_iterator(dir)) names.push_back(e.path().filename().string());
  EXPECT_EQ(names, std::vector<std::string>{"a_directory"});
  write_file_atomically(dir / "done.txt", "whole");
  std::ifstream in(dir / "done.txt");
  std::string got;
  std::getline(in, got);
  EXPECT_EQ(got, "whole");
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace psys
