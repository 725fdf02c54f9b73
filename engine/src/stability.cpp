#include "psys/stability.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "psys/scene_io.hpp"

namespace psys {

StabilityRun run_for_stability(const Scene& scene, IntegratorKind kind, double h, const StabilityCriterion& c,
                               SimulationOptions options, bool record_energy, const StabilityStepObserver& on_step) {
  if (!(h > 0.0 && std::isfinite(h)) || !(c.duration > 0.0))
    throw std::invalid_argument("run_for_stability: needs h > 0 and duration > 0");
  Scene s = scene;
  s.params.time_step = h;
  options.integrator = kind;
  options.keep_last_good = false;  // the run is judged, not resumed
  Simulation sim(std::move(s), options);
  StabilityRun r;
  r.h = h;
  r.E0 = r.E_max = r.E_end = sim.energy().total();
  const std::int64_t steps = std::max<std::int64_t>(1, std::llround(c.duration / h));
  const double bound = r.E0 + c.max_growth * std::abs(r.E0);
  if (on_step) on_step(h, 0, steps, 0.0);
  for (std::int64_t k = 0; k < steps; ++k) {
    const bool stepped = sim.step();
    if (on_step) on_step(h, sim.steps_taken(), steps, sim.time());
    if (!stepped) {
      const BlowUp& b = *sim.blow_up();
      r.why = describe(b);
      return r;
    }
    ++r.steps;
    double E = 0.0;
    try {
      E = sim.energy().total();
    } catch (const TooManyPairs& e) {
      r.why = e.what();
      return r;
    }
    r.E_end = E;
    r.E_max = std::max(r.E_max, E);
    if (record_energy) r.energy.emplace_back(sim.time(), E);
    // Past the bound it cannot come back as stable: stop early (runs far above the
    // limit would otherwise spend the whole duration growing).
    if ((!std::isfinite(E) || E > bound) && r.why.empty()) {
      std::ostringstream why;
      why << "energy rose to " << E << " J at t = " << sim.time() << " s (E0 = " << r.E0 << " J, bound " << bound
          << " J)";
      r.why = why.str();
      if (!record_energy) return r;
    }
  }
  r.finished = true;
  if (!r.why.empty()) return r;
  const double end_bound = r.E0 + c.end_growth * std::abs(r.E0);
  if (r.E_end > end_bound) {
    std::ostringstream why;
    why << "energy ended at " << r.E_end << " J (E0 = " << r.E0 << " J, bound " << end_bound << " J)";
    r.why = why.str();
    return r;
  }
  r.stable = true;
  return r;
}

StabilityLimit find_stability_limit(const Scene& scene, IntegratorKind kind, double lo, double hi,
                                    const StabilityCriterion& c, double ratio, SimulationOptions options,
                                    const std::function<void(const StabilityRun&)>& progress,
                                    const StabilityStepObserver& on_step) {
  if (!(lo > 0.0 && hi > lo && std::isfinite(hi)))
    throw std::invalid_argument("find_stability_limit: needs 0 < lo < hi, got " + number_text(lo) + ", " +
                                number_text(hi));
  if (!(ratio > kMinBisectionRatio)) throw std::invalid_argument("find_stability_limit: ratio must be > 1");
  StabilityLimit L;
  auto run = [&](double h) {
    StabilityRun r = run_for_stability(scene, kind, h, c, options, false, on_step);
    ++L.runs;
    if (progress) progress(r);
    return r;
  };
  StabilityRun top = run(hi);
  if (top.stable) {
    L.bracket = StabilityLimit::Bracket::stable_at_top;
    L.stable_h = hi;
    L.at_stable = std::move(top);
    return L;
  }
  StabilityRun bottom = run(lo);
  if (!bottom.stable) {
    L.bracket = StabilityLimit::Bracket::unstable_at_bottom;
    L.unstable_h = lo;
    L.at_unstable = std::move(bottom);
    return L;
  }
  L.at_stable = std::move(bottom);
  L.at_unstable = std::move(top);
  while (L.at_unstable.h / L.at_stable.h > ratio) {
    StabilityRun mid = run(std::sqrt(L.at_stable.h * L.at_unstable.h));
    (mid.stable ? L.at_stable : L.at_unstable) = std::move(mid);
  }
  L.stable_h = L.at_stable.h;
  L.unstable_h = L.at_unstable.h;
  return L;
}

int max_stability_runs(double lo, double hi, double ratio) {
  if (!(lo > 0.0 && hi > lo && std::isfinite(hi) && ratio > 1.0 + 1e-9)) return 2;
  // Each midpoint halves log(unstable / stable), from log(hi / lo) to at most log(ratio).
  const double halvings = std::log2(std::log(hi / lo) / std::log(ratio));
  return 2 + (halvings > 0 ? int(std::ceil(halvings - 1e-9)) : 0);
}

}  // namespace psys
