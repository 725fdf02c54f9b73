// The work-precision study's logic (psys/accuracy.hpp) on results made up to a
// known law: the runs it asks for, the reference's refinement and its bound, the
// errors, the fitted orders, blow-ups and the cheapest run. The study on real
// runs is tested through psys accuracy (test_cli.cpp) and psys.accuracy.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <map>
#include <stdexcept>

#include "psys/accuracy.hpp"
#include "psys/simulation.hpp"

namespace psys {
namespace {

// Two particles; the "exact" state at T is x0. A run of `kind` at step h lands at
// x0 + error(kind, h) * (1, 0) on particle 0 and half that on particle 1.
const std::vector<Vec2> kInitial = {Vec2(0.0, 0.0), Vec2(2.0, 1.0)};  // size 2 m

using ErrorLaw = std::function<double(const AccuracyRun&)>;

AccuracyResult result_of(const AccuracyRun& r, const ErrorLaw& law) {
  AccuracyResult out;
  const double e = law(r);
  out.x = {kInitial[0] + Vec2(e, 0.0), kInitial[1] + Vec2(0.5 * e, 0.0)};
  out.energy = 1.0 + e;
  out.wall_seconds = 1e-6 * double(r.steps) * integrator_info(r.integrator).force_evaluations;
  out.force_evaluations = r.steps * integrator_info(r.integrator).force_evaluations;
  return out;
}

// Runs the study to its end with results from `law`; returns the runs asked for.
std::vector<AccuracyRun> run_study(AccuracyStudy& study, const ErrorLaw& law) {
  std::vector<AccuracyRun> all;
  for (int round = 0; !study.done(); ++round) {
    EXPECT_LT(round, 100) << "the study never ends";
    if (round >= 100) break;
    const std::vector<AccuracyRun> runs = study.next_runs();
    std::vector<AccuracyResult> results;
    for (const AccuracyRun& r : runs) {
      all.push_back(r);
      results.push_back(result_of(r, law));
    }
    study.add_results(std::move(results));
  }
  return all;
}

// C h^p of the table's order p (C = 0.3 10^(p - 1), so that every error is
// above round-off and below 10% of the size over 1e-3 .. 1e-2), the reference's too.
double power_law(const AccuracyRun& r) {
  const int p = order_of_accuracy(r.integrator);
  return 0.3 * std::pow(10.0, p - 1) * std::pow(r.h, p);
}

AccuracySettings settings_of(std::vector<IntegratorKind> kinds, double lo, double hi, int points) {
  AccuracySettings s;
  s.integrators = std::move(kinds);
  s.dt_min = lo;
  s.dt_max = hi;
  s.points = points;
  s.duration = 1.0;
  return s;
}

TEST(Accuracy, StepsAreLogSpacedAndLandOnTheDuration) {
  AccuracySettings s = settings_of({IntegratorKind::verlet}, 1e-3, 1e-1, 3);
  s.duration = 0.95;
  AccuracyStudy study(s, kInitial);
  const std::vector<AccuracyRun> runs = study.next_runs();
  ASSERT_EQ(runs.size(), 3u);
  const double requested[] = {1e-3, 1e-2, 1e-1};
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(runs[i].steps, std::llround(0.95 / requested[i]));
    EXPECT_DOUBLE_EQ(runs[i].h * double(runs[i].steps), 0.95);
    EXPECT_FALSE(runs[i].reference);
  }
  // Steps that round to the same count are run once; repeats come in a row.
  s = settings_of({IntegratorKind::verlet}, 0.4, 0.6, 5);  // 2.5, 2.2, 2, 1.8, 1.7 steps -> 3, 2, 2, 2, 2
  s.repeats = 2;
  const std::vector<AccuracyRun> few = AccuracyStudy(s, kInitial).next_runs();
  ASSERT_EQ(few.size(), 4u);
  EXPECT_EQ(few[0].steps, 3);
  EXPECT_EQ(few[1].steps, 3);
  EXPECT_EQ(few[2].steps, 2);
  EXPECT_EQ(few[3].steps, 2);
}

TEST(Accuracy, FitsEachIntegratorsOrderAndMeasuresErrorsAgainstTheReference) {
  const std::vector<IntegratorKind> kinds = {IntegratorKind::explicit_euler, IntegratorKind::midpoint,
                                             IntegratorKind::rk4};
  AccuracyStudy study(settings_of(kinds, 1e-3, 1e-2, 4), kInitial);
  const std::vector<AccuracyRun> runs = run_study(study, power_law);
  ASSERT_EQ(study.rows().size(), 12u);
  for (const AccuracyRow& r : study.rows()) {
    SCOPED_TRACE(std::string(to_string(r.integrator)) + " at " + std::to_string(r.dt));
    const double e = power_law(AccuracyRun{r.integrator, r.dt, r.steps});
    const double e_ref = study.reference().x[0].x();  // the reference's own error
    EXPECT_NEAR(r.max_error, std::abs(e - e_ref), 1e-15);
    EXPECT_NEAR(r.rms_error, std::sqrt((1.0 + 0.25) / 2) * std::abs(e - e_ref), 1e-15);
    EXPECT_NEAR(r.energy_error, std::abs(e - study.reference().energy + 1.0), 1e-12);
    EXPECT_TRUE(r.stable);
    EXPECT_NEAR(r.observed_order, order_of_accuracy(r.integrator), 0.01);
    EXPECT_EQ(r.force_evaluations, r.steps * integrator_info(r.integrator).force_evaluations);
  }
  // The reference: rk4, from a quarter of the smallest step, halved until its
  // estimate is under 1% of the smallest error (rk4's at 1e-3: 3e-10).
  const AccuracyReference& ref = study.reference();
  EXPECT_EQ(AccuracyStudy::reference_integrator(), IntegratorKind::rk4);
  EXPECT_EQ(ref.source, "rk4");
  EXPECT_FALSE(ref.capped);
  double smallest = INFINITY;
  for (const AccuracyRow& r : study.rows()) smallest = std::min(smallest, r.max_error);
  EXPECT_LT(ref.error_estimate, 0.01 * smallest * 1.0001);
  EXPECT_NEAR(ref.error_estimate, 300 * std::pow(2 * ref.dt, 4) - 300 * std::pow(ref.dt, 4), 1e-20);
  // The first reference runs are at 1e-3 / 4 and / 8, then halvings.
  std::vector<AccuracyRun> reference_runs;
  for (const AccuracyRun& r : runs)
    if (r.reference) reference_runs.push_back(r);
  ASSERT_GE(reference_runs.size(), 2u);
  EXPECT_EQ(reference_runs[0].steps, 4000);
  EXPECT_EQ(reference_runs[1].steps, 8000);
  for (std::size_t i = 1; i < reference_runs.size(); ++i)
    EXPECT_EQ(reference_runs[i].steps, 2 * reference_runs[i - 1].steps);
  EXPECT_EQ(ref.steps, reference_runs.back().steps);
  EXPECT_EQ(ref.runs, int(reference_runs.size()));
  // A halving fewer would not have met the target: the refinement stops at the first that does.
  const double coarser = 300 * std::pow(4 * ref.dt, 4) - 300 * std::pow(2 * ref.dt, 4);
  if (reference_runs.size() > 2) {
    EXPECT_GE(coarser, ref.target);
  }
}

TEST(Accuracy, RoundOffAndLargeErrorsAreLeftOutOfTheFit) {
  // Order 2 between, round-off (1e-13 at 2 m) at the smallest step, an error past
  // 10% of the size at the largest.
  const ErrorLaw law = [](const AccuracyRun& r) {
    if (r.reference) return 0.0;
    if (r.h < 2e-3) return 1e-13;
    if (r.h > 0.5) return 1.0;
    return r.h * r.h;
  };
  AccuracyStudy study(settings_of({IntegratorKind::verlet}, 1e-3, 1.0, 7), kInitial);
  run_study(study, law);
  int fitted = 0;
  for (const AccuracyRow& r : study.rows()) {
    EXPECT_EQ(r.in_fit, r.dt > 2e-3 && r.dt < 0.5) << r.dt;
    fitted += r.in_fit;
    EXPECT_NEAR(r.observed_order, 2.0, 1e-9);
  }
  EXPECT_EQ(fitted, 5);
}

TEST(Accuracy, ABlowUpIsUnstableWithoutErrorsAndNeverTheCheapest) {
  AccuracyStudy study(settings_of({IntegratorKind::explicit_euler, IntegratorKind::rk4}, 1e-3, 1e-1, 3), kInitial);
  while (!study.done()) {
    std::vector<AccuracyResult> results;
    for (const AccuracyRun& r : study.next_runs()) {
      AccuracyResult res = result_of(r, power_law);
      if (r.integrator == IntegratorKind::explicit_euler && r.h > 0.05) {
        res = AccuracyResult{};
        res.blew_up = true;
        res.wall_seconds = 1e-9;  // cheaper than anything
      }
      results.push_back(std::move(res));
    }
    study.add_results(std::move(results));
  }
  const AccuracyRow& blown = study.rows()[2];
  ASSERT_EQ(blown.integrator, IntegratorKind::explicit_euler);
  EXPECT_FALSE(blown.stable);
  EXPECT_FALSE(blown.in_fit);
  EXPECT_TRUE(std::isnan(blown.max_error) && std::isnan(blown.rms_error) && std::isnan(blown.energy_error));
  EXPECT_NEAR(blown.observed_order, 1.0, 1e-6);  // from the two stable steps
  const std::vector<double> levels = {1e300, 1e-300};
  const std::vector<AccuracyCheapest> c = study.cheapest(levels);
  ASSERT_TRUE(c[0].row.has_value());
  EXPECT_TRUE(study.rows()[*c[0].row].stable);
  // The cheapest of all stable runs: the least wall time per simulated second.
  for (const AccuracyRow& r : study.rows())
    if (r.stable) {
      EXPECT_LE(study.rows()[*c[0].row].wall_per_simulated_second, r.wall_per_simulated_second);
    }
  EXPECT_FALSE(c[1].row.has_value());
  // The CSV: an empty cell for each missing error, stable 0.
  const std::string csv = accuracy_csv(study);
  EXPECT_NE(csv.find("\neuler,1,0.10000000000000001,0.10000000000000001,10,0,,,,0,"), std::string::npos) << csv;
}

TEST(Accuracy, ARefinementThatNeverConvergesStopsAtItsBoundAndSaysSo) {
  // The reference's runs differ by 1e-3 whatever their step: never under 1% of the smallest error.
  const ErrorLaw law = [](const AccuracyRun& r) {
    if (r.reference) return std::lround(std::log2(double(r.steps) / 4000)) % 2 ? 1e-3 : 0.0;
    return 0.01 * r.h;
  };
  AccuracySettings s = settings_of({IntegratorKind::verlet}, 1e-3, 1e-2, 2);
  s.max_halvings = 3;
  AccuracyStudy study(s, kInitial);
  const std::vector<AccuracyRun> runs = run_study(study, law);
  EXPECT_TRUE(study.reference().capped);
  EXPECT_EQ(study.reference().steps, 4000 * 8);  // 4000, 8000, 16000, 32000
  EXPECT_EQ(study.reference().runs, 4);
  EXPECT_NE(accuracy_csv(study).find(",1\n"), std::string::npos);  // reference_capped
  s.max_halvings = 30;
  s.max_reference_steps = 20000;
  AccuracyStudy by_steps(s, kInitial);
  run_study(by_steps, law);
  EXPECT_TRUE(by_steps.reference().capped);
  EXPECT_EQ(by_steps.reference().steps, 16000);  // a run of 32000 would be past the bound
  // Nor below the least step a run may take.
  s = settings_of({IntegratorKind::verlet}, 1e-7, 1e-6, 2);
  s.duration = 1e-5;
  AccuracyStudy by_step(s, kInitial);
  run_study(by_step, [](const AccuracyRun& r) {
    return r.reference ? double(std::lround(std::log2(double(r.steps) / 400)) % 2) * 1e-3 : 0.01 * r.h;
  });
  EXPECT_TRUE(by_step.reference().capped);
  EXPECT_GE(by_step.reference().dt, kMinTimeStep);
  EXPECT_LT(by_step.reference().dt / 2, kMinTimeStep);
}

TEST(Accuracy, AReferenceThatBlowsUpAtLargeStepsIsRefinedPastThem) {
  // The reference blows up at 1e-3 / 4 and / 8, not below: the pairs start at / 16.
  AccuracyStudy study(settings_of({IntegratorKind::verlet}, 1e-3, 1e-2, 3), kInitial);
  std::vector<AccuracyRun> asked;
  while (!study.done()) {
    std::vector<AccuracyResult> results;
    for (const AccuracyRun& r : study.next_runs()) {
      asked.push_back(r);
      AccuracyResult res = result_of(r, power_law);
      if (r.reference && r.steps <= 8000) {
        res = AccuracyResult{};
        res.blew_up = true;
      }
      results.push_back(std::move(res));
    }
    study.add_results(std::move(results));
  }
  const AccuracyReference& ref = study.reference();
  EXPECT_FALSE(ref.capped);
  EXPECT_EQ(ref.steps, 32000);  // the first pair that did not blow up: 16000 and 32000
  EXPECT_NEAR(ref.error_estimate, 300 * std::pow(2 * ref.dt, 4) - 300 * std::pow(ref.dt, 4), 1e-20);
  EXPECT_EQ(ref.runs, 4);
  for (const AccuracyRow& r : study.rows()) EXPECT_NEAR(r.observed_order, 2.0, 0.01);
}

TEST(Accuracy, AGivenReferenceNeedsNoRunsOfItsOwn) {
  AccuracyReference ref;
  ref.source = "final.csv";
  ref.x = {Vec2(0.0, 0.0), Vec2(2.0, 1.0)};
  ref.energy = 1.0;
  AccuracyStudy study(settings_of({IntegratorKind::verlet}, 1e-3, 1e-2, 3), kInitial, ref);
  const std::vector<AccuracyRun> runs = run_study(study, power_law);
  for (const AccuracyRun& r : runs) EXPECT_FALSE(r.reference);
  EXPECT_EQ(runs.size(), 3u);
  for (const AccuracyRow& r : study.rows()) {
    EXPECT_DOUBLE_EQ(r.max_error, power_law(AccuracyRun{r.integrator, r.dt, r.steps}));
  }
  EXPECT_TRUE(study.reference().from_file);
  ref.x.pop_back();
  EXPECT_THROW(AccuracyStudy(settings_of({IntegratorKind::verlet}, 1e-3, 1e-2, 3), kInitial, ref),
               std::invalid_argument);
}

TEST(Accuracy, BadSettingsAndResultsAreRefused) {
  auto make = [](AccuracySettings s) { return AccuracyStudy(std::move(s), kInitial); };
  EXPECT_THROW(make(settings_of({IntegratorKind::verlet}, 1e-2, 1e-3, 3)), std::invalid_argument);
  EXPECT_THROW(make(settings_of({IntegratorKind::verlet}, 0.0, 1e-3, 3)), std::invalid_argument);
  EXPECT_THROW(make(settings_of({IntegratorKind::verlet}, 1e-3, 1e-2, 1)), std::invalid_argument);
  EXPECT_THROW(make(settings_of({IntegratorKind::verlet, IntegratorKind::verlet}, 1e-3, 1e-2, 3)),
               std::invalid_argument);
  AccuracySettings s = settings_of({IntegratorKind::verlet}, 1e-3, 1e-2, 3);
  s.repeats = 0;
  EXPECT_THROW(make(s), std::invalid_argument);
  AccuracyStudy study = make(settings_of({IntegratorKind::verlet}, 1e-3, 1e-2, 3));
  EXPECT_THROW(study.add_results({}), std::invalid_argument);  // 0 results for 3 runs
  std::vector<AccuracyResult> wrong(3);
  for (AccuracyResult& r : wrong) r.x = {Vec2(0, 0)};  // one particle of two
  EXPECT_THROW(study.add_results(wrong), std::invalid_argument);
  // Reference runs that blow up at every step down to the bound leave nothing to measure against.
  AccuracySettings few = settings_of({IntegratorKind::verlet}, 1e-3, 1e-2, 3);
  few.max_halvings = 4;
  AccuracyStudy blown(few, kInitial);
  std::vector<AccuracyResult> tested;
  for (const AccuracyRun& r : blown.next_runs()) tested.push_back(result_of(r, power_law));
  blown.add_results(tested);
  EXPECT_THROW(
      {
        for (int round = 0; round < 10 && !blown.done(); ++round) {
          std::vector<AccuracyResult> bad(blown.next_runs().size());
          for (AccuracyResult& r : bad) r.blew_up = true;
          blown.add_results(bad);
        }
      },
      std::runtime_error);
}

}  // namespace
}  // namespace psys
