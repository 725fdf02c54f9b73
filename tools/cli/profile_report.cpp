#include "cli/profile_report.hpp"

#include <chrono>

#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

#include "cli/outputs.hpp"
#include "psys/atomic_file.hpp"

namespace psys::cli {

nlohmann::ordered_json profile_json(const Profiler& p, const ProfiledRun& run) {
  nlohmann::ordered_json j;
  j["wall_seconds"] = run.wall_seconds;
  j["steps"] = run.steps;
  j["step_seconds"] = p.step_seconds();
  j["unattributed_seconds"] = run.wall_seconds - p.total_seconds();
  nlohmann::ordered_json phases = nlohmann::ordered_json::object();
  for (int k = 0; k < kPhaseCount; ++k) {
    const Phase ph = Phase(k);
    if (p.calls(ph) == 0) continue;
    phases[std::string(to_string(ph))] = {{"seconds", p.seconds(ph)},
                                          {"per_step_seconds", run.steps > 0 ? p.seconds(ph) / double(run.steps) : 0.0},
                                          {"share", run.wall_seconds > 0 ? p.seconds(ph) / run.wall_seconds : 0.0},
                                          {"calls", p.calls(ph)}};
  }
  j["phases"] = phases;
  return j;
}

void print_profile_table(std::ostream& out, const Profiler& p, const ProfiledRun& run) {
  std::vector<Phase> order;
  for (int k = 0; k < kPhaseCount; ++k)
    if (p.calls(Phase(k)) > 0) order.push_back(Phase(k));
  std::stable_sort(order.begin(), order.end(), [&](Phase a, Phase b) { return p.seconds(a) > p.seconds(b); });
  const double steps = double(std::max<std::int64_t>(run.steps, 1));
  char line[160];
  auto row = [&](const std::string& name, double seconds, double share, const std::string& calls) {
    std::snprintf(line, sizeof line, "%-20s %12.6f %14.3f %7.1f%% %10s\n", name.c_str(), seconds, seconds / steps * 1e6,
                  100.0 * share, calls.c_str());
    out << line;
  };
  std::snprintf(line, sizeof line, "%-20s %12s %14s %8s %10s\n", "phase", "total [s]", "per step [us]", "share",
                "calls");
  out << line;
  const double wall = run.wall_seconds > 0 ? run.wall_seconds : 1.0;
  for (Phase ph : order)
    row(std::string(to_string(ph)), p.seconds(ph), p.seconds(ph) / wall, std::to_string(p.calls(ph)));
  row("(unattributed)", run.wall_seconds - p.total_seconds(), (run.wall_seconds - p.total_seconds()) / wall, "");
  row("wall", run.wall_seconds, run.wall_seconds > 0 ? 1.0 : 0.0, std::to_string(run.steps) + " steps");
}

namespace {
// The trace category of a phase: the part of its name before '/', or the name.
std::string category(Phase ph) {
  const std::string_view n = to_string(ph);
  return std::string(n.substr(0, n.find('/')));
}
}  // namespace

void write_chrome_trace(const std::filesystem::path& path, const Profiler& p, const nlohmann::ordered_json& metadata) {
  nlohmann::ordered_json other = metadata;
  other["trace_truncated"] = p.trace_truncated();
  if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path());
  // Written by hand rather than through a json tree, and into the file as it is
  // formatted rather than held whole: traces have up to millions of events.
  AtomicFile f(path);
  f.put("{\"displayTimeUnit\":\"ms\",\"otherData\":" + other.dump() + ",\"traceEvents\":[\n");
  f.put(
      "{\"name\":\"process_name\",\"ph\":\"M\",\"pid\":1,\"tid\":1,\"args\":{\"name\":\"psys\"}},\n"
      "{\"name\":\"thread_name\",\"ph\":\"M\",\"pid\":1,\"tid\":1,\"args\":{\"name\":\"simulation (calling "
      "thread)\"}}");
  char buf[256];
  for (const TraceEvent& e : p.trace()) {
    const bool step = e.kind == TraceEvent::Kind::step;
    const std::string name = step ? std::string("step") : std::string(to_string(e.phase));
    const std::string cat = step ? std::string("step") : category(e.phase);
    // A shared loop's slices are its time divided in proportion, not real intervals.
    const char* apportioned = e.kind == TraceEvent::Kind::apportioned ? ",\"apportioned\":true" : "";
    const int n = std::snprintf(buf, sizeof buf,
                                ",\n{\"name\":\"%s\",\"cat\":\"%s\",\"ph\":\"X\",\"ts\":%.3f,\"dur\":%.3f,\"pid\":1,"
                                "\"tid\":1,\"args\":{\"step\":%lld%s}}",
                                name.c_str(), cat.c_str(), double(e.begin_ns) * 1e-3, double(e.duration_ns) * 1e-3,
                                static_cast<long long>(e.step), apportioned);
    f.put(buf, std::size_t(std::clamp(n, 0, int(sizeof buf) - 1)));
  }
  f.put("\n]}\n");
  f.commit();
}

TimedRun time_steps(Scene scene, const SimulationOptions& opts, std::int64_t warmup, std::int64_t steps,
                    const std::function<void(const Simulation&)>& after_step) {
  Simulation sim(std::move(scene), opts);
  TimedRun r;
  r.particles = sim.scene().particles.size();
  r.threads = sim.threads();
  for (std::int64_t k = 0; k < warmup; ++k) {
    if (!sim.step()) break;
    after_step(sim);
  }
  Profiler prof;
  sim.set_profiler(&prof);
  const auto start = std::chrono::steady_clock::now();
  const std::int64_t first = sim.steps_taken();
  const SolverSummary before = sim.solver_summary();
  if (!sim.blow_up())
    for (std::int64_t k = 0; k < steps; ++k) {
      if (!sim.step()) break;
      after_step(sim);
    }
  r.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  sim.set_profiler(nullptr);
  r.steps = sim.steps_taken() - first;
  if (r.steps > 0) r.cg_per_step = double(sim.solver_summary().cg_iterations - before.cg_iterations) / double(r.steps);
  for (int k = 0; k < kPhaseCount; ++k) r.seconds[k] = prof.seconds(Phase(k));
  if (const auto& b = sim.blow_up()) r.status = describe(*b);
  return r;
}

}  // namespace psys::cli
