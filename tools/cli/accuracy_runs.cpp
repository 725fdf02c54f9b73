#include "cli/accuracy_runs.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <unordered_map>

#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "psys/scene_io.hpp"

namespace psys::cli {

std::vector<Vec2> positions_by_id(const Particles& p) {
  std::vector<Index> order(p.x.size());
  for (Index i = 0; i < p.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](Index a, Index b) { return p.id[a] < p.id[b]; });
  std::vector<Vec2> x;
  x.reserve(order.size());
  for (Index i : order) x.push_back(p.x[i]);
  return x;
}

AccuracySettings accuracy_settings(const std::string& integrators, double dt_min, double dt_max, std::int64_t points,
                                   double duration, std::int64_t repeats) {
  AccuracySettings settings;
  for (const std::string& name : split_list("--integrators", integrators)) {
    const IntegratorKind k = parse_integrator_option("--integrators", name);
    if (std::find(settings.integrators.begin(), settings.integrators.end(), k) != settings.integrators.end())
      bad_option("--integrators", name + " is given twice");
    settings.integrators.push_back(k);
  }
  const std::string range = number_text(dt_min) + ":" + number_text(dt_max);
  if (!(std::isfinite(dt_min) && std::isfinite(dt_max) && dt_min > 0 && dt_max > dt_min))
    bad_option("--dt-range", "needs 0 < A < B, got " + range);
  if (dt_max > kMaxTimeStep)
    bad_option("--dt-range", "B = " + number_text(dt_max) + " s is above the 10 s a time step may be");
  // The reference starts at A / 8 (a quarter of A, and half that).
  if (dt_min / 8 < kMinTimeStep)
    bad_option("--dt-range", "A = " + number_text(dt_min) +
                                 " s: the reference's steps (A / 8 and below) would be under the 1 ns a time step "
                                 "may be");
  settings.dt_min = dt_min;
  settings.dt_max = dt_max;
  check_int_option("--points", points, kAccuracyPointsRange);
  settings.points = int(points);
  if (!(std::isfinite(duration) && duration > 0)) bad_option("--duration", "must be a positive number of seconds");
  if (duration / dt_min > 1e8) bad_option("--dt-range", "the smallest step needs more than 10^8 steps per run");
  settings.duration = duration;
  check_int_option("--repeats", repeats, kAccuracyRepeatsRange);
  settings.repeats = int(repeats);
  return settings;
}

void check_accuracy_size(const Scene& scene, const AccuracySettings& settings, const std::string& source) {
  const std::int64_t most = std::max<std::int64_t>(1, std::llround(settings.duration / settings.dt_min));
  for (IntegratorKind k : settings.integrators) check_run_size(scene, k, most, 0.0, source);
  check_run_size(scene, AccuracyStudy::reference_integrator(), settings.max_reference_steps, 0.0, source);
  const double runs = double(settings.integrators.empty() ? std::size(kAllIntegrators) : settings.integrators.size()) *
                          double(settings.points) +
                      3.0;
  const double held = runs * double(scene.particles.size()) * double(sizeof(Vec2));
  const double limit = double(memory_limit_bytes(0.0)) - double(estimated_run_bytes(scene, IntegratorKind::rk4));
  if (held > limit)
    bad_option("--points", "the positions of " + std::to_string(std::llround(runs)) + " runs of " +
                               std::to_string(scene.particles.size()) + " particles need about " +
                               measured(held / double(1 << 30), 3) + " GiB, more than the memory available");
}

AccuracyResult run_for_accuracy(const Scene& scene, SimulationOptions options, const AccuracyRun& run,
                                StepHooks& hooks) {
  Scene s = scene;
  s.params.time_step = run.h;
  options.integrator = run.integrator;
  Simulation sim(std::move(s), options);
  EnergyTrack energy;
  energy.e0 = energy.last = sim.energy();
  // psys.run's loop with energy_every = 0: the energy at the first and last step.
  const LoopSettings loop{run.steps, 0, true, nullptr};
  AccuracyResult r;
  r.wall_seconds = run_steps(sim, loop, energy, hooks);
  close_energy(sim, loop, energy, hooks);
  r.blew_up = run_blow_up(sim, energy).has_value();
  if (!r.blew_up) {
    r.x = positions_by_id(sim.scene().particles);
    r.energy = energy.last.total();
  }
  r.force_evaluations = sim.force_evaluations();
  r.jacobian_evaluations = sim.jacobian_evaluations();
  r.cg_iterations = sim.solver_summary().cg_iterations;
  return r;
}

AccuracyReference read_accuracy_reference(const std::string& option, const std::string& path, const Scene& scene,
                                          double time) {
  auto fail = [&](const std::string& what) { throw SceneError(option, "", path + ": " + what); };
  std::string text;
  try {
    text = read_input_file(path, "reference file", 0.0, kSceneReadFactor);
  } catch (const SceneError& e) {
    throw SceneError(option, "", e.what());
  }
  // final.csv: a header `id,x,y,vx,vy`, then a row per particle.
  std::size_t pos = text.find('\n');
  const std::string header = text.substr(0, pos == std::string::npos ? text.size() : pos);
  if (header != "id,x,y,vx,vy" && header != "id,x,y,vx,vy\r")
    fail("expected a final.csv of psys run (header id,x,y,vx,vy), found \"" + printable_text(header.substr(0, 60)) +
         "\"");
  const Particles& p = scene.particles;
  std::unordered_map<Index, Index> index_of;  // particle id -> index in the scene
  for (Index i = 0; i < p.size(); ++i) index_of[p.id[i]] = i;
  std::vector<Vec2> x(p.x.size()), v(p.x.size());
  std::vector<char> seen(p.x.size(), 0);
  std::size_t rows = 0, line = 1;
  while (pos != std::string::npos && pos + 1 < text.size()) {
    const std::size_t begin = pos + 1;
    pos = text.find('\n', begin);
    std::string row = text.substr(begin, pos == std::string::npos ? std::string::npos : pos - begin);
    ++line;
    if (!row.empty() && row.back() == '\r') row.pop_back();
    if (row.empty()) continue;
    double f[5];
    const char* c = row.c_str();
    for (int k = 0; k < 5; ++k) {
      char* end = nullptr;
      f[k] = std::strtod(c, &end);
      if (end == c || !std::isfinite(f[k]) || (k < 4 ? *end != ',' : *end != '\0'))
        fail("line " + std::to_string(line) + ": expected five numbers id,x,y,vx,vy, found \"" +
             printable_text(row.substr(0, 80)) + "\"");
      c = end + 1;
    }
    ++rows;
    const auto id = Index(f[0]);
    const auto it = index_of.find(id);
    if (double(id) != f[0] || it == index_of.end())
      fail("line " + std::to_string(line) + ": particle id " + printable_text(row.substr(0, row.find(','))) +
           " is not one of the scene's (" + scene.name + ")");
    if (seen[it->second]) fail("line " + std::to_string(line) + ": particle id " + std::to_string(id) + " twice");
    seen[it->second] = 1;
    x[it->second] = Vec2(f[1], f[2]);
    v[it->second] = Vec2(f[3], f[4]);
  }
  if (rows != p.x.size())
    fail("holds " + std::to_string(rows) + " particles, the scene (" + scene.name + ") " + std::to_string(p.x.size()));
  AccuracyReference ref;
  ref.source = path;
  ref.from_file = true;
  try {
    ref.energy = ForceSystem(scene).energy(ForceState{time, x, v}).total();
  } catch (const TooManyPairs& e) {
    fail(std::string("its state is too dense for the repulsion's pair sweep: ") + e.what());
  }
  Particles at = p;
  at.x = x;
  ref.x = positions_by_id(at);
  return ref;
}

}  // namespace psys::cli
