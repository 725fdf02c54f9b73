// `psys run` and `psys scene` as a user runs them: outputs, exit codes, error
// messages, and that bad input leaves nothing behind.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

namespace fs = std::filesystem;

namespace {

struct Result {
  int code;
  std::string err;
};

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("psys_cli_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  Result psys(const std::string& args) const {
    const fs::path err = dir_ / "stderr.txt";
    const std::string cmd =
        std::string(PSYS_BINARY) + " " + args + " > " + (dir_ / "stdout.txt").string() + " 2> " + err.string();
    const int status = std::system(cmd.c_str());
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, read(err)};
  }
  static std::string read(const fs::path& p) {
    std::ifstream in(p);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
  }
  static std::size_t lines(const fs::path& p) {
    std::ifstream in(p);
    std::size_t n = 0;
    for (std::string l; std::getline(in, l);) ++n;
    return n;
  }
  std::string write(const std::string& name, const std::string& text) const {
    std::ofstream(dir_ / name) << text;
    return (dir_ / name).string();
  }
  std::string out(const std::string& name) const { return (dir_ / name).string(); }

  fs::path dir_;
};

TEST_F(Cli, RunWritesEveryOutput) {
  const auto r = psys("run octagon --integrator verlet --steps 200 --every 50 --out " + out("o"));
  ASSERT_EQ(r.code, 0) << r.err;
  const fs::path o = out("o");
  const auto summary = nlohmann::json::parse(read(o / "summary.json"));
  EXPECT_EQ(summary["scene"], "octagon");
  EXPECT_EQ(summary["integrator"], "verlet");
  EXPECT_EQ(summary["dt"], 0.001);
  EXPECT_EQ(summary["steps"], 200);
  EXPECT_EQ(summary["particles"], 9);
  EXPECT_EQ(summary["blew_up"], false);
  EXPECT_TRUE(summary["wall_seconds"].is_number());
  EXPECT_TRUE(summary["final_energy"]["total"].is_number());
  EXPECT_TRUE(summary["final_energy"]["potential_by_force"]["spring"].is_number());

  EXPECT_EQ(read(o / "energy.csv").substr(0, 33), "step,time,kinetic,potential,total");
  EXPECT_EQ(lines(o / "energy.csv"), 1u + 201u);  // header, step 0..200
  EXPECT_EQ(read(o / "final.csv").substr(0, 13), "id,x,y,vx,vy\n");
  EXPECT_EQ(lines(o / "final.csv"), 1u + 9u);
  EXPECT_EQ(lines(o / "trajectory.csv"), 1u + 9u * 5u);  // steps 0, 50, 100, 150, 200
  EXPECT_FALSE(fs::exists(o / "final.csv.tmp"));
}

TEST_F(Cli, DurationAndEnergyEvery) {
  ASSERT_EQ(psys("run chain --duration 0.5 --dt 0.002 --energy-every 50 --out " + out("o")).code, 0);
  const auto summary = nlohmann::json::parse(read(fs::path(out("o")) / "summary.json"));
  EXPECT_EQ(summary["steps"], 250);
  EXPECT_EQ(summary["dt"], 0.002);
  EXPECT_EQ(lines(fs::path(out("o")) / "energy.csv"), 1u + 6u);  // 0, 50, ..., 250
}

TEST_F(Cli, PresetFileGivesTheSameRunAsThePreset) {
  ASSERT_EQ(psys("scene octagon -o " + out("octagon.json")).code, 0);
  ASSERT_EQ(psys("run octagon --steps 300 --out " + out("a")).code, 0);
  ASSERT_EQ(psys("run " + out("octagon.json") + " --steps 300 --out " + out("b")).code, 0);
  EXPECT_EQ(read(fs::path(out("a")) / "final.csv"), read(fs::path(out("b")) / "final.csv"));
}

TEST_F(Cli, OneAndTwoThreadsGiveIdenticalResults) {
  // --serial-below 0 --grain 8 splits even these small scenes across threads.
  for (const std::string scene : {"octagon --repulsion on", "circle --repulsion on", "chain"}) {
    SCOPED_TRACE(scene);
    const std::string common = "run " + scene + " --integrator midpoint --steps 400 --serial-below 0 --grain 8";
    ASSERT_EQ(psys(common + " --threads 1 --out " + out("t1")).code, 0);
    ASSERT_EQ(psys(common + " --threads 2 --out " + out("t2")).code, 0);
    EXPECT_EQ(nlohmann::json::parse(read(fs::path(out("t2")) / "summary.json"))["threads"], 2);
    EXPECT_EQ(read(fs::path(out("t1")) / "final.csv"), read(fs::path(out("t2")) / "final.csv"));
    EXPECT_EQ(read(fs::path(out("t1")) / "energy.csv"), read(fs::path(out("t2")) / "energy.csv"));
    ASSERT_EQ(psys(common + " --threads 2 --pin-threads --out " + out("t2p")).code, 0);
    EXPECT_EQ(read(fs::path(out("t1")) / "final.csv"), read(fs::path(out("t2p")) / "final.csv"));
  }
}

TEST_F(Cli, SetChangesParameters) {
  ASSERT_EQ(psys("run octagon --steps 100 --set spring_stiffness=10 --set restitution=0.5 --out " + out("a")).code, 0);
  ASSERT_EQ(psys("run octagon --steps 100 --out " + out("b")).code, 0);
  EXPECT_NE(read(fs::path(out("a")) / "final.csv"), read(fs::path(out("b")) / "final.csv"));
}

TEST_F(Cli, BlowUpStopsWithAMessageAndKeepsTheGoodSteps) {
  const auto r = psys("run octagon --integrator euler --dt 0.02 --steps 100000 --out " + out("o"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("blow-up at step"), std::string::npos) << r.err;
  const fs::path o = out("o");
  const auto summary = nlohmann::json::parse(read(o / "summary.json"));
  EXPECT_EQ(summary["blew_up"], true);
  const long last_good = summary["blow_up"]["last_good_step"];
  EXPECT_EQ(summary["blow_up"]["step"], last_good + 1);
  EXPECT_LT(last_good, 100000);
  EXPECT_EQ(summary["steps"], last_good);
  // final.csv holds the last good state: finite numbers only.
  std::ifstream in(o / "final.csv");
  std::string line;
  std::getline(in, line);
  for (; std::getline(in, line);) {
    std::stringstream ss(line);
    for (std::string cell; std::getline(ss, cell, ',');) EXPECT_TRUE(std::isfinite(std::stod(cell))) << line;
  }
  EXPECT_EQ(lines(o / "energy.csv"), std::size_t(1 + last_good + 1));
}

struct BadRun {
  std::string args;
  std::vector<std::string> expected;  // substrings of stderr
};

TEST_F(Cli, BadInputExitsTwoAndWritesNothing) {
  const std::string missing = write("missing.json", R"({"version": 1, "particles": [{"x": [0, 0]}, {"x": [1, 0]}],
     "springs": [{"i": 0, "j": 1}, {"i": 1, "j": 4}]})");
  const std::string mass = write("mass.json", R"({"version": 1, "particles": [{"x": [0, 0], "mass": 0}]})");
  const std::string plane = write("plane.json", R"({"version": 1, "particles": [{"x": [0, 0]}],
     "planes": [{"a": 0, "b": 0, "c": 1}]})");
  const std::string broken = write("broken.json", R"({"version": 1, "particles": [{"x": [0, 0]})");
  const std::string huge = write("huge.json", R"({"version": 1, "particles": [{"x": [1e999, 0]}]})");
  const std::vector<BadRun> cases = {
      {"run " + missing, {"missing.json", "springs[1].j", "particle 4 does not exist"}},
      {"run " + mass, {"mass.json", "particles[0].mass", "> 0"}},
      {"run " + plane, {"plane.json", "planes[0]", "a = b = 0"}},
      {"run " + broken, {"broken.json", "malformed JSON", "line"}},
      {"run " + huge, {"huge.json", "not a finite number"}},
      {"run octagon --integrator rk4", {"--integrator", "rk4"}},
      {"run octagon --dt -1", {"--dt"}},
      {"run octagon --dt nan", {"--dt"}},
      {"run octagon --steps -5", {"--steps"}},
      {"run octagon --steps 10 --duration 1", {"--duration"}},
      {"run octagon --set spring_stifness=5", {"--set", "spring_stifness", "unknown parameter"}},
      {"run octagon --set restitution=abc", {"--set", "restitution", "finite number"}},
      {"run octagon --set restitution=2", {"--set", "restitution", "[0, 1]"}},
      {"run octagon --set time_step=0", {"--set", "time_step", "> 0"}},
      {"run octagon --external wind", {"--external", "wind"}},
      {"run octagon --area maybe", {"--area", "on or off"}},
      {"run octagon --threads -1", {"--threads"}},
      {"run nosuchpreset", {"nosuchpreset", "no such file or preset"}},
      {"run ./nosuch.json", {"nosuch.json", "no such file"}},
      {"run", {"SCENE"}},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.args);
    const fs::path o = dir_ / "out_bad";
    const auto r = psys(c.args + " --out " + o.string());
    EXPECT_EQ(r.code, 2) << r.err;
    for (const auto& e : c.expected) EXPECT_NE(r.err.find(e), std::string::npos) << "stderr: " << r.err;
    EXPECT_FALSE(fs::exists(o)) << "output directory was created";
  }
}

TEST_F(Cli, ImplicitRunReportsItsSolves) {
  const auto r =
      psys("run jelly --n 400 --integrator implicit-euler --steps 50 --preconditioner jacobi --out " + out("o"));
  ASSERT_EQ(r.code, 0) << r.err;
  const auto s = nlohmann::json::parse(read(fs::path(out("o")) / "summary.json"));
  EXPECT_EQ(s["integrator"], "implicit-euler");
  EXPECT_EQ(s["particles"], 400);
  const auto& solver = s["solver"];
  EXPECT_EQ(solver["preconditioner"], "jacobi");
  EXPECT_GT(solver["cg_iterations_mean"].get<double>(), 0.0);
  EXPECT_GE(solver["cg_iterations_max"].get<int>(), solver["cg_iterations_mean"].get<double>());
  EXPECT_EQ(solver["linear_solves"], 50);
  EXPECT_EQ(solver["unconverged_steps"], 0);
  EXPECT_LE(solver["worst_relative_residual"].get<double>(), solver["cg_tolerance"].get<double>());
}

TEST_F(Cli, UnconvergedSolvesAreCountedOrStopTheRun) {
  const std::string run = "run jelly --n 400 --integrator implicit-euler --steps 20 --set cg_max_iterations=1 ";
  auto r = psys(run + "--out " + out("a"));
  ASSERT_EQ(r.code, 0) << r.err;
  const auto s = nlohmann::json::parse(read(fs::path(out("a")) / "summary.json"));
  EXPECT_EQ(s["solver"]["unconverged_steps"], 20);
  EXPECT_GT(s["solver"]["worst_relative_residual"].get<double>(), s["solver"]["cg_tolerance"].get<double>());

  r = psys(run + "--require-convergence --out " + out("b"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("CG did not converge"), std::string::npos) << r.err;
  const auto sb = nlohmann::json::parse(read(fs::path(out("b")) / "summary.json"));
  EXPECT_EQ(sb["blew_up"], true);
  EXPECT_EQ(sb["steps"], 0);
}

TEST_F(Cli, SizedPresets) {
  ASSERT_EQ(psys("scene jelly --n 100 -o " + out("j.json")).code, 0);
  EXPECT_EQ(nlohmann::json::parse(read(out("j.json")))["particles"].size(), 100u);
  ASSERT_EQ(psys("run jelly --n 100 --integrator implicit-euler --steps 30 --out " + out("a")).code, 0);
  ASSERT_EQ(psys("run " + out("j.json") + " --integrator implicit-euler --steps 30 --out " + out("b")).code, 0);
  EXPECT_EQ(read(fs::path(out("a")) / "final.csv"), read(fs::path(out("b")) / "final.csv"));
  for (const std::string& bad : std::vector<std::string>{
           "run octagon --n 100", "run jelly --n 2", "run " + out("j.json") + " --n 100",
           "run jelly --integrator implicit-euler --preconditioner ilu",
           "run jelly --integrator implicit-euler --newton 0", "run jelly --set cg_max_iterations=2.5",
           "run jelly --integrator implicit-euler --warm-start guess",
           "run jelly --integrator implicit-euler --matrix-precision half"}) {
    SCOPED_TRACE(bad);
    const auto r = psys(bad + " --out " + out("bad"));
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_FALSE(fs::exists(out("bad")));
  }
}

// Reordered arrays do not show: final.csv lists the same ids in the same order, and
// the same values to round-off, as a run that never reorders.
TEST_F(Cli, ReorderingKeepsTheOutputsInIdOrder) {
  ASSERT_EQ(psys("run bodies --steps 200 --every 50 --out " + out("r")).code, 0);
  ASSERT_EQ(psys("run bodies --steps 200 --every 50 --reorder-every 0 --out " + out("p")).code, 0);
  EXPECT_GT(nlohmann::json::parse(read(fs::path(out("r")) / "summary.json"))["reorders"].get<int>(), 0);
  EXPECT_EQ(nlohmann::json::parse(read(fs::path(out("p")) / "summary.json"))["reorders"].get<int>(), 0);
  for (const char* file : {"final.csv", "trajectory.csv"}) {
    std::ifstream a(fs::path(out("r")) / file), b(fs::path(out("p")) / file);
    std::string la, lb;
    std::getline(a, la);
    std::getline(b, lb);
    int rows = 0, id_column = std::string(file) == "final.csv" ? 0 : 2;
    double worst = 0;
    while (std::getline(a, la) && std::getline(b, lb)) {
      std::vector<double> va, vb;
      std::stringstream sa(la), sb(lb);
      for (std::string f; std::getline(sa, f, ',');) va.push_back(std::stod(f));
      for (std::string f; std::getline(sb, f, ',');) vb.push_back(std::stod(f));
      ASSERT_EQ(va.size(), vb.size());
      ASSERT_EQ(va[id_column], vb[id_column]) << file << " row " << rows;
      for (std::size_t c = id_column + 1; c < va.size(); ++c) worst = std::max(worst, std::abs(va[c] - vb[c]));
      ++rows;
    }
    EXPECT_GE(rows, 900) << file;
    EXPECT_LT(worst, 1e-9) << file;
  }
}

TEST_F(Cli, ScenesTooDenseForThePairSweepAreRefused) {
  std::string json = R"({"version": 1, "toggles": {"repulsion": true}, "particles": [)";
  for (int i = 0; i < 6000; ++i) json += std::string(i ? "," : "") + R"({"x": [0.5, 0.5]})";
  const std::string dense = write("dense.json", json + "]}");
  const auto r = psys("run " + dense + " --steps 10 --out " + out("dense"));
  EXPECT_EQ(r.code, 2) << r.err;
  for (const char* e : {"dense.json", "repulsion", "candidate pairs", "repulsion_radius"})
    EXPECT_NE(r.err.find(e), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out("dense")));
  const auto bad = psys("run gas --reorder-every -1 --out " + out("bad"));
  EXPECT_EQ(bad.code, 2) << bad.err;
  EXPECT_NE(bad.err.find("--reorder-every"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(out("bad")));
}

TEST_F(Cli, SceneCommand) {
  EXPECT_EQ(psys("scene --list").code, 0);
  EXPECT_NE(read(dir_ / "stdout.txt").find("octagon"), std::string::npos);
  const auto r = psys("scene nosuch -o " + out("x.json"));
  EXPECT_EQ(r.code, 2);
  EXPECT_FALSE(fs::exists(out("x.json")));
  ASSERT_EQ(psys("scene circle -o " + out("c.json")).code, 0);
  const auto doc = nlohmann::json::parse(read(out("c.json")));
  EXPECT_EQ(doc["version"], 1);
  EXPECT_EQ(doc["particles"].size(), 100u);
}

}  // namespace
