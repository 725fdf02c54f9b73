// The field declarations (scene_fields.hpp) drive scene files, checkpoints,
// validate_scene and permute_particles: every declared field round-trips through
// both formats, both readers refuse the same bad values naming the same element
// and field, and a reorder moves every per-particle field and renumbers every
// index field.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <numbers>
#include <set>
#include <string>
#include <vector>

#include "psys/checkpoint.hpp"
#include "psys/forces.hpp"
#include "psys/presets.hpp"
#include "psys/scene_fields.hpp"
#include "psys/scene_io.hpp"
#include "test_scenes.hpp"

namespace {

using namespace psys;
using json = nlohmann::ordered_json;

// All six arrays non-empty, with per-element values away from their defaults
// (checked by EveryFieldIsAwayFromItsDefaultSomewhere), at least two elements each.
Scene full_scene() {
  Scene s;
  s.name = "full";
  s.params.bending_stiffness = 0.02;
  s.params.bending_damping = 0.001;
  const Vec2 x[] = {{0.0, 0.0}, {0.3, 0.05}, {0.1, 0.4}, {-0.2, 0.25}, {0.45, 0.5}};
  for (int i = 0; i < 5; ++i)
    s.particles.add(x[i], Vec2(0.1 * i, -0.2), i == 2 ? 0.25 : s.params.particle_mass, i == 3 ? 0.05 : 0.03, i == 4);
  s.add_spring(0, 1), s.add_spring(1, 2), s.add_spring(2, 3);
  s.springs.rest[1] = 0.123, s.springs.stiffness[2] = 77.0, s.springs.damping[0] = 0.5;
  s.add_triangle(0, 1, 2), s.add_triangle(2, 3, 0);
  s.triangles.rest_area[0] = 0.011, s.triangles.stiffness[1] = 4321.0;
  for (const auto [i, j, k] : {std::array<Index, 3>{0, 1, 2}, {1, 2, 3}, {3, 0, 4}})
    fields::add_element(s, fields::array<Bends>(), i, j, k);
  s.bends.rest_angle[1] = 1.25, s.bends.stiffness[0] = 0.5, s.bends.damping[2] = 0.25;
  s.planes.add(0, 1, 1), s.planes.add(-2, 1, 3);
  s.drags.particle = {1, 3};
  s.drags.stiffness = {s.params.drag_stiffness, 55.0};
  s.drags.damping = {2.5, s.params.drag_damping};
  s.drags.path = {{Keyframe{0.0, Vec2(0.3, 0.05)}, Keyframe{0.5, Vec2(0.6, 0.1)}}, {Keyframe{0.25, Vec2(0.0, 0.0)}}};
  return s;
}

Checkpoint as_checkpoint(const Scene& s) {
  Checkpoint c;
  c.scene = s;
  c.application = "{}";
  return c;
}

template <class T>
bool same_value(const T& a, const T& b) {
  if constexpr (std::is_same_v<T, std::vector<Keyframe>>) {
    if (a.size() != b.size()) return false;
    for (std::size_t q = 0; q < a.size(); ++q)
      if (a[q].t != b[q].t || a[q].y != b[q].y) return false;
    return true;
  } else {
    return std::memcmp(static_cast<const void*>(&a), static_cast<const void*>(&b), sizeof(T)) == 0;
  }
}

TEST(SceneFields, EveryMemberIsDeclaredOnceWithDistinctKeys) {
  // Compile time: scene_fields.hpp's static_asserts; here the same count, visibly,
  // and names and file keys unique within each array.
  EXPECT_EQ(sizeof(Particles), 7 * sizeof(std::vector<double>));
  int arrays = 0;
  fields::for_each_array([&](const auto& d) {
    ++arrays;
    using A = typename std::remove_cvref_t<decltype(d)>::array_type;
    EXPECT_EQ(sizeof(A), std::tuple_size_v<std::remove_cvref_t<decltype(d.fields)>> * sizeof(std::vector<double>))
        << d.name;
    std::set<std::string_view> names, keys;
    fields::for_each_field(d, [&](const auto& f) {
      EXPECT_TRUE(names.insert(f.name).second) << d.name << "." << f.name;
      for (std::size_t c = 0; c < f.key_count(); ++c) EXPECT_TRUE(keys.insert(f.key(c)).second) << f.key(c);
      if (f.kind == fields::Kind::derived) {
        EXPECT_NE(f.derive, nullptr) << f.name;
      }
      if (f.fallback == fields::Default::parameter) {
        EXPECT_NE(f.parameter, nullptr) << f.name;
      }
      if (f.fallback == fields::Default::computed) {
        EXPECT_NE(f.computed, nullptr) << f.name;
      }
    });
  });
  EXPECT_EQ(arrays, 6);
}

// Every parameter (PSYS_PARAMETERS) names its group, a force kind or one of the
// few others, unique names; an editable one's slider holds its default and only
// valid values; every per-element default parameter belongs to its array's kind.
TEST(SceneFields, EveryParameterIsDeclaredWithAGroupAndAValidSlider) {
  std::set<std::string_view> groups = {"step", "scene", "collisions", "implicit"};
  for (const ForceKind k : kAllForceKinds) groups.insert(to_string(k));
  std::set<std::string_view> names;
  const Parameters defaults;
  int editable = 0;
  for (const ParameterInfo& p : parameter_table()) {
    EXPECT_TRUE(names.insert(p.name).second) << p.name;
    EXPECT_TRUE(groups.count(p.group)) << p.name << ": group " << p.group;
    EXPECT_FALSE(p.unit.empty()) << p.name;
    EXPECT_FALSE(p.meaning.empty()) << p.name;
    if (p.slider_max == 0.0) continue;
    ++editable;
    EXPECT_LT(p.slider_min, p.slider_max) << p.name;
    EXPECT_NO_THROW(check_parameter(p, p.slider_min, "t", std::string(p.name))) << p.name;
    EXPECT_NO_THROW(check_parameter(p, p.slider_max, "t", std::string(p.name))) << p.name;
    const double d = defaults.*(p.member);
    EXPECT_TRUE(d >= p.slider_min && d <= p.slider_max) << p.name << " default " << d;
  }
  EXPECT_GE(editable, 15);  // everything the viewer's panel had, and the bends'
  // A per-element field that defaults to a parameter: that parameter's group is a
  // force kind (springs' stiffness is the spring kind's), except the particles'.
  fields::for_each_array([&](const auto& d) {
    fields::for_each_field(d, [&](const auto& f) {
      if (f.fallback != fields::Default::parameter) return;
      for (const ParameterInfo& p : parameter_table())
        if (p.member == f.parameter) {
          EXPECT_TRUE(d.name == "particles" ? p.group == "scene" : p.group != "scene")
              << d.name << "." << f.name << ": " << p.name << " in " << p.group;
        }
    });
  });
}

// add_element builds what a file leaving every optional field out means: a scene
// whose bends and springs are added in code equals the same scene read back from a
// file that gives only their particles.
TEST(SceneFields, AddElementEqualsAFileThatGivesOnlyTheParticles) {
  Scene s = full_scene();
  const std::size_t k = fields::add_element(s, fields::array<Bends>(), 4, 0, 1);
  EXPECT_EQ(s.bends.ijk[k], (std::array<Index, 3>{4, 0, 1}));
  EXPECT_EQ(s.bends.stiffness[k], s.params.bending_stiffness);
  EXPECT_EQ(s.bends.damping[k], s.params.bending_damping);
  EXPECT_EQ(s.bends.rest_angle[k], bend_angle(s.particles.x[4], s.particles.x[0], s.particles.x[1]));
  const std::size_t q = fields::add_element(s, fields::array<Springs>(), 4, 2);
  EXPECT_EQ(s.springs.rest[q], (s.particles.x[4] - s.particles.x[2]).norm());
  EXPECT_EQ(s.springs.stiffness[q], s.params.spring_stiffness);
  json j = json::parse(scene_to_json(s));
  for (const char* a : {"bends", "springs"}) {
    json& e = j[a].back();
    for (auto it = e.begin(); it != e.end();)
      it = (it.key() == "i" || it.key() == "j" || it.key() == "k") ? std::next(it) : e.erase(it);
  }
  test::expect_same_scene(scene_from_json(j.dump(), "t"), s);
}

// Otherwise the round trips below would not show a field the writer leaves out.
TEST(SceneFields, EveryFieldIsAwayFromItsDefaultSomewhere) {
  const Scene s = full_scene();
  fields::for_each_array([&](const auto& d) {
    const auto& a = s.*(d.member);
    fields::for_each_field(d, [&](const auto& f) {
      using T = typename std::remove_cvref_t<decltype(f)>::value_type;
      const auto& v = a.*f.member;
      ASSERT_GE(v.size(), 2u) << d.name << "." << f.name;
      if (f.kind != fields::Kind::value) return;
      bool away = false;
      for (std::size_t k = 0; k < v.size(); ++k) {
        if constexpr (std::is_same_v<T, double>) {
          if (f.fallback == fields::Default::parameter) away = away || v[k] != s.params.*(f.parameter);
          if (f.fallback == fields::Default::computed) away = away || v[k] != f.computed(s, Index(k));
        }
        if constexpr (std::is_same_v<T, Vec2>) away = away || v[k] != Vec2::Zero();
        if constexpr (std::is_same_v<T, std::uint8_t>) away = away || v[k] != 0;
        if (f.fallback == fields::Default::required) away = true;
      }
      EXPECT_TRUE(away) << d.name << "." << f.name << " is at its default everywhere";
    });
  });
}

TEST(SceneFields, EveryFieldRoundTripsThroughAFileAndACheckpoint) {
  const Scene s = full_scene();
  validate_scene(s, "full");
  const std::string text = scene_to_json(s);
  ASSERT_NE(text.find("\"bends\""), std::string::npos);
  test::expect_same_scene(s, scene_from_json(text, "full.json"));
  EXPECT_EQ(scene_to_json(scene_from_json(text, "full.json")), text);
  test::expect_same_scene(s, decode_checkpoint(encode_checkpoint(as_checkpoint(s)), "full.bin").scene);
}

// A bad value for each field (and each component of an index field), as a scene
// file and as a checkpoint: both refused, naming the same element and field.
struct Refusal {
  std::string where;
  std::string what;                        // expected in both errors
  std::function<void(json&)> file;         // spoils the scene file (none: files cannot say it)
  std::function<void(Scene&)> checkpoint;  // spoils the checkpoint's scene
  bool same_message = true;                // false: a file says it in its own terms (a type, not a range)
};

constexpr double kInf = std::numeric_limits<double>::infinity();
// A string value the test replaces with 1e999 in the file's text: JSON has no infinity.
const std::string kOverflow = "__overflow__";
const std::string kOverflowText = "\"" + kOverflow + "\"";

std::vector<Refusal> refusals(const Scene& s, std::map<std::string, int>& per_field) {
  std::vector<Refusal> out;
  fields::for_each_array([&](const auto& d) {
    const auto& a = s.*(d.member);
    const std::size_t k = (a.*(std::get<0>(d.fields).member)).size() - 1;  // the last element
    const std::string name(d.name), at = name + "[" + std::to_string(k) + "]";
    fields::for_each_field(d, [&](const auto& f) {
      using T = typename std::remove_cvref_t<decltype(f)>::value_type;
      const auto member = f.member;
      const auto dm = d.member;
      const std::string field = name + "." + std::string(f.name);
      const auto add = [&](Refusal r) {
        ++per_field[field];
        out.push_back(std::move(r));
      };
      const auto in_file = [name, k](std::string key, json v) {
        return [name, k, key, v](json& doc) { doc[name][k][key] = v; };
      };
      if constexpr (fields::kIndexType<T>) {
        if (f.kind != fields::Kind::particles) return;  // ids: the user's, anything
        const Index n = s.particles.size();
        for (std::size_t c = 0; c < fields::index_count<T>(); ++c) {
          const std::string key(f.key(c));
          const auto set = [=](Index i) { return [=](Scene& sc) { fields::index_ref((sc.*dm.*member)[k], c) = i; }; };
          add({at + "." + key, no_such_particle(n, n), in_file(key, n), set(n)});
          add({at + "." + key, no_such_particle(-1, n), in_file(key, -1), set(-1)});
          if (c > 0) {
            const Index first = fields::index_of((a.*member)[k], 0);
            add({at + "." + key, "different particles (" + key + " and " + std::string(f.key(0)) + " are both",
                 in_file(key, first), set(first)});
          }
        }
      } else if constexpr (std::is_same_v<T, double>) {
        const std::string key(f.name);
        const auto set = [=](double v) { return [=](Scene& sc) { (sc.*dm.*member)[k] = v; }; };
        if (f.kind == fields::Kind::derived) {
          add({at + "." + key, "does not match", nullptr, set((a.*member)[k] * 2 + 1)});
          return;
        }
        add({at + "." + key, "not a finite number", in_file(key, kOverflow), set(kInf), false});
        if (f.check == fields::Check::positive) add({at + "." + key, "must be > 0, got 0", in_file(key, 0), set(0)});
        if (f.check == fields::Check::non_negative)
          add({at + "." + key, "must be >= 0, got -0.5", in_file(key, -0.5), set(-0.5)});
        if (f.check == fields::Check::angle) {
          add({at + "." + key, "(-pi, pi], got 4", in_file(key, 4.0), set(4.0)});
          add({at + "." + key, "(-pi, pi]", in_file(key, -std::numbers::pi), set(-std::numbers::pi)});
        }
      } else if constexpr (std::is_same_v<T, Vec2>) {
        const std::string key(f.name);
        const auto set = [=](Vec2 v) { return [=](Scene& sc) { (sc.*dm.*member)[k] = v; }; };
        if (f.kind == fields::Kind::derived) {
          add({at + "." + key, "does not match", nullptr, set((a.*member)[k] * 2.0)});
          return;
        }
        add({at + "." + key + "[0]", "not a finite number", in_file(key, json::array({kOverflow, 0})),
             set(Vec2(kInf, 0)), false});
        add({at + "." + key + "[1]", "not a finite number", in_file(key, json::array({0, kOverflow})),
             set(Vec2(0, -kInf)), false});
      } else if constexpr (std::is_same_v<T, std::uint8_t>) {
        const std::string key(f.name);
        add({at + "." + key, "", in_file(key, 7), [=](Scene& sc) { (sc.*dm.*member)[k] = 7; }, false});
      } else if constexpr (std::is_same_v<T, std::array<double, 3>>) {
        const auto set = [=](std::array<double, 3> g) { return [=](Scene& sc) { (sc.*dm.*member)[k] = g; }; };
        const auto g = (a.*member)[k];
        for (std::size_t c = 0; c < 3; ++c) {
          auto bad = g;
          bad[c] = kInf;
          add({at + "." + std::string(f.key(c)), "not a finite number", in_file(std::string(f.key(c)), kOverflow),
               set(bad), false});
        }
        const auto both = [name, k](json& doc) { doc[name][k]["a"] = 0, doc[name][k]["b"] = 0; };
        add({at, "a = b = 0 is not a plane", both, set({0, 0, g[2]})});
        const auto big = [name, k](json& doc) { doc[name][k]["a"] = 1.5e308, doc[name][k]["b"] = 1.5e308; };
        add({at, "too large to normalise", big, set({1.5e308, 1.5e308, g[2]})});
      } else if constexpr (std::is_same_v<T, std::vector<Keyframe>>) {
        const std::string key(f.name);
        const auto set = [=](std::vector<Keyframe> p) { return [=](Scene& sc) { (sc.*dm.*member)[k] = p; }; };
        add({at + "." + key, "empty (a drag spring needs at least one keyframe)", in_file(key, json::array()),
             set({})});
        const json two = json::array({{{"t", 1.0}, {"y", {0, 0}}}, {{"t", 1.0}, {"y", {1, 0}}}});
        add({at + "." + key + "[1].t", "keyframe times must increase strictly (1 after 1)", in_file(key, two),
             set({Keyframe{1.0, Vec2(0, 0)}, Keyframe{1.0, Vec2(1, 0)}})});
        const json inf_y = json::array({{{"t", 1.0}, {"y", {0, kOverflow}}}});
        add({at + "." + key + "[0].y[1]", "not a finite number", in_file(key, inf_y),
             set({Keyframe{1.0, Vec2(0, kInf)}}), false});
      } else {
        static_assert(sizeof(T) == 0, "refusals: a field type without a bad value");
      }
    });
  });
  return out;
}

std::pair<std::string, std::string> error_of(const std::function<void()>& read) {
  try {
    read();
  } catch (const SceneError& e) {
    return {e.where(), e.what_failed()};
  }
  return {"", "accepted"};
}

TEST(SceneFields, BothReadersRefuseTheSameBadValues) {
  const Scene s = full_scene();
  std::map<std::string, int> per_field;
  const auto cases = refusals(s, per_field);
  const json good = json::parse(scene_to_json(s));
  for (const Refusal& c : cases) {
    SCOPED_TRACE(c.where + ": " + c.what);
    Checkpoint ck = as_checkpoint(s);
    c.checkpoint(ck.scene);
    const auto [ck_where, ck_what] = error_of([&] { decode_checkpoint(encode_checkpoint(ck), "bad.bin"); });
    EXPECT_EQ(ck_where, c.where) << ck_what;
    EXPECT_NE(ck_what.find(c.what), std::string::npos) << ck_what;
    if (!c.file) continue;
    json doc = good;
    c.file(doc);
    std::string text = doc.dump();
    for (std::size_t p; (p = text.find(kOverflowText)) != std::string::npos;)
      text.replace(p, kOverflowText.size(), "1e999");
    const auto [file_where, file_what] = error_of([&] { scene_from_json(text, "bad.json"); });
    EXPECT_EQ(file_where, c.where) << file_what;
    if (c.same_message)
      EXPECT_EQ(file_what, ck_what);
    else
      EXPECT_NE(file_what, "accepted");
  }
  // Every declared field has a case (ids excepted: any value is a user's id).
  fields::for_each_array([&](const auto& d) {
    fields::for_each_field(d, [&](const auto& f) {
      const std::string field = std::string(d.name) + "." + std::string(f.name);
      if (field != "particles.id") {
        EXPECT_GT(per_field[field], 0) << field << " has no refusal case";
      }
    });
  });
}

// validate_scene is what both readers end with: a scene that a reader accepts
// passes it, and a scene built in code is checked the same way.
TEST(SceneFields, ValidateSceneAcceptsEveryPresetAndNamesTheField) {
  for (const auto& info : presets()) EXPECT_NO_THROW(validate_scene(*make_preset(info.name), "preset"));
  Scene s = full_scene();
  s.springs.stiffness[1] = -3.0;
  try {
    validate_scene(s, "code");
    FAIL();
  } catch (const SceneError& e) {
    EXPECT_EQ(std::string(e.what()), "code: springs[1].stiffness: must be >= 0, got -3");
  }
  s = full_scene();
  s.bends.damping.pop_back();
  try {
    validate_scene(s, "code");
    FAIL();
  } catch (const SceneError& e) {
    EXPECT_EQ(std::string(e.what()), "code: bends.damping: 2 entries for 3 bends");
  }
}

// A reorder moves every per-particle field with its particle and renumbers every
// index field; the other fields of the elements stay as they were.
TEST(SceneFields, PermutationMovesEveryParticleFieldAndRenumbersEveryIndex) {
  const Scene before = full_scene();
  const std::vector<Index> new_to_old = {3, 0, 4, 2, 1};
  Scene after = before;
  permute_particles(after, new_to_old);
  std::vector<Index> old_to_new(new_to_old.size());
  for (std::size_t k = 0; k < new_to_old.size(); ++k) old_to_new[std::size_t(new_to_old[k])] = Index(k);
  int particle_fields = 0, index_fields = 0;
  fields::for_each_field(fields::kParticleArray, [&](const auto& f) {
    ++particle_fields;
    const auto& u = before.particles.*f.member;
    const auto& w = after.particles.*f.member;
    for (std::size_t k = 0; k < w.size(); ++k)
      EXPECT_TRUE(same_value(w[k], u[std::size_t(new_to_old[k])])) << "particles." << f.name << "[" << k << "]";
  });
  EXPECT_EQ(particle_fields, 7);
  // Ids follow their particles: the particle with id i is the old particle i.
  for (Index k = 0; k < after.particles.size(); ++k) EXPECT_EQ(after.particles.id[k], new_to_old[std::size_t(k)]);
  fields::for_each_array([&](const auto& d) {
    if constexpr (!std::is_same_v<typename std::remove_cvref_t<decltype(d)>::array_type, Particles>) {
      fields::for_each_field(d, [&](const auto& f) {
        using T = typename std::remove_cvref_t<decltype(f)>::value_type;
        const auto& u = before.*(d.member).*f.member;
        const auto& w = after.*(d.member).*f.member;
        ASSERT_EQ(u.size(), w.size());
        for (std::size_t k = 0; k < w.size(); ++k) {
          if constexpr (fields::kIndexType<T>) {
            if (f.kind == fields::Kind::particles) {
              if (k == 0) ++index_fields;
              for (std::size_t c = 0; c < fields::index_count<T>(); ++c)
                EXPECT_EQ(fields::index_of(w[k], c), old_to_new[std::size_t(fields::index_of(u[k], c))])
                    << d.name << "[" << k << "]." << f.key(c);
              continue;
            }
          }
          EXPECT_TRUE(same_value(w[k], u[k])) << d.name << "[" << k << "]." << f.name << " changed";
        }
      });
    }
  });
  EXPECT_EQ(index_fields, 4);  // springs, triangles, bends, drag springs
  validate_scene(after, "permuted");
  // The geometry the elements see is the same: rest values still match positions.
  for (Index k = 0; k < after.springs.size(); ++k)
    if (k != 1) {
      EXPECT_EQ(fields::rest_length_of(after, k), after.springs.rest[std::size_t(k)]);
    }
}

// Bends in scene files: i, j (the hinge), k as triangles spell their corners;
// stiffness, damping and rest_angle optional.
TEST(SceneJson, BendsAreReadWithTheirDefaults) {
  const std::string text = R"({"version": 1, "parameters": {"bending_stiffness": 0.3, "bending_damping": 0.01},
    "particles": [{"x": [0, 0]}, {"x": [1, 0]}, {"x": [1, 1]}],
    "bends": [{"i": 0, "j": 1, "k": 2}, {"i": 2, "j": 1, "k": 0, "stiffness": 2, "damping": 0.5, "rest_angle": -1}]})";
  const Scene s = scene_from_json(text, "b.json");
  ASSERT_EQ(s.bends.size(), 2);
  EXPECT_EQ(s.bends.ijk[0], (std::array<Index, 3>{0, 1, 2}));
  EXPECT_EQ(s.bends.stiffness, (std::vector<double>{0.3, 2}));
  EXPECT_EQ(s.bends.damping, (std::vector<double>{0.01, 0.5}));
  EXPECT_EQ(s.bends.rest_angle[0], bend_angle(s.particles.x[0], s.particles.x[1], s.particles.x[2]));
  EXPECT_DOUBLE_EQ(s.bends.rest_angle[0], -std::numbers::pi / 2);  // from (-1, 0) to (0, 1) at the hinge
  EXPECT_EQ(s.bends.rest_angle[1], -1.0);
  const std::string again = scene_to_json(s);
  EXPECT_NE(again.find("\"rest_angle\""), std::string::npos);
  test::expect_same_scene(s, scene_from_json(again, "again"));
  // The writer leaves defaults out, and "bends" out when there are none.
  const json doc = json::parse(again);
  EXPECT_FALSE(doc["bends"][0].contains("stiffness"));
  EXPECT_TRUE(doc["bends"][1].contains("stiffness"));
  EXPECT_EQ(scene_to_json(*make_preset("octagon")).find("bends"), std::string::npos);
}

// --set goes preset -> scene file -> reader: the chain's bends, at the default,
// take the new default.
TEST(SceneJson, OverridesReachTheChainsBends) {
  const Scene chain = *make_preset("chain");
  ASSERT_EQ(chain.bends.size(), 8);
  const Scene s = scene_from_json(scene_to_json(chain), "preset chain", {{"bending_stiffness", 0.05}});
  ASSERT_EQ(s.bends.size(), 8);
  for (double k : s.bends.stiffness) EXPECT_EQ(k, 0.05);
  EXPECT_EQ(s.bends.rest_angle, chain.bends.rest_angle);
}

}  // namespace
