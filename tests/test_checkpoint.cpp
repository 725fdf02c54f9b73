// Checkpoints: a simulation resumed from one continues bit-identically, every
// field survives the round trip, and anything but a whole, valid checkpoint is
// refused with an error naming the place.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "psys/checkpoint.hpp"
#include "psys/scene_io.hpp"
#include "psys/simulation.hpp"
#include "test_draws.hpp"
#include "test_scenes.hpp"

namespace {

using psys::test::same_bits;

using namespace psys;

// The cloth grid with everything on, small enough for every integrator; the
// repulsion makes the arrays reorder every 5 steps, so a checkpoint falls between
// reorders and must keep the current order.
Scene rich_scene() {
  Scene s = test::make_grid(16, 10);
  s.params.time_step = 2e-4;
  return s;
}

SimulationOptions options_for(IntegratorKind k) {
  SimulationOptions o;
  o.integrator = k;
  o.threads = 2;
  o.execution = Execution::always_parallel();
  o.reorder_every = 5;
  return o;
}

class ResumeIsBitIdentical : public testing::TestWithParam<IntegratorKind> {};

TEST_P(ResumeIsBitIdentical, AfterACheckpointMidRun) {
  const SimulationOptions o = options_for(GetParam());
  constexpr int kBefore = 13, kAfter = 17;
  Simulation straight(rich_scene(), o);
  for (int i = 0; i < kBefore; ++i) ASSERT_TRUE(straight.step());
  const std::string bytes = encode_checkpoint(straight, "app data");
  for (int i = 0; i < kAfter; ++i) ASSERT_TRUE(straight.step());

  Checkpoint c = decode_checkpoint(bytes, "mem");
  EXPECT_EQ(c.application, "app data");
  EXPECT_EQ(c.options.integrator, GetParam());
  SimulationOptions ro = c.options;
  ro.threads = 1;  // the thread count is not part of the state
  Simulation resumed(std::move(c.scene), ro);
  resumed.restore(c.state);
  EXPECT_EQ(resumed.steps_taken(), kBefore);
  for (int i = 0; i < kAfter; ++i) ASSERT_TRUE(resumed.step());

  EXPECT_TRUE(same_bits(resumed.scene().particles.x, straight.scene().particles.x));
  EXPECT_TRUE(same_bits(resumed.scene().particles.v, straight.scene().particles.v));
  EXPECT_EQ(resumed.scene().particles.id, straight.scene().particles.id);
  EXPECT_EQ(resumed.time(), straight.time());
  EXPECT_EQ(resumed.steps_taken(), straight.steps_taken());
  EXPECT_EQ(resumed.reorders(), straight.reorders());
  EXPECT_GT(straight.reorders(), 0);
  EXPECT_EQ(resumed.solver_summary().cg_iterations, straight.solver_summary().cg_iterations);
  EXPECT_EQ(resumed.solver_summary().worst_residual, straight.solver_summary().worst_residual);
}

INSTANTIATE_TEST_SUITE_P(EveryIntegrator, ResumeIsBitIdentical, testing::ValuesIn(kAllIntegrators),
                         [](const auto& param_info) {
                           std::string n(to_string(param_info.param));
                           for (char& ch : n)
                             if (ch == '-') ch = '_';
                           return n;
                         });

// Without its warm start the implicit step takes other CG iterations: the test
// above would not notice a lost warm start otherwise.
TEST(Checkpoint, TheWarmStartIsPartOfTheState) {
  const SimulationOptions o = options_for(IntegratorKind::implicit_euler);
  Simulation a(rich_scene(), o);
  for (int i = 0; i < 6; ++i) ASSERT_TRUE(a.step());
  SimulationState s = a.state();
  ASSERT_EQ(s.integrator.per_particle.size(), 2u);
  EXPECT_EQ(s.integrator.scalars.at(0), 2.0);  // two solutions kept: extrapolating
  Checkpoint c = decode_checkpoint(encode_checkpoint(a, ""), "mem");
  c.state.integrator = IntegratorState{};  // what a checkpoint without it would resume
  Simulation cold(c.scene, c.options);
  cold.restore(c.state);
  ASSERT_TRUE(cold.step());
  ASSERT_TRUE(a.step());
  EXPECT_FALSE(same_bits(cold.scene().particles.v, a.scene().particles.v));
}

TEST(Checkpoint, EveryFieldSurvives) {
  Scene s = rich_scene();
  s.name = "every field";
  s.recommended_integrator = IntegratorKind::midpoint;
  s.params.restitution = 0.25;
  s.toggles.external = ExternalForce::center;
  s.toggles.collisions = CollisionMode::impulse;
  s.planes.add(0.3, -1.0, 0.7);
  s.particles.locked[3] = 1;
  s.particles.inv_mass[3] = 0.0;
  s.particles.v[3] = Vec2::Zero();                  // a locked particle is at rest (checkpoints refuse one that is not)
  std::swap(s.particles.id[4], s.particles.id[5]);  // ids: any order of the indices (a reorder's)
  s.springs.stiffness[2] = 12.5;
  s.triangles.stiffness[1] = 7.0;
  SimulationOptions o = options_for(IntegratorKind::implicit_euler);
  o.implicit.preconditioner = Preconditioner::jacobi;
  o.implicit.newton_iterations = 3;
  o.implicit.newton_tolerance = 1e-5;
  o.implicit.warm_start = ImplicitSettings::WarmStart::previous;
  o.implicit.single_precision_matrix = true;
  o.reorder_every = 0;
  o.require_convergence = true;
  Simulation sim(s, o);
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(sim.step());
  const Checkpoint c = decode_checkpoint(encode_checkpoint(sim, ""), "mem");
  test::expect_same_scene(c.scene, sim.scene());
  EXPECT_EQ(c.options.integrator, o.integrator);
  EXPECT_EQ(c.options.implicit.preconditioner, o.implicit.preconditioner);
  EXPECT_EQ(c.options.implicit.newton_iterations, o.implicit.newton_iterations);
  EXPECT_EQ(c.options.implicit.newton_tolerance, o.implicit.newton_tolerance);
  EXPECT_EQ(c.options.implicit.warm_start, o.implicit.warm_start);
  EXPECT_EQ(c.options.implicit.single_precision_matrix, o.implicit.single_precision_matrix);
  EXPECT_EQ(c.options.reorder_every, o.reorder_every);
  EXPECT_EQ(c.options.require_convergence, o.require_convergence);
  const SimulationState st = sim.state();
  EXPECT_EQ(c.state.time, st.time);
  EXPECT_EQ(c.state.clock_base, st.clock_base);
  EXPECT_EQ(c.state.clock_h, st.clock_h);
  EXPECT_EQ(c.state.clock_base_step, st.clock_base_step);
  EXPECT_EQ(c.state.steps, st.steps);
  EXPECT_EQ(c.state.reorders, st.reorders);
  EXPECT_EQ(c.state.solver.cg_iterations, st.solver.cg_iterations);
  EXPECT_EQ(c.state.solver.newton_iterations, st.solver.newton_iterations);
  EXPECT_EQ(c.state.solver.max_cg_iterations, st.solver.max_cg_iterations);
  EXPECT_EQ(c.state.solver.unconverged_steps, st.solver.unconverged_steps);
  EXPECT_EQ(c.state.solver.worst_residual, st.solver.worst_residual);
  ASSERT_EQ(c.state.integrator.per_particle.size(), st.integrator.per_particle.size());
  for (std::size_t k = 0; k < st.integrator.per_particle.size(); ++k)
    EXPECT_TRUE(same_bits(c.state.integrator.per_particle[k], st.integrator.per_particle[k]));
  EXPECT_EQ(c.state.integrator.scalars, st.integrator.scalars);
}

// The error a decode gives, or "" if it succeeds.
std::string decode_error(const std::string& bytes) {
  try {
    decode_checkpoint(bytes, "ck.bin");
  } catch (const SceneError& e) {
    EXPECT_EQ(e.source(), "ck.bin");
    return e.where() + ": " + e.what_failed();
  }
  return "";
}

std::string small_checkpoint() {
  Scene s = test::make_grid(4, 3);
  Simulation sim(s, options_for(IntegratorKind::implicit_euler));
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(sim.step());
  return encode_checkpoint(sim, "{}");
}

TEST(CheckpointRefuses, EveryTruncation) {
  const std::string whole = small_checkpoint();
  ASSERT_EQ(decode_error(whole), "");
  for (std::size_t n = 0; n < whole.size(); ++n) {
    const std::string e = decode_error(whole.substr(0, n));
    ASSERT_NE(e, "") << "a checkpoint cut to " << n << " of " << whole.size() << " bytes was read";
    if (n >= 32) {
      ASSERT_NE(e.find("truncated"), std::string::npos) << n << ": " << e;
    }
  }
  EXPECT_NE(decode_error(whole + "x").find("trailing data"), std::string::npos);
}

TEST(CheckpointRefuses, EveryFlippedBit) {
  const std::string whole = small_checkpoint();
  for (std::size_t i = 0; i < whole.size(); i += 7)
    for (int bit : {0, 5}) {
      std::string b = whole;
      b[i] = char(b[i] ^ (1 << bit));
      ASSERT_NE(decode_error(b), "") << "byte " << i << " bit " << bit;
    }
}

TEST(CheckpointRefuses, TheHeaderCases) {
  const std::string whole = small_checkpoint();
  EXPECT_NE(decode_error("").find("not a psys checkpoint"), std::string::npos);
  EXPECT_NE(decode_error("{\"format\": 1}").find("not a psys checkpoint"), std::string::npos);
  std::string v = whole;
  v[8] = 9;  // version 9
  EXPECT_NE(
      decode_error(v).find("format version 9, this psys reads version " + std::to_string(kCheckpointFormatVersion)),
      std::string::npos);
  std::string m = whole;
  std::swap(m[12], m[15]);
  EXPECT_NE(decode_error(m).find("other byte order"), std::string::npos);
  std::string c = whole;
  c[c.size() / 2] = char(c[c.size() / 2] ^ 0x10);
  EXPECT_NE(decode_error(c).find("checksum mismatch"), std::string::npos);
}

// Checkpoints with a valid checksum but values no run could have: each is refused
// with the place named.
TEST(CheckpointRefuses, ValuesOutOfRange) {
  const std::string whole = small_checkpoint();
  const Checkpoint good = decode_checkpoint(whole, "ck.bin");
  struct Case {
    std::string where;
    void (*spoil)(Checkpoint&);
  };
  const std::string newton = "options.newton_iterations: must be 0 (auto) or in [1, " +
                             std::to_string(kMaxNewtonIterations) + "] (as --newton), got ";
  const Case cases[] = {
      {"springs[1].j: particle 99 does not exist (the scene has 12 particles)",
       [](Checkpoint& c) { c.scene.springs.ij[1][1] = 99; }},
      {"springs[0].i: particle -1 does not exist", [](Checkpoint& c) { c.scene.springs.ij[0][0] = -1; }},
      {"triangles[2].i: particle 1000 does not exist", [](Checkpoint& c) { c.scene.triangles.ijk[2][0] = 1000; }},
      {"particles[5].mass: must be > 0, got -1", [](Checkpoint& c) { c.scene.particles.mass[5] = -1.0; }},
      {"particles[2].x[0]: not a finite number", [](Checkpoint& c) { c.scene.particles.x[2].x() = NAN; }},
      {"particles[0].locked: must be 0 or 1", [](Checkpoint& c) { c.scene.particles.locked[0] = 7; }},
      {"particles[4].v: particle 4 is locked: its velocity must be zero, got (0.5, 0)",
       [](Checkpoint& c) {
         c.scene.particles.locked[4] = 1;
         c.scene.particles.inv_mass[4] = 0.0;
         c.scene.particles.v[4] = Vec2(0.5, 0.0);
       }},
      {"name: not valid UTF-8 text", [](Checkpoint& c) { c.scene.name = "bad \xff name"; }},
      {"parameters.repulsion_radius: the neighbour list's reach",
       [](Checkpoint& c) { c.scene.params.repulsion_radius = 1e300; }},
      {"particles[1].inv_mass: does not match the mass and the lock",
       [](Checkpoint& c) { c.scene.particles.inv_mass[1] = 3.0; }},
      {"particles: 3 entries where there are", [](Checkpoint& c) { c.scene.particles.radius.resize(3); }},
      {"parameters.time_step:", [](Checkpoint& c) { c.scene.params.time_step = -1.0; }},
      // Integrators by name: one this psys does not have is refused naming the ones it has.
      {"scene: unknown recommended integrator \"?\" (this psys has euler, symplectic-euler, ",
       [](Checkpoint& c) { c.scene.recommended_integrator = IntegratorKind(9); }},
      {"options: unknown integrator \"?\" (this psys has euler,",
       [](Checkpoint& c) { c.options.integrator = IntegratorKind(-1); }},
      {"planes[0].normal: does not match a, b", [](Checkpoint& c) { c.scene.planes.normal[0] *= 2.0; }},
      {"drag_springs[0].particle: particle 12 does not exist", [](Checkpoint& c) { c.scene.drags.particle[0] = 12; }},
      {"drag_springs[0].path: empty (a drag spring needs at least one keyframe)",
       [](Checkpoint& c) { c.scene.drags.path[0].clear(); }},
      {"drag_springs[0].path[1].t: keyframe times must increase strictly (-5 after 0)",
       [](Checkpoint& c) { c.scene.drags.path[0][1].t = -5.0; }},
      // As a scene file: times increase strictly, and a scene has a particle.
      {"drag_springs[0].path[1].t: keyframe times must increase strictly",
       [](Checkpoint& c) { c.scene.drags.path[0][1].t = c.scene.drags.path[0][0].t; }},
      {"particles: empty (a scene needs at least one particle)",
       [](Checkpoint& c) { c.scene.particles = Particles{}; }},
      {newton + "-1", [](Checkpoint& c) { c.options.implicit.newton_iterations = -1; }},
      // Every option and counter past the checksum, in the command line's ranges.
      {newton + std::to_string(kMaxNewtonIterations + 1),
       [](Checkpoint& c) { c.options.implicit.newton_iterations = kMaxNewtonIterations + 1; }},
      {newton + "1000000", [](Checkpoint& c) { c.options.implicit.newton_iterations = 1000000; }},
      {newton + "2147483647", [](Checkpoint& c) { c.options.implicit.newton_iterations = 2147483647; }},
      {"options.newton_tolerance: must be in [0, 1], got -1",
       [](Checkpoint& c) { c.options.implicit.newton_tolerance = -1.0; }},
      {"options.newton_tolerance: must be in [0, 1], got nan",
       [](Checkpoint& c) { c.options.implicit.newton_tolerance = NAN; }},
      {"options.newton_tolerance: must be in [0, 1], got 5",
       [](Checkpoint& c) { c.options.implicit.newton_tolerance = 5; }},
      {"options.reorder_every: must be >= 0 (as --reorder-every), got -2",
       [](Checkpoint& c) { c.options.reorder_every = -2; }},
      {"state.time: 1e+308 is not where its clock stands", [](Checkpoint& c) { c.state.time = 1e308; }},
      {"state.clock_base: must be in [0, 10 s x steps], got 1e+308",
       [](Checkpoint& c) { c.state.time = c.state.clock_base = 1e308; }},
      {"state.clock_h: must be 0 or in [1e-9, 10] s, got 20", [](Checkpoint& c) { c.state.clock_h = 20.0; }},
      {"state.clock_h: must be 0 or in [1e-9, 10] s, got inf", [](Checkpoint& c) { c.state.clock_h = INFINITY; }},
      {"state.steps: must be in [0, 10^12], got -1", [](Checkpoint& c) { c.state.steps = -1; }},
      {"state.steps: must be in [0, 10^12], got 2000000000000",
       [](Checkpoint& c) { c.state.steps = 2'000'000'000'000; }},
      {"state.reorders: must be in [0, steps = 3], got 4", [](Checkpoint& c) { c.state.reorders = 4; }},
      {"state.solver.steps: must be in [0, steps + 1 = 4], got -1", [](Checkpoint& c) { c.state.solver.steps = -1; }},
      {"state.solver.unconverged_steps: must be in [0, solver.steps = 3], got -7",
       [](Checkpoint& c) { c.state.solver.unconverged_steps = -7; }},
      {"state.solver.newton_iterations: must be in [0, " + std::to_string(kMaxNewtonIterations) +
           " solver.steps = " + std::to_string(3 * kMaxNewtonIterations) + "], got -1",
       [](Checkpoint& c) { c.state.solver.newton_iterations = -1; }},
      {"state.solver.max_cg_iterations: out of range, got -1",
       [](Checkpoint& c) { c.state.solver.max_cg_iterations = -1; }},
      {"state.solver.cg_iterations: -3 does not fit 3 steps", [](Checkpoint& c) { c.state.solver.cg_iterations = -3; }},
      {"state.solver.worst_residual: must be >= 0, got -1", [](Checkpoint& c) { c.state.solver.worst_residual = -1; }},
      {"particles[1].id: ids must be 0 to 11, each once; got 0 twice",
       [](Checkpoint& c) { c.scene.particles.id[1] = 0; }},
      {"particles[3].id: ids must be 0 to 11, each once; got -5", [](Checkpoint& c) { c.scene.particles.id[3] = -5; }},
      {"particles[0].mass: mass 1e-320 is too small: 1/mass overflows",
       [](Checkpoint& c) { c.scene.particles.mass[0] = 1e-320; }},
      {"particles[0].x: |x| = ", [](Checkpoint& c) { c.scene.params.escape_radius = 1e-9; }},
      {"integrator_state.scalars[0]: not finite", [](Checkpoint& c) { c.state.integrator.scalars[0] = NAN; }},
      {"neighbour_list[2]: position not finite",
       [](Checkpoint& c) {
         c.state.neighbour_list_x.assign(c.scene.particles.x.size(), Vec2(0, 0));
         c.state.neighbour_list_x[2].y() = INFINITY;
       }},
      {"neighbour_list: neighbour list positions: 5 entries for 12",
       [](Checkpoint& c) { c.state.neighbour_list_x.assign(5, Vec2(0, 0)); }},
      {"state.clock_base_step: must be in [0, steps = 3], got 4",
       [](Checkpoint& c) { c.state.clock_base_step = c.state.steps + 1; }},
      {"integrator_state: array 1 has 5 entries for 12",
       [](Checkpoint& c) { c.state.integrator.per_particle[1].resize(5); }},
  };
  ASSERT_EQ(good.state.steps, 3);
  ASSERT_EQ(good.state.solver.steps, 3);
  ASSERT_FALSE(good.state.integrator.scalars.empty());
  for (const Case& k : cases) {
    Checkpoint c = good;
    k.spoil(c);
    const std::string e = decode_error(encode_checkpoint(c));
    EXPECT_NE(e.find(k.where), std::string::npos) << "expected \"" << k.where << "\", got \"" << e << "\"";
  }
}

// A length prefix of 2^60 in a checkpoint whose checksum is right: refused from
// the bytes left, before anything is allocated.
TEST(CheckpointRefuses, AHugeCountWithoutAllocating) {
  const std::string whole = small_checkpoint();
  std::string payload = whole.substr(24, whole.size() - 28);
  // The application string's length: after its section name.
  const std::size_t at = 8 + std::string("application").size();
  const std::uint64_t huge = std::uint64_t(1) << 60;
  std::memcpy(payload.data() + at, &huge, sizeof huge);
  ASSERT_EQ(decode_error(seal_checkpoint(whole.substr(24, whole.size() - 28))), "");  // the framing is right
  const std::string e = decode_error(seal_checkpoint(payload));
  EXPECT_NE(e.find("application: claims 1152921504606846976 entries"), std::string::npos) << e;
}

TEST(Checkpoint, RestoreRefusesAStateThatDoesNotFit) {
  Simulation sim(test::make_grid(4, 3), options_for(IntegratorKind::implicit_euler));
  SimulationState s = sim.state();
  s.integrator.per_particle = {std::vector<Vec2>(5), std::vector<Vec2>(5)};
  s.integrator.scalars = {1.0, 1e-3};
  EXPECT_THROW(sim.restore(s), std::invalid_argument);
  Simulation explicit_sim(test::make_grid(4, 3), options_for(IntegratorKind::verlet));
  s.integrator.per_particle.clear();
  EXPECT_THROW(explicit_sim.restore(s), std::invalid_argument);  // verlet carries nothing
  EXPECT_EQ(explicit_sim.steps_taken(), 0);
}

}  // namespace

namespace {

const std::filesystem::path kFuzzDir = std::filesystem::path(PSYS_SOURCE_DIR) / "tests" / "fuzz";

std::string read_file(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// A seed's format version: K for NAME.vK.payload, else the current one.
int seed_version(const std::filesystem::path& seed) {
  const std::string version = seed.stem().extension().string();  // ".vK" or ""
  return version.rfind(".v", 0) == 0 ? std::stoi(version.substr(2)) : kCheckpointFormatVersion;
}

// The fuzzer's seeds (payloads of checkpoints psys run wrote, of every format
// version read) decode: one of the current version encodes back to its bytes, an
// older one to a checkpoint of the current version that decodes to the same. Every
// saved fuzzer input is decoded or refused, never anything else.
TEST(CheckpointFuzzSeeds, DecodeOrAreRefused) {
  const std::filesystem::path& fuzz = kFuzzDir;
  int seeds = 0, old_seeds = 0;
  for (const auto& f : std::filesystem::directory_iterator(fuzz / "corpus_checkpoint")) {
    SCOPED_TRACE(f.path().string());
    const int version = seed_version(f.path());
    ASSERT_GE(version, kOldestCheckpointFormatVersion);
    ASSERT_LE(version, kCheckpointFormatVersion);
    const std::string framed = seal_checkpoint(read_file(f.path()), version);
    const Checkpoint c = decode_checkpoint(framed, f.path().string());
    const std::string current = encode_checkpoint(c);
    if (version == kCheckpointFormatVersion) {
      EXPECT_EQ(current, framed);
    } else {
      EXPECT_EQ(encode_checkpoint(decode_checkpoint(current, "current")), current);
      ++old_seeds;
    }
    EXPECT_GT(c.scene.particles.size(), 0);
    ++seeds;
  }
  EXPECT_GE(seeds, 6);
  EXPECT_GE(old_seeds, 3);
  const auto saved = fuzz / "regressions_checkpoint";
  if (std::filesystem::exists(saved))
    for (const auto& f : std::filesystem::directory_iterator(saved))
      for (int version = kOldestCheckpointFormatVersion; version <= kCheckpointFormatVersion; ++version) {
        SCOPED_TRACE(f.path().string() + " as version " + std::to_string(version));
        try {
          decode_checkpoint(seal_checkpoint(read_file(f.path()), version), f.path().string());
        } catch (const SceneError&) {
        }
      }
}

// Format version 5 stored the integrators by their position in the list of then.
// Its checkpoint of a jelly run with Verlet (the jelly's own integrator being
// implicit Euler) reads as the current version's checkpoint of the same run.
TEST(Checkpoint, ReadsFormatVersion5) {
  const auto seeds = kFuzzDir / "corpus_checkpoint";
  const Checkpoint old = decode_checkpoint(seal_checkpoint(read_file(seeds / "jelly-verlet.v5.payload"), 5), "v5");
  const std::string current = seal_checkpoint(read_file(seeds / "jelly-verlet.payload"));
  const Checkpoint now = decode_checkpoint(current, "current");
  for (const Checkpoint* c : {&old, &now}) {
    EXPECT_EQ(c->scene.recommended_integrator, IntegratorKind::implicit_euler);
    EXPECT_EQ(c->options.integrator, IntegratorKind::verlet);
    EXPECT_EQ(c->state.steps, 10);  // the last checkpoint of the 20 steps
  }
  EXPECT_EQ(encode_checkpoint(old), current);  // the same, bit for bit
}

// Version 5's integrator bytes are checked as that version's decoder did.
TEST(CheckpointRefuses, Version5IntegratorsOutOfRange) {
  const std::string payload = read_file(kFuzzDir / "corpus_checkpoint" / "jelly-verlet.v5.payload");
  const auto length_at = [&](std::size_t at) {
    std::uint64_t n = 0;
    std::memcpy(&n, payload.data() + at, sizeof n);
    return std::size_t(n);
  };
  std::size_t at = 8 + std::string("application").size();  // past the first section's name
  at += 8 + length_at(at);                                 // the application string
  at += 8 + std::string("scene").size();
  at += 8 + length_at(at);    // the scene's name
  ASSERT_EQ(payload[at], 5);  // 1 + implicit Euler's position
  std::string bad = payload;
  bad[at] = 10;
  EXPECT_NE(decode_error(seal_checkpoint(bad, 5)).find("scene: unknown recommended integrator 10"), std::string::npos);
  const std::string options("\x07\0\0\0\0\0\0\0options", 15);  // the section's name
  const std::size_t o = payload.find(options) + options.size();
  ASSERT_EQ(payload[o], 3);  // Verlet's position
  bad = payload;
  bad[o] = 5;
  EXPECT_NE(decode_error(seal_checkpoint(bad, 5)).find("options: unknown integrator 5"), std::string::npos);
  // The version before 5 is not read.
  EXPECT_NE(decode_error(seal_checkpoint(payload, 4)).find("format version 4, this psys reads version"),
            std::string::npos);
}

}  // namespace
