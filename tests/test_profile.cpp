// Phase profiling (profile.hpp): the phases of a step add up to its wall time, the
// expected phases show up, profiling changes no result, and the trace nests.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "psys/presets.hpp"
#include "psys/profile.hpp"
#include "psys/simulation.hpp"

namespace {

using namespace psys;
using Clock = std::chrono::steady_clock;

void spin_for(std::chrono::microseconds d) {
  const auto end = Clock::now() + d;
  while (Clock::now() < end) {
  }
}

struct Case {
  std::string preset;
  Index n;
  IntegratorKind integrator;
  CollisionMode collisions;
  std::vector<Phase> expected;  // phases that must take time
};

std::string name_of(const Case& c) {
  std::string s = c.preset + "_" + std::to_string(c.n) + "_" + std::string(to_string(c.integrator));
  std::replace(s.begin(), s.end(), '-', '_');
  return s;
}

void PrintTo(const Case& c, std::ostream* os) { *os << name_of(c); }

class ProfileSteps : public ::testing::TestWithParam<Case> {};

Simulation make_sim(const Case& c, bool pin_serial_below_zero) {
  Scene scene = *make_preset(c.preset, PresetOptions{c.n});
  scene.toggles.collisions = c.collisions;
  SimulationOptions o;
  o.integrator = c.integrator;
  o.threads = 2;
  o.reorder_every = 5;                                         // so that reordering is timed too
  if (pin_serial_below_zero) o.execution = Execution{512, 0};  // the parallel paths, on a small scene
  return Simulation(std::move(scene), o);
}

// The phases' sum equals the wall time of the steps measured outside, up to what
// step() does outside any scope (a few hundred ns) and the clock reads.
TEST_P(ProfileSteps, PhasesAddUpToStepTime) {
  const Case& c = GetParam();
  Simulation sim = make_sim(c, true);
  Profiler prof;
  sim.set_profiler(&prof);
  constexpr int kSteps = 12;
  Clock::duration outside{};
  for (int k = 0; k < kSteps; ++k) {
    const auto t0 = Clock::now();
    ASSERT_TRUE(sim.step()) << sim.blow_up()->reason;
    outside += Clock::now() - t0;
  }
  const double wall = std::chrono::duration<double>(outside).count();
  EXPECT_EQ(prof.steps(), kSteps);
  // Exclusive times cannot add up to more than the steps took.
  EXPECT_LE(prof.total_seconds(), prof.step_seconds() * (1 + 1e-9));
  EXPECT_NEAR(prof.total_seconds(), prof.step_seconds(), 0.01 * prof.step_seconds() + kSteps * 2e-6);
  EXPECT_NEAR(prof.step_seconds(), wall, 0.01 * wall + kSteps * 2e-6);
  for (Phase ph : c.expected) EXPECT_GT(prof.seconds(ph), 0.0) << to_string(ph);
  // No energy was asked for and nothing was written.
  EXPECT_EQ(prof.calls(Phase::energy), 0);
  EXPECT_EQ(prof.calls(Phase::output), 0);
}

// The same steps with and without a profiler give the same bits.
TEST_P(ProfileSteps, ProfilingChangesNoResult) {
  const Case& c = GetParam();
  Simulation plain = make_sim(c, true), profiled = make_sim(c, true);
  Profiler prof(true);
  profiled.set_profiler(&prof);
  for (int k = 0; k < 8; ++k) {
    ASSERT_TRUE(plain.step());
    ASSERT_TRUE(profiled.step());
  }
  const auto& a = plain.scene().particles;
  const auto& b = profiled.scene().particles;
  ASSERT_EQ(a.size(), b.size());
  for (Index i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a.x[i], b.x[i]) << i;
    ASSERT_EQ(a.v[i], b.v[i]) << i;
  }
}

// Trace events: every phase event lies inside its step's event, and any two events
// of a step are either disjoint or nested.
TEST_P(ProfileSteps, TraceNestsInsideSteps) {
  const Case& c = GetParam();
  Simulation sim = make_sim(c, true);
  Profiler prof(true);
  sim.set_profiler(&prof);
  for (int k = 0; k < 4; ++k) ASSERT_TRUE(sim.step());
  std::map<std::int64_t, TraceEvent> steps;
  std::map<std::int64_t, std::vector<TraceEvent>> phases;
  for (const TraceEvent& e : prof.trace()) {
    EXPECT_GE(e.duration_ns, 0);
    if (e.kind == TraceEvent::Kind::step)
      steps[e.step] = e;
    else
      phases[e.step].push_back(e);
  }
  ASSERT_EQ(steps.size(), 4u);
  for (const auto& [k, s] : steps) {
    ASSERT_FALSE(phases[k].empty()) << k;
    std::int64_t self_total = 0;
    for (const TraceEvent& e : phases[k]) {
      EXPECT_GE(e.begin_ns, s.begin_ns);
      EXPECT_LE(e.begin_ns + e.duration_ns, s.begin_ns + s.duration_ns);
      self_total += e.duration_ns;
    }
    for (const TraceEvent& a : phases[k])
      for (const TraceEvent& b : phases[k]) {
        const std::int64_t a1 = a.begin_ns + a.duration_ns, b1 = b.begin_ns + b.duration_ns;
        const bool disjoint = a1 <= b.begin_ns || b1 <= a.begin_ns;
        const bool nested = (a.begin_ns >= b.begin_ns && a1 <= b1) || (b.begin_ns >= a.begin_ns && b1 <= a1);
        EXPECT_TRUE(disjoint || nested) << to_string(a.phase) << " and " << to_string(b.phase) << " overlap";
      }
    EXPECT_GT(self_total, 0);
  }
}

const Case kCases[] = {
    {"gas",
     3000,
     IntegratorKind::symplectic_euler,
     CollisionMode::force,
     {Phase::force_repulsion, Phase::neighbour_check, Phase::grid_build, Phase::force_damping, Phase::force_plane,
      Phase::integration, Phase::check, Phase::reorder}},
    {"jelly",
     2500,
     IntegratorKind::implicit_euler,
     CollisionMode::force,
     {Phase::force_spring, Phase::force_area, Phase::force_gravity, Phase::jacobian_spring, Phase::jacobian_area,
      Phase::jacobian_damping, Phase::jacobian_plane, Phase::jacobian_product, Phase::assembly, Phase::preconditioner,
      Phase::cg, Phase::integration}},
    {"bodies",
     1800,
     IntegratorKind::midpoint,
     CollisionMode::impulse,
     {Phase::force_spring, Phase::force_area, Phase::force_repulsion, Phase::neighbour_check, Phase::grid_build,
      Phase::collisions, Phase::integration, Phase::reorder}},
};
INSTANTIATE_TEST_SUITE_P(Presets, ProfileSteps, ::testing::ValuesIn(kCases),
                         [](const auto& p) { return name_of(p.param); });

// Scopes are exclusive: the parent loses its children's time, and the total is the
// outer scope's wall time exactly.
TEST(Profile, NestedScopesAreExclusive) {
  Profiler prof(true);
  {
    const PhaseScope outer(&prof, Phase::integration);
    spin_for(std::chrono::microseconds(300));
    {
      const PhaseScope inner(&prof, Phase::cg);
      spin_for(std::chrono::microseconds(600));
    }
  }
  ASSERT_EQ(prof.trace().size(), 2u);
  const TraceEvent& outer = prof.trace().back();  // closed last
  EXPECT_EQ(outer.phase, Phase::integration);
  const std::int64_t total_ns = std::int64_t(std::llround(prof.total_seconds() * 1e9));
  EXPECT_NEAR(double(total_ns), double(outer.duration_ns), 2.0);
  EXPECT_GE(prof.seconds(Phase::cg), 600e-6);
  EXPECT_GE(prof.seconds(Phase::integration), 300e-6);
  EXPECT_EQ(prof.calls(Phase::cg), 1);
}

// A shared loop's time is divided in proportion to the thread time of its pieces,
// and the shares add up to the loop's time exactly. The pieces' durations are
// measured here too (a preemption lengthens a piece for both), so the proportion
// is checked tightly whatever the machine is doing.
TEST(Profile, SharedPhasesApportionTheLoop) {
  Profiler prof(true);
  Clock::duration gravity{}, spring{};
  auto piece = [](Clock::duration& total, std::chrono::microseconds d) {
    const auto t0 = Clock::now();
    spin_for(d);
    total += Clock::now() - t0;
  };
  {
    SharedPhases shared(&prof, Phase::integration);
    for (int chunk = 0; chunk < 4; ++chunk) {
      shared.time(Phase::force_gravity, [&] { piece(gravity, std::chrono::microseconds(250)); });
      shared.time(Phase::force_spring, [&] { piece(spring, std::chrono::microseconds(750)); });
    }
  }
  const double g = prof.seconds(Phase::force_gravity), s = prof.seconds(Phase::force_spring);
  EXPECT_EQ(prof.seconds(Phase::integration), 0.0);  // nothing fell back
  const double expected =
      std::chrono::duration<double>(gravity).count() / std::chrono::duration<double>(gravity + spring).count();
  EXPECT_NEAR(g / (g + s), expected, 0.01);
  double slices = 0;
  for (const TraceEvent& e : prof.trace()) {
    EXPECT_EQ(e.kind, TraceEvent::Kind::apportioned);
    slices += double(e.duration_ns) * 1e-9;
  }
  EXPECT_NEAR(slices, g + s, 2e-9);
  EXPECT_GE(g + s, 4e-3);
}

// An exception through open scopes (TooManyPairs in the middle of a step) closes
// them: the step is still timed, nothing is counted twice, and the next step's
// scopes start at the top level again.
TEST(Profile, ExceptionsCloseTheScopes) {
  Profiler prof(true);
  try {
    const PhaseScope outer(&prof, Phase::integration);
    const PhaseScope inner(&prof, Phase::grid_build);
    spin_for(std::chrono::microseconds(100));
    throw std::runtime_error("mid-step");
  } catch (const std::runtime_error&) {
  }
  { const PhaseScope after(&prof, Phase::check); }
  ASSERT_EQ(prof.trace().size(), 3u);
  const TraceEvent& outer = prof.trace()[1];
  EXPECT_EQ(outer.phase, Phase::integration);
  const TraceEvent& after = prof.trace()[2];
  EXPECT_EQ(after.phase, Phase::check);
  EXPECT_GE(after.begin_ns, outer.begin_ns + outer.duration_ns);  // not nested in the closed scope
  EXPECT_NEAR(prof.seconds(Phase::integration) + prof.seconds(Phase::grid_build), double(outer.duration_ns) * 1e-9,
              2e-9);

  // Through a Simulation: a scene packed too densely stops the step with TooManyPairs.
  Scene dense;
  dense.toggles.repulsion = true;
  dense.params.repulsion_radius = 0.5;
  for (int i = 0; i < 6000; ++i) dense.particles.add(Vec2(0.1, 0.1), Vec2::Zero(), 1.0, 0.01, false);
  Simulation sim(dense, SimulationOptions{});
  sim.set_profiler(&prof);
  prof.reset();
  EXPECT_FALSE(sim.step());
  ASSERT_TRUE(sim.blow_up());
  EXPECT_NE(sim.blow_up()->reason.find("repulsion"), std::string::npos);
  EXPECT_EQ(prof.steps(), 1);
  EXPECT_LE(prof.total_seconds(), prof.step_seconds() * (1 + 1e-9));
  EXPECT_GT(prof.calls(Phase::grid_build), 0);
}

// Off, scopes and shared loops record nothing (and still run their work).
TEST(Profile, NullProfilerRecordsNothing) {
  int ran = 0;
  {
    const PhaseScope scope(nullptr, Phase::cg);
    SharedPhases shared(nullptr, Phase::integration);
    shared.time(Phase::force_gravity, [&] { ++ran; });
  }
  EXPECT_EQ(ran, 1);
  Scene scene = *make_preset("octagon");
  Simulation sim(scene, SimulationOptions{});
  EXPECT_EQ(sim.profiler(), nullptr);
  EXPECT_TRUE(sim.step());
}

TEST(Profile, EveryPhaseHasAName) {
  for (int k = 0; k < kPhaseCount; ++k) EXPECT_NE(to_string(Phase(k)), "?") << k;
  for (ForceKind kind : kAllForceKinds) {
    EXPECT_EQ(to_string(force_phase(kind)), "force/" + std::string(to_string(kind)));
    EXPECT_EQ(to_string(jacobian_phase(kind)), "jacobian/" + std::string(to_string(kind)));
  }
}

TEST(Profile, TraceIsCappedAndSaysSo) {
  Profiler prof(true, 3);
  for (int k = 0; k < 5; ++k) const PhaseScope s(&prof, Phase::check);
  EXPECT_EQ(prof.trace().size(), 3u);
  EXPECT_TRUE(prof.trace_truncated());
  EXPECT_EQ(prof.calls(Phase::check), 5);  // the totals go on
}

}  // namespace
