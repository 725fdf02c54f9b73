// `psys run` and `psys scene` as a user runs them: outputs, exit codes, error
// messages, and that bad input leaves nothing behind.
#include <gtest/gtest.h>
#include <poll.h>
#include <pty.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>
#include <chrono>
#include <csignal>
#include <thread>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include "psys/checkpoint.hpp"
#include "psys/implicit.hpp"
#include "psys/integrator.hpp"
#include "psys/presets.hpp"
#include "psys/scene_io.hpp"
#include "test_draws.hpp"

namespace fs = std::filesystem;

namespace {

struct Result {
  int code;
  std::string err;
};

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    // The pid too: two checkouts' suites running at once must not share a directory.
    dir_ = fs::temp_directory_path() /
           ("psys_cli_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + "_" +
            std::to_string(getpid()));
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

// --set goes preset -> scene file -> reader: the chain's 8 bends, left at the
// default bending stiffness, take the new one (the checkpoint holds the scene run).
TEST_F(Cli, SetReachesTheChainsBends) {
  ASSERT_EQ(
      psys("run chain --steps 20 --set bending_stiffness=0.05 --checkpoint-every 10 -q --out " + out("bent")).code, 0);
  const psys::Checkpoint c = psys::decode_checkpoint(read(fs::path(out("bent")) / "checkpoint.bin"), "checkpoint.bin");
  ASSERT_EQ(c.scene.bends.size(), 8);
  for (double k : c.scene.bends.stiffness) EXPECT_EQ(k, 0.05);
  EXPECT_EQ(c.scene.params.bending_stiffness, 0.05);
}

TEST_F(Cli, BlowUpStopsWithAMessageAndKeepsTheGoodSteps) {
  const auto r = psys("run octagon --integrator euler --dt 0.02 --steps 100000 --out " + out("o"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("blow-up at step"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(": particle "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("largest force on it at the last good step: area (|f| = "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("the last good state is in " + out("o") + "/last_good.bin"), std::string::npos) << r.err;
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

  // The last good state loads: resumed for no further step, it is final.csv again.
  const std::string blown_final = read(o / "final.csv");
  const auto resumed = psys("run --resume " + (o / "last_good.bin").string() + " --steps " + std::to_string(last_good) +
                            " --out " + out("again"));
  EXPECT_EQ(resumed.code, 0) << resumed.err;
  EXPECT_EQ(read(fs::path(out("again")) / "final.csv"), blown_final);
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
  const std::string bend =
      write("bend.json", R"({"version": 1, "particles": [{"x": [0, 0]}, {"x": [1, 0]}, {"x": [1, 1]}],
     "bends": [{"i": 0, "j": 1, "k": 2, "rest_angle": 4}]})");
  const std::string broken = write("broken.json", R"({"version": 1, "particles": [{"x": [0, 0]})");
  const std::string huge = write("huge.json", R"({"version": 1, "particles": [{"x": [1e999, 0]}]})");
  const std::string deep =
      write("deep.json", R"({"version": 1, "particles": )" + std::string(100000, '[') + std::string(100000, ']') + "}");
  const std::string latin1 = write("latin1.json", "{\"version\": 1, \"name\": \"caf\xe9\", \"particles\": []}");
  const std::string far_index = write("index.json", R"({"version": 1, "particles": [{"x": [0, 0]}, {"x": [1, 0]}],
     "springs": [{"i": 0, "j": 4294967297}]})");
  const std::string wrong_type = write("type.json", R"({"version": 1, "particles": [{"x": "0, 0"}]})");
  const std::string no_version = write("noversion.json", R"({"particles": [{"x": [0, 0]}]})");
  const std::string vast = write("vast.json", "{");
  fs::resize_file(vast, std::uintmax_t(1) << 40);  // 1 TiB, sparse: refused from its size, never read
  const std::vector<BadRun> cases = {
      {"run " + deep, {"deep.json", "particles[0]", "expected an object"}},
      {"run " + latin1, {"latin1.json", "malformed JSON", "UTF-8"}},
      {"run " + far_index, {"index.json", "springs[0].j", "particle 4294967297 does not exist"}},
      {"run " + wrong_type, {"type.json", "particles[0].x", "expected [x, y], found a string"}},
      {"run " + no_version, {"noversion.json", "version", "missing"}},
      {"run " + vast, {"vast.json", "a 1024 GiB scene file", "available"}},
      {"run octagon --dt 1e-12", {"octagon", "parameters.time_step", "outside [1e-9, 10] s"}},
      {"run octagon --dt 1000", {"parameters.time_step", "outside"}},
      {"run jelly --n 40000 --integrator implicit-euler --max-memory 0.01", {"jelly", "GiB", "--max-memory"}},
      {"run octagon --checkpoint-every -1", {"--checkpoint-every"}},
      {"run " + missing, {"missing.json", "springs[1].j", "particle 4 does not exist"}},
      {"run " + mass, {"mass.json", "particles[0].mass", "> 0"}},
      {"run " + plane, {"plane.json", "planes[0]", "a = b = 0"}},
      {"run " + bend, {"bend.json", "bends[0].rest_angle", "(-pi, pi]"}},
      {"run " + broken, {"broken.json", "malformed JSON", "line"}},
      {"run " + huge, {"huge.json", "not a finite number"}},
      {"run octagon --integrator rk9", {"--integrator", "rk9"}},
      {"run octagon --dt -1", {"--dt"}},
      {"run octagon --dt nan", {"--dt"}},
      {"run octagon --steps -5", {"--steps"}},
      {"run octagon --steps 10 --duration 1", {"--duration"}},
      {"run octagon --set spring_stifness=5", {"--set", "spring_stifness", "unknown parameter"}},
      {"run octagon --set restitution=abc", {"--set", "restitution", "finite number"}},
      {"run octagon --set restitution=2", {"--set", "restitution", "[0, 1]"}},
      {"run gas --set repulsion_skin=-0.1", {"--set", "repulsion_skin", "[0, 1]"}},
      {"run gas --set repulsion_skin=1e300", {"--set", "repulsion_skin", "[0, 1]"}},
      {"run gas --set repulsion_skin=nan", {"--set", "repulsion_skin", "finite number"}},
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

// The preconditioners by name; auto reports what it chose.
TEST_F(Cli, PreconditionersAndTheAutomaticChoice) {
  struct Case {
    std::string args, asked, used;
  };
  const std::vector<Case> cases = {
      {"--n 1024 --dt 0.001 --preconditioner auto", "auto", "block-jacobi"},  // cheap: stays
      {"--n 4096 --dt 0.01", "auto", "amg"},                                  // the default; hundreds of BJ iterations
      {"--n 4096 --dt 0.01 --preconditioner amg", "amg", "amg"},
      {"--n 4096 --dt 0.01 --preconditioner block-jacobi", "block-jacobi", "block-jacobi"},
  };
  int amg_mean = 0, bj_mean = 0;
  for (const Case& c : cases) {
    SCOPED_TRACE(c.args);
    const auto r = psys("run jelly --steps 5 " + c.args + " --out " + out("p"));
    ASSERT_EQ(r.code, 0) << r.err;
    const auto s = nlohmann::json::parse(read(fs::path(out("p")) / "summary.json"));
    EXPECT_EQ(s["integrator"], "implicit-euler");
    EXPECT_EQ(s["solver"]["preconditioner"], c.asked);
    EXPECT_EQ(s["solver"]["preconditioner_used"], c.used);
    EXPECT_EQ(s["solver"]["unconverged_steps"], 0);
    if (c.asked == "amg") amg_mean = int(s["solver"]["cg_iterations_mean"].get<double>());
    if (c.asked == "block-jacobi") bj_mean = int(s["solver"]["cg_iterations_mean"].get<double>());
    fs::remove_all(out("p"));
  }
  EXPECT_LT(5 * amg_mean, bj_mean);
  const auto r = psys("run jelly --preconditioner multigrid --out " + out("bad"));
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--preconditioner"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("amg"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out("bad")));
}

TEST_F(Cli, UnconvergedSolvesAreCountedOrStopTheRun) {
  const std::string run = "run jelly --n 400 --integrator implicit-euler --steps 20 --set cg_max_iterations=1 ";
  auto r = psys(run + "--out " + out("a"));
  ASSERT_EQ(r.code, 0) << r.err;
  const auto s = nlohmann::json::parse(read(fs::path(out("a")) / "summary.json"));
  EXPECT_EQ(s["solver"]["unconverged_steps"], 20);
  EXPECT_GT(s["solver"]["worst_relative_residual"].get<double>(), s["solver"]["cg_tolerance"].get<double>());
  // Counted, and said: the run's steps are approximate.
  EXPECT_NE(r.err.find("warning: 20 of 20 implicit steps did not reach cg_tolerance"), std::string::npos) << r.err;
  r = psys("run jelly --n 400 --integrator implicit-euler --steps 20 --out " + out("c"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.err.find("warning"), std::string::npos) << r.err;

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
           "run jelly --set cg_tolerance=1", "run jelly --set cg_tolerance=0", "run jelly --set cg_tolerance=1e-16",
           "run jelly --set cg_tolerance=1e-300", "run jelly --integrator implicit-euler --warm-start guess",
           "run jelly --integrator implicit-euler --matrix-precision half"}) {
    SCOPED_TRACE(bad);
    const auto r = psys(bad + " --out " + out("bad"));
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_FALSE(fs::exists(out("bad")));
  }
}

// A scene names the integrator it runs with when --integrator
// is not given (the jelly: implicit Euler, since symplectic Euler blows it up at
// its h = 0.001); summary.json says which integrator ran and where it came from.
TEST_F(Cli, PresetsRunAtTheirDefaultsWithTheSceneIntegrator) {
  auto summary = [&](const std::string& dir) {
    return nlohmann::json::parse(read(fs::path(out(dir)) / "summary.json"));
  };
  // One second of the jelly's 0.001 s steps; a quarter of one under the sanitizers.
  const std::string duration = psys::test::under_sanitizers<std::string>("0.25", "1");
  const int steps = psys::test::under_sanitizers(250, 1000);
  const auto r = psys("run jelly --duration " + duration + " --out " + out("scene"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("steps of implicit-euler (the scene's integrator)"), std::string::npos) << r.err;
  const auto s = summary("scene");
  EXPECT_EQ(s["integrator"], "implicit-euler");
  EXPECT_EQ(s["integrator_source"], "scene");
  EXPECT_EQ(s["steps"], steps);
  EXPECT_EQ(s["blew_up"], false);

  // --integrator wins (at a step verlet is stable at on the jelly).
  ASSERT_EQ(psys("run jelly --integrator verlet --dt 1e-4 --steps 100 --out " + out("option")).code, 0);
  EXPECT_EQ(summary("option")["integrator"], "verlet");
  EXPECT_EQ(summary("option")["integrator_source"], "option");
  // A scene that names none runs with the default.
  ASSERT_EQ(psys("run octagon --steps 10 --out " + out("default")).code, 0);
  EXPECT_EQ(summary("default")["integrator"], "symplectic-euler");
  EXPECT_EQ(summary("default")["integrator_source"], "default");

  // The scene file keeps the recommendation, and runs as the preset does.
  ASSERT_EQ(psys("scene jelly -o " + out("jelly.json")).code, 0);
  EXPECT_EQ(nlohmann::json::parse(read(out("jelly.json")))["integrator"], "implicit-euler");
  ASSERT_EQ(psys("run " + out("jelly.json") + " --duration " + duration + " --out " + out("file")).code, 0);
  EXPECT_EQ(summary("file")["integrator"], "implicit-euler");
  EXPECT_EQ(summary("file")["integrator_source"], "scene");
  EXPECT_EQ(read(fs::path(out("file")) / "final.csv"), read(fs::path(out("scene")) / "final.csv"));

  // A resumed run keeps where its integrator came from.
  ASSERT_EQ(psys("run jelly --n 100 --steps 40 --checkpoint-every 20 -q --out " + out("ck")).code, 0);
  ASSERT_EQ(psys("run --resume " + out("ck") + "/checkpoint.bin -q").code, 0);
  EXPECT_EQ(summary("ck")["integrator"], "implicit-euler");
  EXPECT_EQ(summary("ck")["integrator_source"], "scene");
  EXPECT_EQ(summary("ck")["resumed_from"]["step"], 20);

  // psys scale without --integrator: the preset's.
  ASSERT_EQ(psys("scale jelly --n 100 --steps 2 --warmup 0 -q --out " + out("scale.csv")).code, 0);
  std::ifstream csv(out("scale.csv"));
  std::string header, row;
  ASSERT_TRUE(std::getline(csv, header) && std::getline(csv, row));
  EXPECT_EQ(row.substr(0, row.find(',', row.find(',') + 1)), "jelly,implicit-euler") << row;
}

// A bad "integrator" in a scene file: exit 2, the message names the file, the key
// and the values allowed, and nothing is written or changed.
TEST_F(Cli, ABadSceneIntegratorIsRefused) {
  const std::string text = R"({"version": 1, "integrator": "rk9", "particles": [{"x": [0, 0]}]})";
  const std::string bad = write("bad.json", text);
  const std::string number = write("number.json", R"({"version": 1, "integrator": 2, "particles": [{"x": [0, 0]}]})");
  for (const std::string& cmd :
       {"run " + bad + " --steps 10 --out " + out("o"), "run " + bad + " --integrator verlet --out " + out("o"),
        "stability " + bad + " --out " + out("o")}) {
    SCOPED_TRACE(cmd);
    const auto r = psys(cmd);
    EXPECT_EQ(r.code, 2) << r.err;
    for (const std::string& e : std::vector<std::string>{
             bad + ": integrator: unknown value \"rk9\"",
             "(expected one of: euler, symplectic-euler, midpoint, verlet, rk4, forest-ruth, implicit-euler)"})
      EXPECT_NE(r.err.find(e), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(out("o")));
  }
  const auto r = psys("run " + number + " --out " + out("o"));
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find(number + ": integrator: expected a string, found a number"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out("o")));
  EXPECT_EQ(read(bad), text);  // the scene file itself is untouched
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

// --profile: a phase table on stdout and the same phases in summary.json, adding up
// (with what no phase covers) to the loop's wall time.
TEST_F(Cli, RunProfilePrintsPhasesAndWritesThem) {
  const auto r = psys("run gas --n 3000 --steps 20 --energy-every 5 --every 10 --profile --out " + out("o"));
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string table = read(dir_ / "stdout.txt");
  for (const char* e : {"phase", "per step", "force/repulsion", "grid_build", "output", "(unattributed)", "wall"})
    EXPECT_NE(table.find(e), std::string::npos) << e << "\n" << table;
  const auto s = nlohmann::json::parse(read(fs::path(out("o")) / "summary.json"));
  ASSERT_TRUE(s.contains("profile")) << s.dump(2);
  const auto& p = s["profile"];
  EXPECT_EQ(p["steps"], 20);
  const double wall = p["wall_seconds"];
  double sum = 0.0;
  for (const auto& [name, ph] : p["phases"].items()) {
    EXPECT_GE(ph["seconds"].get<double>(), 0.0) << name;
    EXPECT_GT(ph["calls"].get<int>(), 0) << name;
    EXPECT_NEAR(ph["share"].get<double>(), ph["seconds"].get<double>() / wall, 1e-12) << name;
    EXPECT_NEAR(ph["per_step_seconds"].get<double>(), ph["seconds"].get<double>() / 20, 1e-12) << name;
    sum += ph["seconds"].get<double>();
  }
  for (const char* ph :
       {"force/repulsion", "force/damping", "force/plane", "grid_build", "integration", "check", "energy", "output"})
    EXPECT_TRUE(p["phases"].contains(ph)) << ph;
  EXPECT_LE(sum, wall);
  EXPECT_LE(p["step_seconds"].get<double>(), wall);
  EXPECT_NEAR(p["unattributed_seconds"].get<double>(), wall - sum, 1e-9);
  EXPECT_LT(p["unattributed_seconds"].get<double>(), 0.05 * wall);
  // Without --profile there is no profile.
  ASSERT_EQ(psys("run gas --n 300 --steps 5 --out " + out("plain")).code, 0);
  EXPECT_FALSE(nlohmann::json::parse(read(fs::path(out("plain")) / "summary.json")).contains("profile"));
}

// The repulsion's neighbour lists: --profile's neighbour_list phase counts the
// builds, the line under the table and summary.json say how long lists lasted.
TEST_F(Cli, RunCountsNeighbourLists) {
  const auto r = psys("run gas --n 3000 --steps 60 --energy-every 0 --reorder-every 25 --profile --out " + out("o"));
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string table = read(dir_ / "stdout.txt");
  for (const char* e : {"neighbour_list", "neighbour lists: ", "steps (min "})
    EXPECT_NE(table.find(e), std::string::npos) << e << "\n" << table;
  const auto s = nlohmann::json::parse(read(fs::path(out("o")) / "summary.json"));
  const auto& l = s["neighbour_lists"];
  const int builds = l["builds"].get<int>();
  EXPECT_GE(builds, 3);  // the start and the reorders after steps 25 and 50
  EXPECT_LT(builds, 30);
  EXPECT_EQ(s["profile"]["phases"]["neighbour_list"]["calls"].get<int>(), builds);
  EXPECT_EQ(l["steps_per_list"]["lists"].get<int>(), builds - 1);
  EXPECT_LE(l["steps_per_list"]["max"].get<int>(), 25);
  EXPECT_GE(l["steps_per_list"]["min"].get<int>(), 1);
  EXPECT_GE(l["steps_per_list"]["mean"].get<double>(), 2.0);
  // Without the repulsion no list is built.
  ASSERT_EQ(psys("run octagon --steps 20 --out " + out("plain")).code, 0);
  EXPECT_EQ(nlohmann::json::parse(read(fs::path(out("plain")) / "summary.json"))["neighbour_lists"]["builds"], 0);
}

// --trace: Chrome trace-event JSON: complete ("X") events with name, cat, ts, dur,
// pid, tid and the step in args, one "step" event per step, every phase event
// inside its step.
TEST_F(Cli, RunTraceIsTraceEventJson) {
  const auto r = psys("run jelly --n 400 --integrator implicit-euler --steps 6 --trace " + out("t/trace.json"));
  ASSERT_EQ(r.code, 0) << r.err;
  const auto doc = nlohmann::json::parse(read(out("t/trace.json")));
  EXPECT_EQ(doc["displayTimeUnit"], "ms");
  EXPECT_EQ(doc["otherData"]["steps"], 6);
  EXPECT_EQ(doc["otherData"]["trace_truncated"], false);
  ASSERT_TRUE(doc["traceEvents"].is_array());
  std::map<std::int64_t, std::pair<double, double>> steps;  // step -> [ts, ts + dur]
  std::vector<nlohmann::json> phases;
  std::set<std::string> names;
  for (const auto& e : doc["traceEvents"]) {
    ASSERT_TRUE(e["ph"].is_string()) << e;
    if (e["ph"] == "M") continue;
    ASSERT_EQ(e["ph"], "X") << e;
    ASSERT_TRUE(e["name"].is_string() && e["cat"].is_string()) << e;
    ASSERT_TRUE(e["ts"].is_number() && e["dur"].is_number()) << e;
    ASSERT_TRUE(e["pid"].is_number_integer() && e["tid"].is_number_integer()) << e;
    EXPECT_GE(e["ts"].get<double>(), 0.0);
    EXPECT_GE(e["dur"].get<double>(), 0.0);
    const std::int64_t k = e["args"]["step"];
    if (e["name"] == "step") {
      EXPECT_TRUE(
          steps.emplace(k, std::pair{e["ts"].get<double>(), e["ts"].get<double>() + e["dur"].get<double>()}).second);
    } else {
      phases.push_back(e);
      names.insert(e["name"].get<std::string>());
    }
  }
  ASSERT_EQ(steps.size(), 6u);
  EXPECT_EQ(steps.begin()->first, 1);
  for (const char* n :
       {"force/spring", "jacobian/spring", "jacobian/area", "assembly", "preconditioner", "cg", "integration", "check"})
    EXPECT_TRUE(names.count(n)) << n;
  for (const auto& e : phases) {
    const auto it = steps.find(e["args"]["step"].get<std::int64_t>());
    ASSERT_NE(it, steps.end()) << e;
    // Times are written in microseconds to 3 decimals.
    EXPECT_GE(e["ts"].get<double>(), it->second.first - 1e-3) << e;
    EXPECT_LE(e["ts"].get<double>() + e["dur"].get<double>(), it->second.second + 2e-3) << e;
  }
  // A trace path that is a directory is refused up front.
  fs::create_directories(out("tdir"));
  const auto bad = psys("run octagon --steps 5 --trace " + out("tdir") + " --out " + out("bad"));
  EXPECT_EQ(bad.code, 2) << bad.err;
  EXPECT_NE(bad.err.find("--trace"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(out("bad")));
}

// psys scale: one CSV row per integrator, size and thread count, in that order.
TEST_F(Cli, ScaleWritesOneRowPerRun) {
  const auto r = psys("scale gas --n 100,300 --threads 1,2 --steps 3 --integrator symplectic-euler,verlet --out " +
                      out("s/gas.csv"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("[8/8]"), std::string::npos) << r.err;  // progress
  std::ifstream in(out("s/gas.csv"));
  std::string header;
  ASSERT_TRUE(std::getline(in, header));
  std::vector<std::string> columns;
  for (std::stringstream hs(header); std::getline(hs, columns.emplace_back(), ',');) {
  }
  columns.pop_back();
  auto col = [&](const std::string& name) {
    const auto it = std::find(columns.begin(), columns.end(), name);
    EXPECT_NE(it, columns.end()) << name;
    return std::size_t(it - columns.begin());
  };
  std::vector<std::tuple<std::string, std::string, std::string>> runs;
  for (std::string line; std::getline(in, line);) {
    std::vector<std::string> f;
    for (std::stringstream ls(line); std::getline(ls, f.emplace_back(), ',');) {
    }
    f.pop_back();
    ASSERT_EQ(f.size(), columns.size()) << line;
    runs.emplace_back(f[col("integrator")], f[col("n")], f[col("threads")]);
    EXPECT_EQ(f[col("status")], "ok");
    EXPECT_EQ(f[col("steps")], "3");
    EXPECT_GT(std::stod(f[col("seconds_per_step")]), 0.0);
    EXPECT_NEAR(std::stod(f[col("particle_steps_per_second")]) * std::stod(f[col("seconds_per_particle_step")]), 1.0,
                1e-4);
    double shares = 0.0;
    for (std::size_t k = 0; k < columns.size(); ++k)
      if (columns[k].rfind("share_", 0) == 0 && columns[k] != "share_unattributed") {
        const double v = std::stod(f[k]);
        EXPECT_GE(v, 0.0) << columns[k];
        shares += v;
      }
    // The phases and the unattributed rest add up to the run's wall time. How much
    // the phases cover is a timing (3 steps of 100 particles on a loaded machine can
    // be mostly fork-join), so it is not asserted.
    EXPECT_GT(std::stod(f[col("share_force/repulsion")]), 0.0);
    EXPECT_GT(shares, 0.0);
    EXPECT_LE(shares, 1.0 + 1e-5);
    EXPECT_NEAR(shares + std::stod(f[col("share_unattributed")]), 1.0, 1e-4);
  }
  const std::vector<std::tuple<std::string, std::string, std::string>> expected = {
      {"symplectic-euler", "100", "1"}, {"symplectic-euler", "100", "2"},
      {"symplectic-euler", "300", "1"}, {"symplectic-euler", "300", "2"},
      {"verlet", "100", "1"},           {"verlet", "100", "2"},
      {"verlet", "300", "1"},           {"verlet", "300", "2"}};
  EXPECT_EQ(runs, expected);

  // The plotting tool draws the three PNG files from it.
  if (std::system("/usr/bin/python3 -c 'import matplotlib' 2>/dev/null") != 0)
    GTEST_SKIP() << "python3-matplotlib is not installed (tools/install-deps.sh installs it)";
  const std::string plot = std::string(PSYS_SOURCE_DIR) + "/tools/plot_scale.py " + out("s/gas.csv") + " --out " +
                           out("plots") + " > " + out("plot.txt") + " 2>&1";
  ASSERT_EQ(std::system(plot.c_str()), 0) << read(out("plot.txt"));
  for (const char* png : {"gas-time.png", "gas-per-particle.png", "gas-phases.png"}) {
    const std::string bytes = read(fs::path(out("plots")) / png);
    ASSERT_GT(bytes.size(), 24u) << png;
    EXPECT_EQ(bytes.substr(1, 3), "PNG") << png;
    const auto be32 = [&](std::size_t at) {
      return (std::uint32_t(std::uint8_t(bytes[at])) << 24) | (std::uint32_t(std::uint8_t(bytes[at + 1])) << 16) |
             (std::uint32_t(std::uint8_t(bytes[at + 2])) << 8) | std::uint32_t(std::uint8_t(bytes[at + 3]));
    };
    EXPECT_GE(be32(16), 400u) << png;  // IHDR width
    EXPECT_GE(be32(20), 300u) << png;  // IHDR height
  }
}

TEST_F(Cli, ScaleRefusesBadInputBeforeRunning) {
  struct Bad {
    std::string args, names;
  };
  const Bad cases[] = {
      {"gas --n 100,abc --steps 2", "--n"},
      {"gas --n 100,,300 --steps 2", "--n"},
      {"gas --n 2 --steps 2", "--n"},
      {"gas --n 100 --threads -1 --steps 2", "--threads"},
      {"gas --n 100 --integrator euler,rk9 --steps 2", "--integrator"},
      {"gas --n 100 --integrator euler,rk9 --steps 2", "rk9"},
      {"gas --n 100 --threads 2000 --steps 2", "--threads"},
      {"gas --n 3e7 --steps 2", "--n"},
      {"gas --n 100 --dt 0 --steps 2", "--dt"},
      {"gas --n 100 --warmup -1 --steps 2", "--warmup"},
      // Packed too densely for the pair sweep at the second size: refused, not run.
      {"gas --n 100,6000 --steps 2 --set repulsion_radius=2", "candidate pairs"},
      {"gas --n 100 --steps 0", "--steps"},
      {"octagon --n 100 --steps 2", "sized preset"},
      {"gas --n 100 --steps 2 --set nosuch=1", "nosuch"},
  };
  for (const Bad& b : cases) {
    const auto r = psys("scale " + b.args + " --out " + out("bad/s.csv"));
    EXPECT_EQ(r.code, 2) << b.args << "\n" << r.err;
    EXPECT_NE(r.err.find(b.names), std::string::npos) << b.args << "\n" << r.err;
    EXPECT_FALSE(fs::exists(out("bad"))) << b.args;
  }
  fs::create_directories(out("adir"));
  const auto dir = psys("scale gas --n 100 --steps 2 --out " + out("adir"));
  EXPECT_EQ(dir.code, 2) << dir.err;
  EXPECT_NE(dir.err.find("--out"), std::string::npos) << dir.err;
}

// A run that blows up is a row with its status and no timings, and the command
// exits 3 after the other runs.
TEST_F(Cli, ScaleRecordsBlowUps) {
  const auto r =
      psys("scale gas --n 100 --integrator euler,implicit-euler --threads 1 --steps 50 --dt 0.5 --out " + out("s.csv"));
  EXPECT_EQ(r.code, 3) << r.err;
  EXPECT_NE(r.err.find("blew up"), std::string::npos) << r.err;
  std::ifstream in(out("s.csv"));
  std::string header, euler, implicit;
  ASSERT_TRUE(std::getline(in, header) && std::getline(in, euler) && std::getline(in, implicit));
  EXPECT_NE(euler.find("euler,100,100,1,"), std::string::npos) << euler;
  EXPECT_NE(euler.find(",,,,,blow-up at step"), std::string::npos) << euler;  // no timings
  EXPECT_NE(implicit.find(",ok,"), std::string::npos) << implicit;
}

// Frames: --render PNGs and --vtk files at step 0, every --frame-every steps and
// the last step; summary.json counts them.
TEST_F(Cli, RunWritesRenderedAndParaViewFrames) {
  const auto r = psys("run octagon --steps 100 --frame-every 40 --render " + out("png") +
                      " --render-size 200x150 --vtk " + out("vtk") + " --out " + out("o"));
  ASSERT_EQ(r.code, 0) << r.err;
  for (const char* f : {"frame_000000.png", "frame_000001.png", "frame_000002.png", "frame_000003.png"})
    EXPECT_TRUE(fs::exists(fs::path(out("png")) / f)) << f;  // steps 0, 40, 80, 100
  EXPECT_FALSE(fs::exists(fs::path(out("png")) / "frame_000004.png"));
  const std::string png = read(fs::path(out("png")) / "frame_000000.png");
  ASSERT_GT(png.size(), 24u);
  EXPECT_EQ(png.substr(1, 3), "PNG");
  EXPECT_EQ(std::uint8_t(png[19]), 200u);  // IHDR width (low byte)
  EXPECT_EQ(std::uint8_t(png[23]), 150u);  // IHDR height (low byte)
  for (const char* f : {"frame_000000.vtp", "frame_000003.vtp", "series.pvd"})
    EXPECT_TRUE(fs::exists(fs::path(out("vtk")) / f)) << f;
  const std::string pvd = read(fs::path(out("vtk")) / "series.pvd");
  EXPECT_NE(pvd.find("timestep=\"0.1\""), std::string::npos) << pvd;
  const auto s = nlohmann::json::parse(read(fs::path(out("o")) / "summary.json"));
  EXPECT_EQ(s["frames"]["count"], 4);
  EXPECT_EQ(s["frames"]["every_steps"], 40);
}

// A run that blows up after frames: energy.csv still ends with the last good
// step, the last frame shows it, and frames of an earlier run in the same
// directory are gone (they would end up in --video).
TEST_F(Cli, FramesOfARunThatBlowsUp) {
  ASSERT_EQ(psys("run octagon --steps 300 --frame-every 10 --render " + out("png") + " --render-size 64x64").code, 0);
  ASSERT_TRUE(fs::exists(fs::path(out("png")) / "frame_000030.png"));
  const auto r = psys("run octagon --integrator euler --dt 0.003 --energy-every 0 --frame-every 7 --render " +
                      out("png") + " --render-size 64x64 --out " + out("o"));
  ASSERT_EQ(r.code, 3) << r.err;
  const auto s = nlohmann::json::parse(read(fs::path(out("o")) / "summary.json"));
  const int last_good = s["steps"];
  std::ifstream in(fs::path(out("o")) / "energy.csv");
  std::string line, last;
  while (std::getline(in, line)) last = line;
  EXPECT_EQ(last.substr(0, last.find(',')), std::to_string(last_good)) << last;
  const int frames = s["frames"]["count"];
  EXPECT_EQ(frames, last_good / 7 + 1 + (last_good % 7 ? 1 : 0));
  const std::string last_name = std::to_string(frames - 1);
  EXPECT_TRUE(
      fs::exists(fs::path(out("png")) / ("frame_" + std::string(6 - last_name.size(), '0') + last_name + ".png")));
  std::size_t pngs = 0;
  for (const auto& f : fs::directory_iterator(out("png"))) pngs += f.path().extension() == ".png";
  EXPECT_EQ(pngs, std::size_t(frames));  // none left from the 31-frame run
}

TEST_F(Cli, FrameOptionsAreCheckedBeforeAnythingIsWritten) {
  std::ofstream(out("afile")) << "x";
  struct Bad {
    std::string args, names;
  };
  const Bad cases[] = {
      {"--render " + out("png") + " --video " + out("v.avi"), "--video"},
      {"--video " + out("v.mp4"), "--render"},
      {"--render " + out("png") + " --render-size 100", "--render-size"},
      {"--render " + out("png") + " --render-size 10x10", "--render-size"},
      {"--render " + out("afile"), "--render"},
      {"--vtk " + out("afile"), "--vtk"},
      {"--vtk " + out("afile") + "/sub", "--vtk"},
      {"--vtk " + out("vtk") + " --frame-every -1", "--frame-every"},
      {"--show-forces", "--show-forces"},
      {"--render " + out("png") + " --fps 0", "--fps"},
  };
  for (const Bad& b : cases) {
    const auto r = psys("run octagon --steps 10 --out " + out("o") + " " + b.args);
    EXPECT_EQ(r.code, 2) << b.args << "\n" << r.err;
    EXPECT_NE(r.err.find(b.names), std::string::npos) << b.args << "\n" << r.err;
    for (const char* d : {"o", "png", "vtk"}) EXPECT_FALSE(fs::exists(out(d))) << b.args << ": " << d;
  }
}

// psys stability: a row per integrator in stability.csv, an energy series per
// integrator at the shared step, a table on stdout; the ordering on the octagon.
TEST_F(Cli, StabilityWritesTheTableAndTheEnergySeries) {
  const auto r = psys(
      "stability octagon --integrators euler,verlet,implicit-euler --dt-range 1e-4:0.5 --duration 1 "
      "--ratio 1.05 --out " +
      out("st"));
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string table = read(dir_ / "stdout.txt");
  for (const char* e : {"largest stable", "euler", "verlet", "implicit-euler"})
    EXPECT_NE(table.find(e), std::string::npos) << table;
  std::ifstream in(fs::path(out("st")) / "stability.csv");
  std::string header, line;
  ASSERT_TRUE(std::getline(in, header));
  EXPECT_EQ(header.rfind("integrator,bracket,stable_dt,unstable_dt,runs", 0), 0u) << header;
  std::map<std::string, double> limit;
  while (std::getline(in, line)) {
    const auto c1 = line.find(','), c2 = line.find(',', c1 + 1), c3 = line.find(',', c2 + 1);
    limit[line.substr(0, c1)] = std::stod(line.substr(c2 + 1, c3 - c2 - 1));
  }
  ASSERT_EQ(limit.size(), 3u);
  EXPECT_LT(limit["euler"], limit["verlet"]);
  EXPECT_GT(limit["implicit-euler"], 10 * limit["verlet"]);
  std::set<std::string> series;
  std::ifstream en(fs::path(out("st")) / "energy.csv");
  for (std::getline(en, line); std::getline(en, line);) series.insert(line.substr(0, line.find(',')));
  EXPECT_EQ(series, (std::set<std::string>{"euler", "verlet", "implicit-euler"}));

  std::ofstream(out("afile")) << "x";
  const auto file_out = psys("stability octagon --out " + out("afile"));
  EXPECT_EQ(file_out.code, 2) << file_out.err;
  EXPECT_NE(file_out.err.find("--out"), std::string::npos) << file_out.err;
  EXPECT_EQ(file_out.err.find("euler:"), std::string::npos) << "ran before refusing: " << file_out.err;
  for (const char* bad : {"--dt-range 0.1:0.01", "--dt-range 1e-3", "--dt-range 0:1", "--integrators rk9", "--ratio 1",
                          "--duration -1", "--plot-dt 1e-9"}) {
    const auto b = psys(std::string("stability octagon ") + bad + " --out " + out("bad"));
    EXPECT_EQ(b.code, 2) << bad << "\n" << b.err;
    EXPECT_FALSE(fs::exists(out("bad"))) << bad;
  }
}

// psys accuracy's accuracy.csv as rows of named cells.
std::vector<std::map<std::string, std::string>> read_rows(const fs::path& path) {
  std::ifstream in(path);
  std::vector<std::string> header;
  std::vector<std::map<std::string, std::string>> rows;
  auto split = [](const std::string& line) {
    std::vector<std::string> cells;
    std::stringstream s(line);
    for (std::string c; std::getline(s, c, ',');) cells.push_back(c);
    if (!line.empty() && line.back() == ',') cells.emplace_back();
    return cells;
  };
  std::string line;
  if (!std::getline(in, line)) return rows;
  header = split(line);
  while (std::getline(in, line)) {
    const std::vector<std::string> cells = split(line);
    EXPECT_EQ(cells.size(), header.size()) << line;
    std::map<std::string, std::string> row;
    for (std::size_t i = 0; i < header.size() && i < cells.size(); ++i) row[header[i]] = cells[i];
    rows.push_back(row);
  }
  return rows;
}

// The circle's motion, exactly: each particle alone under the centre force -C x
// and the viscous damping -d v, m x'' = -C x - d x' (underdamped), x at time t.
std::vector<psys::Vec2> circle_exact(double t) {
  const psys::Scene s = *psys::make_preset("circle");
  std::vector<psys::Vec2> x;
  for (psys::Index i = 0; i < s.particles.size(); ++i) {
    const double m = s.particles.mass[i], C = s.params.center_strength, d = s.params.viscous_damping;
    const double gamma = d / (2 * m), wd = std::sqrt(C / m - gamma * gamma);
    const psys::Vec2 x0 = s.particles.x[i], v0 = s.particles.v[i];
    x.push_back(std::exp(-gamma * t) * (x0 * std::cos(wd * t) + (v0 + gamma * x0) / wd * std::sin(wd * t)));
  }
  return x;
}

// final.csv's positions (psys run writes them by increasing id).
std::vector<psys::Vec2> final_positions(const fs::path& path) {
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  std::vector<psys::Vec2> x;
  while (std::getline(in, line)) {
    double id, px, py, vx, vy;
    if (std::sscanf(line.c_str(), "%lf,%lf,%lf,%lf,%lf", &id, &px, &py, &vx, &vy) == 5) x.emplace_back(px, py);
  }
  return x;
}

// Max and RMS over particles of |a - b|.
std::pair<double, double> max_rms(const std::vector<psys::Vec2>& a, const std::vector<psys::Vec2>& b) {
  double max = 0, sum = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    max = std::max(max, (a[i] - b[i]).norm());
    sum += (a[i] - b[i]).squaredNorm();
  }
  return {max, std::sqrt(sum / double(a.size()))};
}

// psys accuracy's errors on the circle are the errors of the same runs made by
// psys run, measured independently against the exact damped oscillator, to 1%:
// with the default reference (its own error under 1% of the smallest), and with
// a reference final.csv (the errors against it exactly; against the exact
// solution to 1%).
TEST_F(Cli, AccuracyErrorsAreThoseOfPsysRunAgainstTheExactSolution) {
  const double T = 1.0;
  const auto r = psys(
      "accuracy circle --integrators euler,midpoint,rk4 --dt-range 1e-3:4e-3 --points 2 --duration 1 "
      "-q --out " +
      out("acc"));
  ASSERT_EQ(r.code, 0) << r.err;
  const std::vector<psys::Vec2> exact = circle_exact(T);
  const auto rows = read_rows(fs::path(out("acc")) / "accuracy.csv");
  ASSERT_EQ(rows.size(), 6u);
  EXPECT_EQ(rows[0].at("reference"), "rk4");
  EXPECT_EQ(rows[0].at("reference_capped"), "0");
  // The reference for the file test: rk4 at a small step, by psys run.
  ASSERT_EQ(psys("run circle --integrator rk4 --dt 1e-4 --duration 1 --out " + out("ref")).code, 0);
  const std::string ref_file = (fs::path(out("ref")) / "final.csv").string();
  const std::vector<psys::Vec2> ref_x = final_positions(ref_file);
  ASSERT_EQ(psys("accuracy circle --integrators euler,midpoint,rk4 --dt-range 1e-3:4e-3 --points 2 --duration 1 "
                 "-q --reference " +
                 ref_file + " --out " + out("accf"))
                .code,
            0);
  const auto file_rows = read_rows(fs::path(out("accf")) / "accuracy.csv");
  ASSERT_EQ(file_rows.size(), 6u);
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const auto& row = rows[k];
    SCOPED_TRACE(row.at("integrator") + " at dt " + row.at("dt"));
    EXPECT_EQ(row.at("stable"), "1");
    const std::string run = "run circle --integrator " + row.at("integrator") + " --dt " + row.at("dt") + " --steps " +
                            row.at("steps") + " --out " + out("run");
    ASSERT_EQ(psys(run).code, 0);
    const std::vector<psys::Vec2> x = final_positions(fs::path(out("run")) / "final.csv");
    ASSERT_EQ(x.size(), 100u);
    const auto [max_exact, rms_exact] = max_rms(x, exact);
    EXPECT_NEAR(std::stod(row.at("max_error")), max_exact, 0.01 * max_exact);
    EXPECT_NEAR(std::stod(row.at("rms_error")), rms_exact, 0.01 * rms_exact);
    // Against the file: the same computation on the same states.
    const auto [max_file, rms_file] = max_rms(x, ref_x);
    EXPECT_EQ(file_rows[k].at("reference"), ref_file);
    EXPECT_NEAR(std::stod(file_rows[k].at("max_error")), max_file, 1e-12 * max_file);
    EXPECT_NEAR(std::stod(file_rows[k].at("rms_error")), rms_file, 1e-12 * rms_file);
    // The energy error against the file: against the energy of its state, which
    // is the energy psys run reported at its end.
    const double e_run = nlohmann::json::parse(read(fs::path(out("run")) / "summary.json"))["final_energy"]["total"];
    const double e_ref = nlohmann::json::parse(read(fs::path(out("ref")) / "summary.json"))["final_energy"]["total"];
    EXPECT_NEAR(std::stod(file_rows[k].at("energy_error")), std::abs(e_run - e_ref), 1e-12 * std::abs(e_ref));
    if (row.at("integrator") != "rk4") {
      EXPECT_NEAR(max_file, max_exact, 0.01 * max_exact);
    }
  }
  // A reference of other particles, or no final.csv at all: refused, naming it, nothing written.
  ASSERT_EQ(psys("run octagon --steps 10 --out " + out("oct")).code, 0);
  for (const std::string& bad : {(fs::path(out("oct")) / "final.csv").string(),
                                 (fs::path(out("oct")) / "summary.json").string(), out("missing.csv")}) {
    const auto b = psys("accuracy circle --integrators euler --reference " + bad + " --out " + out("bad"));
    EXPECT_EQ(b.code, 2) << b.err;
    EXPECT_NE(b.err.find("--reference"), std::string::npos) << b.err;
    EXPECT_NE(b.err.find(bad), std::string::npos) << b.err;
    EXPECT_FALSE(fs::exists(out("bad")));
  }
}

// The observed order of every integrator on the circle (smooth, damped, no
// contact) is within 0.2 of the table's, over steps where the errors are above
// round-off and in their asymptotic range.
TEST_F(Cli, AccuracyObservesEachIntegratorsOrderOnTheCircle) {
  // First-order methods at smaller steps (explicit Euler grows past 5e-3 s here).
  const std::vector<std::pair<std::string, std::string>> studies = {
      {"euler,symplectic-euler,implicit-euler", "2e-4:2e-3"}, {"midpoint,verlet,rk4,forest-ruth", "1e-3:1e-2"}};
  std::set<std::string> seen;
  for (const auto& [integrators, range] : studies) {
    const std::string o = out("ord" + std::to_string(seen.size()));
    const auto r = psys("accuracy circle --integrators " + integrators + " --dt-range " + range +
                        " --points 4 --duration 1 -q --out " + o);
    ASSERT_EQ(r.code, 0) << r.err;
    for (const auto& row : read_rows(fs::path(o) / "accuracy.csv")) {
      SCOPED_TRACE(row.at("integrator") + " at dt " + row.at("dt"));
      seen.insert(row.at("integrator"));
      EXPECT_EQ(row.at("in_fit"), "1");
      const int order = psys::order_of_accuracy(*psys::parse_integrator(row.at("integrator")));
      EXPECT_EQ(std::stoi(row.at("table_order")), order);
      EXPECT_NEAR(std::stod(row.at("observed_order")), order, 0.2);
    }
    const std::string table = read(dir_ / "stdout.txt");
    EXPECT_NE(table.find("observed order"), std::string::npos) << table;
  }
  std::set<std::string> all;
  for (const psys::IntegratorInfo& i : psys::integrators()) all.insert(std::string(i.name));
  EXPECT_EQ(seen, all);
}

// accuracy.csv is the same for 1 and 2 threads but for its timing column; a run
// that blows up is a row marked unstable, without errors.
TEST_F(Cli, AccuracyIsTheSameForAnyThreadCountAndMarksBlowUps) {
  // The gas at 10k particles: its pair sweeps are split over both threads (at 5k,
  // under the sanitizers, the same stages are).
  const std::string study = "accuracy gas --n " + std::to_string(psys::test::under_sanitizers(5000, 10000)) +
                            " --integrators verlet,midpoint --dt-range 2e-3:4e-3 --points 2 --duration 0.008 -q ";
  ASSERT_EQ(psys(study + "--threads 1 --out " + out("t1")).code, 0);
  ASSERT_EQ(psys(study + "--threads 2 --out " + out("t2")).code, 0);
  const auto a = read_rows(fs::path(out("t1")) / "accuracy.csv"), b = read_rows(fs::path(out("t2")) / "accuracy.csv");
  ASSERT_EQ(a.size(), 4u);
  ASSERT_EQ(b.size(), a.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    auto x = a[i], y = b[i];
    EXPECT_GT(std::stod(x.at("max_error")), 0.0);
    x.erase("wall_per_simulated_second");
    y.erase("wall_per_simulated_second");
    EXPECT_EQ(x, y);
  }
  // Explicit Euler at 0.05 s on the octagon: far past its limit (0.0006 s).
  const auto r = psys(
      "accuracy octagon --integrators euler,rk4 --dt-range 2e-4:0.05 --points 2 --duration 1 -q --out " + out("blow"));
  ASSERT_EQ(r.code, 0) << r.err;
  const auto rows = read_rows(fs::path(out("blow")) / "accuracy.csv");
  ASSERT_EQ(rows.size(), 4u);
  EXPECT_EQ(rows[1].at("integrator"), "euler");
  EXPECT_EQ(rows[1].at("stable"), "0");
  EXPECT_EQ(rows[1].at("max_error"), "");
  EXPECT_EQ(rows[1].at("rms_error"), "");
  EXPECT_EQ(rows[1].at("energy_error"), "");
  EXPECT_EQ(rows[1].at("in_fit"), "0");
  EXPECT_EQ(rows[0].at("stable"), "1");
  EXPECT_NE(rows[0].at("max_error"), "");
}

// Bad values: exit 2 naming the option, before anything runs or is written.
TEST_F(Cli, AccuracyRefusesBadOptionsBeforeWritingAnything) {
  std::ofstream(out("afile")) << "x";
  for (const auto& [args, option] :
       std::vector<std::pair<std::string, std::string>>{{"--dt-range 0.1:0.01", "--dt-range"},
                                                        {"--dt-range 1e-3", "--dt-range"},
                                                        {"--dt-range 0:1", "--dt-range"},
                                                        {"--dt-range 1e-3:20", "--dt-range"},
                                                        {"--dt-range 1e-9:1e-3", "--dt-range"},
                                                        {"--integrators rk9", "--integrators"},
                                                        {"--integrators verlet,verlet", "--integrators"},
                                                        {"--points 1", "--points"},
                                                        {"--points 101", "--points"},
                                                        {"--repeats 0", "--repeats"},
                                                        {"--duration -1", "--duration"},
                                                        {"--duration 1e300", "--dt-range"},
                                                        {"--threads 2000", "--threads"},
                                                        {"--set nosuch=1", "nosuch"},
                                                        {"--out " + out("afile"), "--out"},
                                                        {"--reference " + out("afile"), "--reference"}}) {
    SCOPED_TRACE(args);
    const auto b = psys("accuracy octagon " + args + (args.rfind("--out", 0) == 0 ? "" : " --out " + out("bad")));
    EXPECT_EQ(b.code, 2) << b.err;
    EXPECT_NE(b.err.find(option), std::string::npos) << b.err;
    EXPECT_EQ(b.err.find("euler:"), std::string::npos) << "ran before refusing: " << b.err;
    EXPECT_FALSE(fs::exists(out("bad")));
    EXPECT_EQ(read(dir_ / "stdout.txt"), "");
  }
}

// SIGINT and SIGTERM stop a run after a whole step: every output is complete up
// to that step, summary.json says so, and the exit code is 128 + the signal.
TEST_F(Cli, SignalsStopARunCleanly) {
  for (const int sig : {SIGINT, SIGTERM}) {
    const std::string o = out(sig == SIGINT ? "int" : "term");
    const std::string cmd = "exec " + std::string(PSYS_BINARY) +
                            " run gas --n 3000 --steps 100000000 --every 50 --out " + o + " 2> " + out("err.txt");
    const pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    // Wait until it is well into the run.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (lines(fs::path(o) / "energy.csv") < 200 && std::chrono::steady_clock::now() < deadline)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ASSERT_EQ(kill(pid, sig), 0);
    int status = 0;
    ASSERT_EQ(waitpid(pid, &status, 0), pid);
    ASSERT_TRUE(WIFEXITED(status)) << "killed instead of stopping: " << read(out("err.txt"));
    EXPECT_EQ(WEXITSTATUS(status), 128 + sig) << read(out("err.txt"));
    EXPECT_NE(read(out("err.txt")).find(sig == SIGINT ? "SIGINT" : "SIGTERM"), std::string::npos);
    const auto s = nlohmann::json::parse(read(fs::path(o) / "summary.json"));
    EXPECT_EQ(s["interrupted_by"], sig == SIGINT ? "SIGINT" : "SIGTERM");
    const std::int64_t steps = s["steps"];
    EXPECT_GT(steps, 100);
    EXPECT_EQ(s["blew_up"], false);
    // energy.csv: a row for every step up to the last (the loop writes one per step).
    std::ifstream in(fs::path(o) / "energy.csv");
    std::string line, last;
    std::size_t rows = 0;
    for (std::getline(in, line); std::getline(in, line); ++rows) last = line;
    EXPECT_EQ(std::int64_t(rows), steps + 1);
    EXPECT_EQ(last.substr(0, last.find(',')), std::to_string(steps));
    EXPECT_EQ(lines(fs::path(o) / "final.csv"), 1u + 3000u);
    EXPECT_EQ(lines(fs::path(o) / "trajectory.csv") % 3000u, 1u);  // header + whole frames
    // It left a checkpoint to continue from: 30 more steps append to the outputs.
    EXPECT_EQ(s["checkpoint"], o + "/checkpoint.bin");
    EXPECT_NE(read(out("err.txt")).find("continue with psys run --resume " + o + "/checkpoint.bin"), std::string::npos);
    const auto more = psys("run --resume " + o + "/checkpoint.bin --steps " + std::to_string(steps + 30));
    ASSERT_EQ(more.code, 0) << more.err;
    std::ifstream again(fs::path(o) / "energy.csv");
    rows = 0;
    for (std::getline(again, line); std::getline(again, line); ++rows) last = line;
    EXPECT_EQ(std::int64_t(rows), steps + 31);
    EXPECT_EQ(last.substr(0, last.find(',')), std::to_string(steps + 30));
  }
}

// The whole of a file, byte for byte.
std::string bytes_of(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// Starts `args` in the background; returns its pid.
pid_t spawn(const std::string& args, const std::string& err) {
  const std::string cmd = "exec " + std::string(PSYS_BINARY) + " " + args + " 2> " + err;
  const pid_t pid = fork();
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  return pid;
}

// SIGKILL at an arbitrary step: every output is whole rows, and a resume from the
// last checkpoint gives byte-identical outputs to a run never interrupted. The
// implicit step on gas has a warm start and reorders its arrays every 100
// steps: both must survive.
TEST_F(Cli, KilledRunResumesToTheSameOutputs) {
  const std::string run = "run gas --n 2000 --integrator implicit-euler --steps 3000 --every 250 -q --out ";
  ASSERT_EQ(psys(run + out("straight")).code, 0);
  for (const int kill_after_checkpoints : {1, 3}) {
    SCOPED_TRACE(kill_after_checkpoints);
    const fs::path o = out("killed" + std::to_string(kill_after_checkpoints));
    const pid_t pid = spawn(run + o.string() + " --checkpoint-every 200", out("err.txt"));
    ASSERT_GT(pid, 0);
    // Kill it once it has written some checkpoints, between two of them.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    std::string seen;
    int changes = 0;
    while (changes < kill_after_checkpoints && std::chrono::steady_clock::now() < deadline) {
      const std::string now = fs::exists(o / "checkpoint.bin") ? bytes_of(o / "checkpoint.bin") : "";
      if (!now.empty() && now != seen) ++changes, seen = now;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(37));
    ASSERT_EQ(kill(pid, SIGKILL), 0);
    int status = 0;
    ASSERT_EQ(waitpid(pid, &status, 0), pid);
    ASSERT_TRUE(WIFSIGNALED(status)) << "it finished before it was killed: make the run longer";
    EXPECT_FALSE(fs::exists(o / "final.csv"));
    // Whole rows only, even at the kill.
    for (const char* f : {"energy.csv", "trajectory.csv"}) {
      const std::string text = bytes_of(o / f);
      ASSERT_FALSE(text.empty()) << f;
      EXPECT_EQ(text.back(), '\n') << f << " ends inside a row";
    }
    const auto resumed = psys("run --resume " + (o / "checkpoint.bin").string());
    ASSERT_EQ(resumed.code, 0) << resumed.err;
    for (const char* f : {"final.csv", "energy.csv", "trajectory.csv"})
      EXPECT_TRUE(bytes_of(o / f) == bytes_of(fs::path(out("straight")) / f)) << f << " differs";
    const auto s = nlohmann::json::parse(read(o / "summary.json"));
    EXPECT_GT(s["resumed_from"]["step"].get<int>(), 0);
    EXPECT_EQ(s["steps"], 3000);
    EXPECT_EQ(s["reorders"], nlohmann::json::parse(read(fs::path(out("straight")) / "summary.json"))["reorders"]);
  }
}

// A resumed run continues the frames: the ParaView series and the PNG numbering
// (with the view box the first frame chose) come out as if never interrupted.
TEST_F(Cli, ResumedRunContinuesTheFrames) {
  const fs::path o = out("run");
  const std::string frames = " --vtk " + (o / "vtk").string() + " --render " + (o / "png").string() +
                             " --render-size 160x120 --frame-every 20 ";
  ASSERT_EQ(psys("run chain --steps 100 --checkpoint-every 50 -q --out " + o.string() + frames).code, 0);
  std::map<std::string, std::string> first;
  for (const auto& d : {o / "vtk", o / "png"})
    for (const auto& f : fs::directory_iterator(d)) first[f.path().string()] = bytes_of(f.path());
  ASSERT_EQ(first.size(), 2u * 6u + 1u);  // frames at 0, 20, .., 100 in both, and series.pvd
  // Frames 3, 4 and 5 (steps 60, 80, 100) come after the checkpoint at step 50:
  // removed, the resumed run must write them again, byte for byte.
  for (const char* f : {"vtk/frame_000003.vtp", "vtk/frame_000004.vtp", "vtk/frame_000005.vtp", "png/frame_000003.png",
                        "png/frame_000004.png", "png/frame_000005.png"})
    ASSERT_TRUE(fs::remove(o / f)) << f;
  fs::remove(o / "vtk" / "series.pvd");
  const auto r = psys("run --resume " + (o / "checkpoint.bin").string());
  ASSERT_EQ(r.code, 0) << r.err;
  for (const auto& [path, bytes] : first) EXPECT_TRUE(fs::exists(path) && bytes_of(path) == bytes) << path;
}

// The per-step times divide by the steps the run timed: a resumed run's own
// steps (not the checkpoint's before them), and a blown-up run's good steps plus
// the one that failed (its time is in the wall).
TEST_F(Cli, PerStepTimesCountTheStepsTheRunTimed) {
  const fs::path o = out("run");
  ASSERT_EQ(psys("run gas --n 3000 --steps 50 --checkpoint-every 25 -q --out " + o.string()).code, 0);
  ASSERT_EQ(psys("run --resume " + (o / "checkpoint.bin").string() + " --profile --out " + out("resumed")).code, 0);
  const auto s = nlohmann::json::parse(read(fs::path(out("resumed")) / "summary.json"));
  EXPECT_EQ(s["steps"], 50);
  EXPECT_EQ(s["profile"]["steps"], 25) << "the resumed run timed steps 26 to 50";
  EXPECT_NEAR(s["seconds_per_step"].get<double>(), s["wall_seconds"].get<double>() / 25, 1e-15);
  const auto& rep = s["profile"]["phases"]["force/repulsion"];
  EXPECT_EQ(rep["calls"], 25);
  EXPECT_NEAR(rep["per_step_seconds"].get<double>(), rep["seconds"].get<double>() / 25, 1e-15);
  const std::string table = read(dir_ / "stdout.txt");
  EXPECT_NE(table.find("25 steps"), std::string::npos) << table;

  const auto b = psys("run octagon --integrator euler --dt 0.02 --steps 100000 --profile --out " + out("blown"));
  ASSERT_EQ(b.code, 3) << b.err;
  const auto bs = nlohmann::json::parse(read(fs::path(out("blown")) / "summary.json"));
  const long good = bs["blow_up"]["last_good_step"];
  EXPECT_EQ(bs["profile"]["steps"], good + 1);
  EXPECT_NEAR(bs["seconds_per_step"].get<double>(), bs["wall_seconds"].get<double>() / double(good + 1), 1e-15);
}

// What a checkpoint can be instead of one: each is refused with its message and
// exit 2, before anything is written.
TEST_F(Cli, BadCheckpointsAreRefused) {
  const fs::path o = out("run");
  ASSERT_EQ(psys("run octagon --steps 300 --checkpoint-every 100 -q --out " + o.string()).code, 0);
  const std::string good = bytes_of(o / "checkpoint.bin");
  auto variant = [&](const std::string& name, const std::string& bytes) {
    const fs::path d = dir_ / name;
    fs::create_directories(d);
    fs::copy_file(o / "energy.csv", d / "energy.csv", fs::copy_options::overwrite_existing);
    std::ofstream(d / "checkpoint.bin", std::ios::binary) << bytes;
    return (d / "checkpoint.bin").string();
  };
  std::string flipped = good;
  flipped[good.size() / 3] = char(flipped[good.size() / 3] ^ 4);
  std::string versioned = good;
  versioned[8] = 9;
  const std::string changed_rows = variant("changed", good);
  {
    std::string e = bytes_of(o / "energy.csv");
    e[40] = e[40] == '1' ? '2' : '1';
    std::ofstream(fs::path(changed_rows).parent_path() / "energy.csv", std::ios::binary) << e;
  }
  const std::string no_rows = variant("norows", good);
  fs::remove(fs::path(no_rows).parent_path() / "energy.csv");
  const std::vector<BadRun> cases = {
      {"run --resume " + out("nosuch.bin"), {"nosuch.bin", "cannot read the checkpoint: no such file"}},
      {"run --resume " + variant("empty", ""), {"empty/checkpoint.bin", "not a psys checkpoint"}},
      {"run --resume " + variant("json", R"({"version": 1, "particles": []})"), {"not a psys checkpoint"}},
      {"run --resume " + variant("half", good.substr(0, good.size() / 2)), {"header", "truncated"}},
      {"run --resume " + variant("cut4", good.substr(0, good.size() - 4)), {"truncated"}},
      {"run --resume " + variant("flipped", flipped), {"checksum mismatch"}},
      {"run --resume " + variant("trailing", good + "xyz"), {"trailing data"}},
      {"run --resume " + variant("version", versioned),
       {"format version 9, this psys reads version " + std::to_string(psys::kCheckpointFormatVersion)}},
      {"run --resume " + changed_rows, {"energy.csv", "differ from the ones the checkpoint saw"}},
      {"run --resume " + no_rows, {"energy.csv", "cannot reopen"}},
      {"run octagon --resume " + (o / "checkpoint.bin").string(), {"SCENE", "cannot be changed when resuming"}},
      {"run --resume " + (o / "checkpoint.bin").string() + " --set gravity=1", {"--set", "cannot be changed"}},
      {"run --resume " + (o / "checkpoint.bin").string() + " --every 5", {"--every", "cannot be changed"}},
      {"run --resume " + (o / "checkpoint.bin").string() + " --n 30", {"--n", "cannot be changed"}},
      {"run --resume " + (o / "checkpoint.bin").string() + " --dt 0", {"--dt", "positive"}},
  };
  const std::string energy_before = bytes_of(o / "energy.csv");
  for (const auto& c : cases) {
    SCOPED_TRACE(c.args);
    const auto r = psys(c.args);
    EXPECT_EQ(r.code, 2) << r.err;
    for (const auto& e : c.expected) EXPECT_NE(r.err.find(e), std::string::npos) << "stderr: " << r.err;
  }
  // None of them touched the run's outputs, nor wrote any.
  EXPECT_EQ(bytes_of(o / "energy.csv"), energy_before);
  for (const char* name : {"empty", "half", "flipped", "changed", "version"})
    EXPECT_FALSE(fs::exists(dir_ / name / "final.csv")) << name;
}

// Every file below dir_ (recursively), to check that a refused command wrote nothing.
std::set<std::string> files_below(const fs::path& d) {
  std::set<std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(d)) {
    const std::string name = e.path().filename().string();
    if (name != "stdout.txt" && name != "stderr.txt") out.insert(e.path().string());
  }
  return out;
}

class CliHostile : public Cli {
 protected:
  // Each case: exit code 2, stderr holds every expected piece, nothing new in
  // dir_ (with_out: `--out dir_/out_bad` appended, so that a run that goes on
  // would write there) and nothing on stdout.
  void expect_refused(const std::vector<BadRun>& cases, bool with_out) {
    for (const auto& c : cases) {
      SCOPED_TRACE(c.args);
      const auto before = files_below(dir_);
      const auto r = psys(c.args + (with_out ? " --out " + out("out_bad") : ""));
      EXPECT_EQ(r.code, 2) << r.err;
      for (const auto& e : c.expected) EXPECT_NE(r.err.find(e), std::string::npos) << "stderr: " << r.err;
      EXPECT_EQ(files_below(dir_), before) << "something was written";
      EXPECT_EQ(read(dir_ / "stdout.txt"), "");
    }
  }
};

// Class: an empty value ('' or --option=) for any option that takes a value is
// bad input naming the option, never the option's default.
TEST_F(CliHostile, EmptyValuesAreRefusedNamingTheOption) {
  std::vector<BadRun> run_cases;
  for (const char* o : {"--dt",           "--steps",
                        "--duration",     "--threads",
                        "--integrator",   "--set",
                        "--every",        "--energy-every",
                        "--max-memory",   "--grain",
                        "--serial-below", "--reorder-every",
                        "--newton",       "--preconditioner",
                        "--external",     "--collisions",
                        "--area",         "--repulsion",
                        "--render-size",  "--frame-every",
                        "--fps",          "--checkpoint-every",
                        "--trace",        "--vtk",
                        "--render",       "--video"})
    run_cases.push_back({std::string("run octagon ") +
                             (o == std::string("--steps") || o == std::string("--duration") ? "" : "--steps 5 ") + o +
                             " ''",
                         {o, "empty value"}});
  run_cases.push_back({"run jelly --steps 5 --n ''", {"--n", "empty value"}});
  // --option= takes the next word as its value (CLI11), or finds none: refused either way.
  run_cases.push_back({"run octagon --dt= --steps 5", {"--dt"}});
  expect_refused(run_cases, true);
  // Where the option is the output itself, or the command has no --out to append.
  expect_refused({{"run octagon --steps 5 --out ''", {"--out", "empty value"}},
                  {"run octagon --steps 5 --out=", {"--out"}},
                  {"run --resume ''", {"--resume", "empty value"}},
                  {"run '' --steps 5", {"SCENE"}},
                  {"scene octagon -o ''", {"--output", "empty value"}},
                  {"scene jelly --n ''", {"--n", "empty value"}},
                  {"scene ''", {"NAME", "empty value"}},
                  {"scale jelly --n '' --steps 1 --out " + out("s.csv"), {"--n", "empty value"}},
                  {"scale jelly --n 100 --steps '' --out " + out("s.csv"), {"--steps", "empty value"}},
                  {"scale jelly --n 100 --steps 1 --threads '' --out " + out("s.csv"), {"--threads", "empty value"}},
                  {"scale jelly --n 100 --steps 1 --out ''", {"--out", "empty value"}},
                  {"stability octagon --duration '' --out " + out("st"), {"--duration", "empty value"}},
                  {"stability octagon --dt-range '' --out " + out("st"), {"--dt-range", "empty value"}},
                  {"stability octagon --out ''", {"--out", "empty value"}}},
                 false);
}

// Class: every numeric option has a range, checked before anything runs: NaN,
// infinities, negative values, values past the cap and values whose derived
// step count would overflow are refused naming the option.
TEST_F(CliHostile, NumbersOutsideTheirRangesAreRefused) {
  const std::string newton_range = "[1, " + std::to_string(psys::kMaxNewtonIterations) + "]";
  expect_refused({{"run octagon --steps 5 --threads 65537", {"--threads", "[0, 1024]"}},
                  {"run octagon --steps 5 --threads 1025", {"--threads", "[0, 1024]"}},
                  {"run octagon --steps 5 --threads 2147483647", {"--threads"}},
                  {"run octagon --duration 1e16", {"--duration", "10^12 steps"}},
                  {"run octagon --duration 1e300", {"--duration", "10^12 steps"}},
                  {"run octagon --duration 2000000000 --dt 1e-3", {"--duration", "10^12 steps"}},
                  {"run octagon --duration inf", {"--duration"}},
                  {"run octagon --duration nan", {"--duration"}},
                  {"run octagon --duration -1", {"--duration"}},
                  {"run octagon --steps 1000000000001", {"--steps", "10^12"}},
                  {"run octagon --steps 9223372036854775807", {"--steps", "10^12"}},
                  {"run octagon --steps 5 --every 1000000000001", {"--every", "10^12"}},
                  {"run octagon --steps 5 --energy-every -1", {"--energy-every"}},
                  {"run octagon --steps 5 --frame-every -3 --vtk " + out("v"), {"--frame-every"}},
                  {"run octagon --steps 5 --checkpoint-every 1000000000001", {"--checkpoint-every", "10^12"}},
                  {"run octagon --steps 5 --max-memory 1e300", {"--max-memory", "2^20"}},
                  {"run octagon --steps 5 --max-memory nan", {"--max-memory"}},
                  {"run octagon --steps 5 --max-memory inf", {"--max-memory"}},
                  {"run octagon --steps 5 --max-memory -1", {"--max-memory"}},
                  {"run octagon --steps 5 --newton 0", {"--newton", newton_range}},
                  {"run octagon --steps 5 --newton 1000000", {"--newton", newton_range}},
                  {"run octagon --steps 5 --grain 0", {"--grain"}},
                  {"run octagon --steps 5 --reorder-every -1", {"--reorder-every"}},
                  {"run octagon --steps 5 --fps 0 --render " + out("r"), {"--fps"}},
                  {"run octagon --steps 5 --dt inf", {"--dt"}},
                  {"run octagon --steps 5 --dt 1e300", {"time_step", "outside"}},
                  {"run jelly --steps 5 --n 2147483647", {"--n"}},
                  {"run jelly --steps 5 --n -4", {"--n"}}},
                 true);
  expect_refused({{"scale jelly --n 100 --steps 1 --threads 0,65537 --out " + out("s.csv"), {"--threads", "[0, 1024]"}},
                  {"scale jelly --n 100 --steps 1000000000001 --out " + out("s.csv"), {"--steps", "10^12"}},
                  {"scale jelly --n 100 --steps 1 --warmup 1000000000001 --out " + out("s.csv"), {"--warmup"}},
                  {"stability octagon --threads 65537 --out " + out("st"), {"--threads", "[0, 1024]"}},
                  {"stability octagon --duration nan --out " + out("st"), {"--duration"}},
                  {"scene jelly --n 2147483647 -o " + out("j.json"), {"--n"}}},
                 false);
}

// Class: a path that cannot be read as the input it is given as is refused with
// the real reason (exit 2), never as malformed JSON or an internal error; and
// nothing is read without a bound.
TEST_F(CliHostile, UnreadableInputsAreRefusedWithTheReason) {
  fs::create_directories(dir_ / "adir");
  const std::string adir = (dir_ / "adir").string();
  const std::string sock = (dir_ / "sock").string();
  {
    const int fd = ::socket(AF_UNIX, SOCK_STREAM, 0);
    ASSERT_GE(fd, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::snprintf(addr.sun_path, sizeof addr.sun_path, "%s", sock.c_str());
    ASSERT_EQ(::bind(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof addr), 0);
    ::close(fd);
  }
  const std::string plain = write("plain.txt", "x");
  std::vector<BadRun> cases = {
      {"run --resume " + adir, {adir, "is a directory"}},
      {"run " + adir + " --steps 5", {adir, "is a directory"}},
      {"run " + sock + " --steps 5", {sock, "not a regular file"}},
      {"run --resume " + sock, {sock, "not a regular file"}},
      {"stability " + adir, {adir, "is a directory"}},
      {"run " + plain + "/scene.json --steps 5", {"scene.json", "no such file"}},
      // Unbounded streams that cannot be a scene or a checkpoint: refused at their
      // first bytes (test_cli_failures.cpp reads valid starts to the limit).
      {"run /dev/zero --steps 10 --max-memory 0.01", {"/dev/zero", "not a scene file"}},
      {"run --resume /dev/zero --max-memory 0.01", {"/dev/zero", "not a psys checkpoint", "PSYSCKPT"}},
      // A regular file past the limit is refused from its size, before it is read.
      {"run " + write("big.json", std::string(6'000'000, ' ')) + " --steps 5 --max-memory 0.01",
       {"big.json", "scene file needs about 2 times that", "--max-memory"}},
  };
  if (::geteuid() != 0) {  // root reads anything
    const std::string secret = write("secret.json", R"({"version": 1, "particles": [{"x": [0, 0]}]})");
    fs::permissions(secret, fs::perms::none);
    cases.push_back({"run " + secret + " --steps 5", {"secret.json", "permission denied"}});
    cases.push_back({"run --resume " + secret, {"secret.json", "permission denied"}});
  }
  expect_refused(cases, true);
}

// A pipe with a writer is a scene file (or a checkpoint) like any other, read to
// its end; a pipe that gives more than the limit is refused.
TEST_F(CliHostile, PipesAreReadToTheirEndWithinTheLimit) {
  const std::string scene = write("s.json", R"({"version": 1, "particles": [{"x": [0, 0]}, {"x": [0.5, 0]}],
     "springs": [{"i": 0, "j": 1, "rest": 0.4}]})");
  auto bash = [&](const std::string& line) {
    const std::string cmd = "bash -c '" + line + "' > " + out("stdout.txt") + " 2> " + out("stderr.txt");
    const int status = std::system(cmd.c_str());
    return Result{WIFEXITED(status) ? WEXITSTATUS(status) : -1, read(dir_ / "stderr.txt")};
  };
  const std::string psys_bin = PSYS_BINARY;
  auto r = bash(psys_bin + " run <(cat " + scene + ") --steps 20 --checkpoint-every 10 --out " + out("p"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(read(dir_ / "p" / "summary.json"))["steps"], 20);
  ASSERT_EQ(psys("run " + scene + " --steps 20 --out " + out("f")).code, 0);
  EXPECT_EQ(read(dir_ / "p" / "final.csv"), read(dir_ / "f" / "final.csv"));
  r = bash(psys_bin + " run --resume <(cat " + out("p") + "/checkpoint.bin) --steps 30 --out " + out("q"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(read(dir_ / "q" / "summary.json"))["steps"], 30);
  // JSON that goes on without ending ({"a":[0,0,0,...): read to the limit, then refused.
  r = bash(psys_bin + " run <(printf \"{\\x22a\\x22:[\"; yes 0, | head -c 8000000) --steps 5 --max-memory 0.01 --out " +
           out("z"));
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("without ending"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "z"));
  // A '{' and then what JSON never has: refused at that byte, not read on.
  r = bash(psys_bin + " run <(printf \"{\"; head -c 8000000 /dev/zero) --steps 5 --max-memory 0.01 --out " + out("z"));
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("is not JSON at byte 1 (\"\\x00\")"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir_ / "z"));
}

// Class: a key given twice in any object of a scene file is refused, naming the
// element and the key (the parser's own cases are in test_scene_json.cpp).
TEST_F(CliHostile, DuplicateKeysInASceneFileAreRefused) {
  expect_refused(
      {{"run " + write("px.json", R"({"version": 1, "particles": [{"x": [0, 0]}, {"x": [1, 0], "x": [2, 0]}]})"),
        {"px.json", "particles[1].x", "duplicate key"}},
       {"run " + write("name.json", R"({"version": 1, "name": "a", "particles": [{"x": [0, 0]}], "name": "b"})"),
        {"name.json", "name", "duplicate key \"name\""}},
       {"run " + write("par.json", R"({"version": 1, "parameters": {"time_step": 0.01, "time_step": 0.02},
           "particles": [{"x": [0, 0]}]})"),
        {"par.json", "parameters.time_step", "duplicate key"}},
       {"run " + write("tog.json", R"({"version": 1, "toggles": {"area": true, "area": true},
           "particles": [{"x": [0, 0]}]})"),
        {"tog.json", "toggles.area", "duplicate key"}}},
      true);
}

// psys scene -o: a path that cannot take the file (a directory, under a file,
// in a directory that does not exist) is refused before anything is written,
// and leaves no temporary file (found by the command-line fuzzer).
TEST_F(CliHostile, SceneOutputPathsAreRefusedUpFront) {
  fs::create_directories(dir_ / "adir");
  write("afile", "x");
  expect_refused({{"scene octagon -o " + out("adir"), {"--output", "is a directory"}},
                  {"scene octagon -o " + out("adir") + "/", {"--output", "is a directory"}},
                  {"scene octagon -o " + out("afile") + "/sub.json", {"--output", "afile is not a directory"}},
                  {"scene octagon -o " + out("nosuch") + "/x.json", {"--output", "nosuch does not exist"}}},
                 false);
  ASSERT_EQ(psys("scene octagon -o " + out("adir") + "/x.json").code, 0);
  EXPECT_TRUE(fs::is_regular_file(dir_ / "adir" / "x.json"));
}

// The final energy printed is the last state's, with or without outputs.
TEST_F(Cli, PrintedFinalEnergyIsTheLastStates) {
  auto printed = [](const std::string& err) {
    const auto p = err.find("energy ");
    EXPECT_NE(p, std::string::npos) << err;
    std::istringstream in(err.substr(p + 7));
    double e0 = 0, e1 = 0;
    std::string arrow;
    in >> e0 >> arrow >> e1;
    EXPECT_EQ(arrow, "->") << err;
    return std::pair{e0, e1};
  };
  const auto [a0, a1] = printed(psys("run single --steps 3000").err);
  const auto [b0, b1] = printed(psys("run single --steps 3000 --out " + out("o")).err);
  const auto [c0, c1] = printed(psys("run single --steps 3000 --energy-every 0 --out " + out("p")).err);
  const auto summary = nlohmann::json::parse(read(dir_ / "o" / "summary.json"));
  const double final_total = summary["final_energy"]["total"].get<double>();
  EXPECT_NE(a0, a1);  // single's energy changes over the run: the figure shows whether it was measured
  EXPECT_EQ(a0, b0);
  EXPECT_EQ(a1, b1);
  EXPECT_EQ(a1, c1);
  EXPECT_NEAR(a1, final_total, 1e-5 * std::abs(final_total) + 1e-9);
}

// The progress line (cli/progress.hpp): on a terminal, psys run, scale and
// stability redraw one line on stderr and erase it before the closing line;
// with -q, or with stderr not a terminal, nothing of it appears.
// PSYS_PROGRESS_INTERVAL=0 redraws at every clock reading, so that even a short
// run draws the line.
class CliProgress : public Cli {
 protected:
  static constexpr const char* kErase = "\r\x1b[K";
  struct Pty {
    pid_t pid = -1;
    int master = -1;
  };
  // Starts `args` with stderr on a new pseudo-terminal (80 columns wide; stdout
  // into dir_/stdout.txt).
  Pty start(const std::string& args, const std::string& env = "PSYS_PROGRESS_INTERVAL=0") const {
    int master = -1, slave = -1;
    winsize ws{};
    ws.ws_row = 24;
    ws.ws_col = 200;
    if (::openpty(&master, &slave, nullptr, nullptr, &ws) != 0) return {};
    const std::string cmd = "exec env " + env + " " + std::string(PSYS_BINARY) + " " + args + " > " +
                            (dir_ / "stdout.txt").string() + " < /dev/null";
    const pid_t pid = fork();
    if (pid == 0) {
      ::setsid();
      ::ioctl(slave, TIOCSCTTY, 0);
      ::dup2(slave, STDERR_FILENO);
      ::close(master);
      ::close(slave);
      execl("/bin/sh", "sh", "-c", cmd.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    ::close(slave);
    return {pid, master};
  }
  // Reads the terminal until `until` appears (empty: until the program has
  // closed it) or 60 s have passed; appends to `text`.
  static void read_pty(const Pty& p, std::string& text, const std::string& until = "") {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    char buf[4096];
    while (std::chrono::steady_clock::now() < deadline) {
      if (!until.empty() && text.find(until) != std::string::npos) return;
      pollfd fd{p.master, POLLIN, 0};
      if (::poll(&fd, 1, 100) <= 0) continue;
      const ssize_t n = ::read(p.master, buf, sizeof buf);
      if (n <= 0) return;  // EIO: every writer has closed the terminal
      text.append(buf, std::size_t(n));
    }
  }
  static int finish(const Pty& p, std::string& text) {
    read_pty(p, text);
    ::close(p.master);
    int status = 0;
    ::waitpid(p.pid, &status, 0);
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
  Result on_pty(const std::string& args, const std::string& env = "PSYS_PROGRESS_INTERVAL=0") const {
    const Pty p = start(args, env);
    EXPECT_GE(p.pid, 0);
    std::string text;
    const int code = finish(p, text);
    return {code, text};
  }
  // `line` (a closing line) is printed once, on a line of its own: right after
  // the erase sequence that removed the progress line, and no progress after it.
  static void expect_erased_before(const std::string& text, const std::string& line, const std::string& progress) {
    const auto at = text.find(line);
    ASSERT_NE(at, std::string::npos) << text;
    ASSERT_GE(at, std::strlen(kErase)) << text;
    EXPECT_EQ(text.substr(at - std::strlen(kErase), std::strlen(kErase)), kErase) << text;
    EXPECT_EQ(text.find(progress, at), std::string::npos) << "progress after the closing line: " << text;
  }
};

TEST_F(CliProgress, RunShowsAndErasesAProgressLineOnATerminal) {
  const auto r = on_pty("run octagon --steps 300000");
  ASSERT_EQ(r.code, 0) << r.err;
  // The line: steps done / total, simulated time, rate and ETA.
  const auto line = r.err.find("/300000 (");
  ASSERT_NE(line, std::string::npos) << r.err;
  EXPECT_NE(r.err.find("\rstep "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(", t = ", line), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(" steps/s", line), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(", ETA ", line), std::string::npos) << r.err;
  expect_erased_before(r.err, "octagon: 300000 steps of", "/300000 (");
  // Not a line wider than the terminal (it could not be erased): 200 columns.
  std::size_t longest = 0;
  for (std::size_t b = 0, e; b < r.err.size(); b = e + 1) {
    e = std::min(r.err.find('\r', b), r.err.size());
    longest = std::max(longest, e - b);
  }
  EXPECT_LT(longest, 200u + 3u);
}

TEST_F(CliProgress, NothingWithQuietOrWhenStderrIsNotATerminal) {
  const auto quiet = on_pty("run octagon --steps 300000 -q");
  ASSERT_EQ(quiet.code, 0) << quiet.err;
  EXPECT_EQ(quiet.err, "");
  for (const std::string& args : {"scale gas --n 100 --steps 30 --threads 1 -q --out " + out("s.csv"),
                                  "stability octagon --integrators verlet --dt-range 1e-3:0.5 --duration 0.2 "
                                  "--ratio 1.2 -q --out " +
                                      out("st")}) {
    const auto q = on_pty(args);
    ASSERT_EQ(q.code, 0) << args << "\n" << q.err;
    EXPECT_EQ(q.err, "") << args;
  }
  // stderr a pipe: the closing line, and nothing of the progress line.
  const std::string cmd = "PSYS_PROGRESS_INTERVAL=0 " + std::string(PSYS_BINARY) +
                          " run octagon --steps 300000 2>&1 > " + out("stdout.txt") + " | cat > " + out("piped.txt");
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  const std::string piped = read(out("piped.txt"));
  EXPECT_EQ(piped.rfind("octagon: 300000 steps of", 0), 0u) << piped;
  EXPECT_EQ(piped.find("/300000"), std::string::npos) << piped;
  EXPECT_EQ(piped.find('\x1b'), std::string::npos) << piped;
  EXPECT_EQ(piped.find('\r'), std::string::npos) << piped;
  // The same for a file (Cli::psys redirects stderr to one).
  const auto file = psys("run octagon --steps 300000");
  EXPECT_EQ(file.err.find("/300000"), std::string::npos) << file.err;
  EXPECT_EQ(file.err.find('\x1b'), std::string::npos) << file.err;
}

TEST_F(CliProgress, ScaleShowsTheRunAndItsSteps) {
  const auto r = on_pty("scale gas --n 100,200 --steps 30 --threads 1 --out " + out("s.csv"));
  ASSERT_EQ(r.code, 0) << r.err;
  // The phase (which run of how many, size, threads, integrator), then the steps
  // of that run (2 warm-up + 30 timed).
  EXPECT_NE(r.err.find("\r[1/2] gas n=100 threads=1 symplectic-euler: step "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("\r[2/2] gas n=200 threads=1 symplectic-euler: step "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("/32 ("), std::string::npos) << r.err;
  // Each run's result on a clean line of its own, once it is done.
  expect_erased_before(r.err, "[1/2] gas n=100 threads=1 symplectic-euler ... ",
                       "[1/2] gas n=100 threads=1 symplectic-euler: step");
  expect_erased_before(r.err, "[2/2] gas n=200 threads=1 symplectic-euler ... ", ": step ");
  EXPECT_NE(r.err.find("wrote " + out("s.csv")), std::string::npos) << r.err;
}

TEST_F(CliProgress, StabilityShowsTheIntegratorAndTheRun) {
  const auto r = on_pty(
      "stability octagon --integrators euler,verlet --dt-range 1e-3:0.5 --duration 0.2 "
      "--ratio 1.2 --out " +
      out("st"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("\reuler (1/2), run 1/"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("\rverlet (2/2), run "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("\renergy at the shared step: verlet, run "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(", h = 0.5 s: step "), std::string::npos) << r.err;
  // Each integrator's steps tried, on a clean line when it is done.
  expect_erased_before(r.err, "euler: 0.5", "euler (1/2)");
  expect_erased_before(r.err, "verlet: 0.5", "verlet (2/2)");
  // The last progress line is erased too, and the table is on stdout.
  EXPECT_EQ(r.err.substr(r.err.size() - std::strlen(kErase)), kErase) << r.err;
  EXPECT_NE(read(dir_ / "stdout.txt").find("largest stable"), std::string::npos);
}

// SIGINT: psys run stops after the step and prints why on a clean line; psys
// scale (which a signal kills) erases the line before it dies.
TEST_F(CliProgress, SignalsEraseTheLine) {
  {
    const Pty p = start("run gas --n 3000 --steps 100000000", "PSYS_PROGRESS_INTERVAL=0.05");
    ASSERT_GE(p.pid, 0);
    std::string text;
    read_pty(p, text, "/100000000 (");
    ASSERT_NE(text.find("/100000000 ("), std::string::npos) << text;
    ASSERT_EQ(kill(p.pid, SIGINT), 0);
    EXPECT_EQ(finish(p, text), 130) << text;
    expect_erased_before(text, "psys: stopped by SIGINT after step", "/100000000 (");
  }
  {
    const Pty p =
        start("scale gas --n 3000 --steps 1000000000 --threads 1 --out " + out("s.csv"), "PSYS_PROGRESS_INTERVAL=0.05");
    ASSERT_GE(p.pid, 0);
    std::string text;
    read_pty(p, text, "/1000000002 (");
    ASSERT_NE(text.find("/1000000002 ("), std::string::npos) << text;
    ASSERT_EQ(kill(p.pid, SIGINT), 0);
    EXPECT_EQ(finish(p, text), 128 + SIGINT) << text;  // killed by it
    ASSERT_GE(text.size(), std::strlen(kErase));
    EXPECT_EQ(text.substr(text.size() - std::strlen(kErase)), kErase) << text;
  }
}

// Every file below `d` with its bytes: a refused command must leave all of them as
// they were, not only add none.
std::map<std::string, std::string> contents_below(const fs::path& d) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(d))
    if (e.is_regular_file()) {
      const std::string name = e.path().filename().string();
      if (name != "stdout.txt" && name != "stderr.txt") out[e.path().string()] = bytes_of(e.path());
    }
  return out;
}

// Class: output paths that cannot work, seen before the run, are exit 2 up front
// (nothing written, no temporary left beside them), for every command that writes.
TEST_F(CliHostile, UnusableOutputPathsAreRefusedUpFront) {
  fs::create_directories(dir_ / "adir");
  fs::create_directories(dir_ / "final_is_dir" / "final.csv");
  fs::create_directories(dir_ / "summary_is_dir" / "summary.json");
  fs::create_directories(dir_ / "vtk_pvd_is_dir" / "series.pvd");
  fs::create_directories(dir_ / "stab" / "stability.csv");
  fs::create_directories(dir_ / "clip.mp4");
  write("afile", "x");
  const std::string adir = out("adir"), afile = out("afile");
  expect_refused(
      {{"scene octagon -o " + adir, {"--output", "is a directory"}},
       {"scene octagon -o " + out("nosuch/x.json"), {"--output", "does not exist"}},
       {"scene octagon -o " + afile + "/x.json", {"--output", "is not a directory"}},
       {"run octagon --steps 5 --out " + afile, {"--out", "not a directory"}},
       {"run octagon --steps 5 --out " + afile + "/sub", {"--out", "is not a directory"}},
       {"run octagon --steps 5 --out " + out("final_is_dir"), {"--out", "final.csv", "is a directory"}},
       {"run octagon --steps 5 --out " + out("summary_is_dir"), {"--out", "summary.json"}},
       {"run octagon --steps 5 --vtk " + afile, {"--vtk", "not a directory"}},
       {"run octagon --steps 5 --vtk " + out("vtk_pvd_is_dir"), {"--vtk", "series.pvd"}},
       {"run octagon --steps 5 --render " + afile + "/png", {"--render", "is not a directory"}},
       {"run octagon --steps 5 --render " + out("png") + " --video " + out("clip.mp4"), {"--video", "is a directory"}},
       {"run octagon --steps 5 --trace " + adir, {"--trace", "is a directory"}},
       {"run octagon --steps 5 --trace " + afile + "/t.json", {"--trace", "is not a directory"}},
       {"scale jelly --n 100 --steps 1 --out " + adir, {"--out", "is a directory"}},
       {"scale jelly --n 100 --steps 1 --out " + afile + "/s.csv", {"--out", "is not a directory"}},
       {"stability octagon --out " + out("stab"), {"--out", "stability.csv"}},
       {"stability octagon --out " + afile, {"--out", "not a directory"}}},
      false);
  // No temporary beside the directory (it was EXISTING_DIR.tmp.PID before).
  for (const auto& f : files_below(dir_)) EXPECT_EQ(f.find(".tmp"), std::string::npos) << f;
}

// Class: an output path that cannot be created or replaced (/proc, /sys, a name
// longer than the file system takes, a read-only or immutable directory) is found
// by probing it before anything runs: exit 2 naming the option, nothing written,
// no temporary left, whichever command and output it is.
TEST_F(CliHostile, UnwritableOutputPathsAreProbedBeforeRunning) {
  const std::string o = " --out " + out("o"), frames = " --render " + out("png");
  const std::string long_name = out(std::string(300, 'n'));
  const std::string long_file = long_name + ".json";
  ASSERT_EQ(psys("run octagon --steps 20 --checkpoint-every 10 -q --out " + out("run")).code, 0);
  const std::string ck = out("run/checkpoint.bin");
  std::vector<BadRun> cases = {
      {"run octagon --steps 3 --trace /proc/t.json" + o + frames, {"--trace", "/proc/t.json", "cannot be written"}},
      {"run octagon --steps 3 --trace /sys/t.json" + o + frames, {"--trace", "/sys/t.json", "cannot be written"}},
      {"run octagon --steps 3 --trace " + long_file + o, {"--trace", "File name too long"}},
      {"run octagon --steps 3 --trace /proc/sub/t.json" + o, {"--trace", "cannot be written"}},
      {"run octagon --steps 3 --out /proc/o", {"--out", "/proc/o", "cannot be written"}},
      {"run octagon --steps 3 --out " + long_name, {"--out", "File name too long"}},
      {"run octagon --steps 3 --out " + long_name + "/sub", {"--out", "File name too long"}},
      {"run octagon --steps 3 --vtk /proc/v" + o, {"--vtk", "cannot be written"}},
      {"run octagon --steps 3 --render /proc/r" + o, {"--render", "cannot be written"}},
      {"run octagon --steps 3 --render " + out("png") + " --video /proc/v.mp4" + o, {"--video", "cannot be written"}},
      {"run --resume " + ck + " --steps 30 --trace /proc/t.json", {"--trace", "cannot be written"}},
      {"run --resume " + ck + " --out /proc/zz", {"--out", "/proc/zz", "cannot be written"}},
      {"scale gas --n 100 --steps 1 --out /proc/x.csv", {"--out", "cannot be written"}},
      {"scale gas --n 100 --steps 1 --out " + long_name + ".csv", {"--out", "File name too long"}},
      {"stability octagon --out /proc/x", {"--out", "cannot be written"}},
      {"stability octagon --out /sys/x", {"--out", "cannot be written"}},
      {"stability octagon --out " + long_name, {"--out", "File name too long"}},
      {"scene octagon -o /proc/x.json", {"--output", "cannot be written"}},
      {"scene octagon -o " + long_file, {"--output", "File name too long"}},
  };
  // psys view checks its paths before it opens a window (no display needed to refuse).
  if (psys("--help").code == 0 && read(dir_ / "stdout.txt").find("not in this build") == std::string::npos) {
    cases.push_back(
        {"view octagon --exit-after-seconds 1 --screenshot /proc/x.png", {"--screenshot", "cannot be written"}});
    cases.push_back({"view octagon --exit-after-seconds 1 --out /proc/x", {"--out", "cannot be written"}});
  }
  const auto before = contents_below(dir_);
  expect_refused(cases, false);
  EXPECT_TRUE(contents_below(dir_) == before) << "a refused command changed a file";
  for (const auto& f : files_below(dir_)) EXPECT_EQ(f.find(".tmp"), std::string::npos) << f;
}

// chattr +i: immutable even for root (chmod is not, and the tests may run as root).
// Cleared again when the test ends, whatever happened, so that TearDown can remove it.
class Immutable {
 public:
  explicit Immutable(const fs::path& p) : path_(p) {
    ok_ = std::system(("chattr +i " + p.string() + " 2>/dev/null").c_str()) == 0;
  }
  ~Immutable() {
    if (ok_) (void)std::system(("chattr -i " + path_.string()).c_str());
  }
  bool ok() const { return ok_; }

 private:
  fs::path path_;
  bool ok_ = false;
};

// Class: outputs in a directory (or a file) that cannot be changed, among them an
// earlier run's --out, are refused before the run: nothing of either run mixed.
TEST_F(CliHostile, ImmutableOutputsAreProbedBeforeRunning) {
  ASSERT_EQ(psys("run octagon --steps 3 --every 1 --checkpoint-every 1 -q --out " + out("imm4")).code, 0);
  ASSERT_EQ(psys("run octagon --steps 3 --every 1 -q --out " + out("immfile")).code, 0);
  fs::create_directories(dir_ / "imm");
  write("imm/old.txt", "x");
  const Immutable imm4(dir_ / "imm4"), imm(dir_ / "imm"), energy(dir_ / "immfile" / "energy.csv");
  if (!imm4.ok() || !imm.ok() || !energy.ok()) GTEST_SKIP() << "chattr +i does not work here";
  const auto before = contents_below(dir_);
  expect_refused(
      {{"run chain --steps 50 --every 1 --out " + out("imm4"), {"--out", "imm4", "cannot be written"}},
       {"run chain --steps 50 --every 1 --checkpoint-every 10 --out " + out("imm4"), {"--out", "cannot be written"}},
       {"run chain --steps 50 --out " + out("immfile"), {"--out", "energy.csv", "cannot be written"}},
       {"run octagon --steps 3 --render " + out("imm") + " --out " + out("ro1"), {"--render", "cannot be written"}},
       {"run octagon --steps 3 --vtk " + out("imm") + "/v --out " + out("ro1"), {"--vtk", "cannot be written"}},
       {"run octagon --steps 3 --trace " + out("imm") + "/t.json --out " + out("ro1"),
        {"--trace", "cannot be written"}},
       {"run octagon --steps 3 --trace " + out("imm") + "/old.txt --out " + out("ro1"),
        {"--trace", "cannot be written"}},
       {"run --resume " + out("imm4") + "/checkpoint.bin --steps 5", {"cannot be written"}},
       {"scale gas --n 100 --steps 1 --out " + out("imm") + "/x.csv", {"--out", "cannot be written"}},
       {"stability octagon --out " + out("imm"), {"--out", "cannot be written"}},
       {"stability octagon --out " + out("imm") + "/s", {"--out", "cannot be written"}},
       {"scene octagon -o " + out("imm") + "/x.json", {"--output", "cannot be written"}}},
      false);
  EXPECT_TRUE(contents_below(dir_) == before) << "a refused command changed a file";
}

// Class: no output replaces an input or another output: a file output is not the
// scene file, the checkpoint, another file output, nor in or equal to an output
// directory; no two output directories are one (paths compared canonically).
TEST_F(CliHostile, OutputsNeverReplaceInputsOrEachOther) {
  ASSERT_EQ(psys("run octagon --steps 5 -q --out " + out("o")).code, 0);
  ASSERT_EQ(psys("run octagon --steps 5 -q --vtk " + out("vv") + " --render " + out("r3")).code, 0);
  ASSERT_EQ(psys("run octagon --steps 20 --checkpoint-every 10 -q --out " + out("ck")).code, 0);
  ASSERT_EQ(psys("scene octagon -o " + out("in.json")).code, 0);
  fs::create_directories(dir_ / "s");
  fs::copy_file(dir_ / "in.json", dir_ / "s" / "energy.csv");  // a scene file where a run would write energy.csv
  const std::string run = "run octagon --steps 5 ";
  const auto before = contents_below(dir_);
  expect_refused({{run + "--out " + out("o") + " --trace " + out("o/summary.json"), {"--trace", "--out"}},
                  {run + "--out " + out("o") + " --trace " + out("o/energy.csv"), {"--trace", "--out"}},
                  {run + "--out " + out("o") + " --trace " + out("o/new.json"), {"--trace", "--out"}},
                  {run + "--out " + out("o") + " --trace " + out("o") + "/../o/./summary.json", {"--trace", "--out"}},
                  {run + "--vtk " + out("vv") + " --trace " + out("vv/series.pvd"), {"--trace", "--vtk"}},
                  {run + "--render " + out("r3") + " --trace " + out("r3/frame_000000.png"), {"--trace", "--render"}},
                  {run + "--render " + out("r3") + " --video " + out("r3/clip.mp4"), {"--video", "--render"}},
                  {run + "--out " + out("o2") + " --trace " + out("o2"), {"--trace", "--out"}},
                  {run + "--render " + out("rr") + " --trace " + out("rr"), {"--trace", "--render"}},
                  {run + "--render " + out("rr") + " --video " + out("t.mp4") + " --trace " + out("t.mp4"),
                   {"--video", "--trace"}},
                  {run + "--out " + out("o") + " --vtk " + out("o"), {"--vtk", "--out"}},
                  {run + "--out " + out("o3") + " --render " + out("o3") + "/", {"--render", "--out"}},
                  {"run " + out("in.json") + " --steps 5 --trace " + out("in.json"), {"--trace", "SCENE"}},
                  {"run " + out("s/energy.csv") + " --steps 5 --out " + out("s"), {"--out", "SCENE", "energy.csv"}},
                  {"run --resume " + out("ck/checkpoint.bin") + " --steps 30 --trace " + out("ck/checkpoint.bin"),
                   {"--trace", "--resume"}},
                  {"run --resume " + out("ck/checkpoint.bin") + " --steps 30 --trace " + out("ck/t.json"), {"--trace"}},
                  {"stability " + out("s/energy.csv") + " --out " + out("s"), {"--out", "SCENE"}}},
                 false);
  EXPECT_TRUE(contents_below(dir_) == before) << "a refused command changed a file";
  // Beside the directories, and in other ones, is fine.
  EXPECT_EQ(psys(run + "-q --out " + out("o") + " --trace " + out("t.json") + " --vtk " + out("o/vtk")).code, 0);
}

// Class: a scene written to something psys cannot replace, or to a standard output
// that takes no bytes, is an error, never exit 0.
TEST_F(CliHostile, SceneWriteErrorsAreReported) {
  const fs::path fifo = dir_ / "fifo";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  expect_refused({{"scene octagon -o " + fifo.string(), {"--output", "not a regular file"}}}, false);
  EXPECT_TRUE(fs::is_fifo(fifo));
  const std::string err = (dir_ / "closed.err").string();
  const int status = std::system((std::string(PSYS_BINARY) + " scene octagon >&- 2> " + err).c_str());
  EXPECT_EQ(WIFEXITED(status) ? WEXITSTATUS(status) : -1, 1);
  EXPECT_NE(read(err).find("standard output"), std::string::npos) << read(err);
}

// An output that fails while running (here: checkpoint.bin's and final.csv's
// temporaries are directories, made by the shell that psys replaces, so they have
// its pid) is the run's output error: exit 1, named on stderr and in summary.json,
// the first one rather than a later one's "internal error".
TEST_F(Cli, OutputErrorsWhileRunningAreReportedFirst) {
  const fs::path o = out("o");
  fs::create_directories(o);
  const std::string cmd = "mkdir " + (o / "checkpoint.bin.tmp.$$").string() + " " + (o / "final.csv.tmp.$$").string() +
                          " && exec " + PSYS_BINARY + " run chain --steps 50 --checkpoint-every 10 -q --out " +
                          o.string() + " 2> " + out("err.txt");
  const int status = std::system(("sh -c '" + cmd + "'").c_str());
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 1);
  const std::string err = read(out("err.txt"));
  EXPECT_NE(err.find("an output could not be written"), std::string::npos) << err;
  EXPECT_NE(err.find("checkpoint.bin"), std::string::npos) << err;
  EXPECT_EQ(err.find("internal error"), std::string::npos) << err;
  const auto summary = nlohmann::json::parse(read(o / "summary.json"));
  EXPECT_NE(summary["output_error"].get<std::string>().find("checkpoint.bin"), std::string::npos) << summary;
}

// Class: a resume that is refused has changed nothing (every check runs before
// any file is touched), including a --steps / --duration that ends before the
// checkpoint.
TEST_F(CliHostile, RefusedResumesChangeNothing) {
  const fs::path o = out("run");
  ASSERT_EQ(psys("run chain --steps 200 --every 20 --checkpoint-every 100 -q --vtk " + (o / "vtk").string() +
                 " --frame-every 50 --out " + o.string())
                .code,
            0);
  const std::string ck = (o / "checkpoint.bin").string();
  auto refused = [&](const std::string& args, const std::vector<std::string>& expected, const fs::path& removed) {
    SCOPED_TRACE(args);
    const std::string kept = removed.empty() ? "" : bytes_of(removed);
    if (!removed.empty()) fs::remove(removed);
    const auto before = contents_below(dir_);
    const auto r = psys(args);
    EXPECT_EQ(r.code, 2) << r.err;
    for (const auto& e : expected) EXPECT_NE(r.err.find(e), std::string::npos) << "stderr: " << r.err;
    EXPECT_TRUE(contents_below(dir_) == before) << "a refused resume changed a file";
    if (!removed.empty()) std::ofstream(removed, std::ios::binary) << kept;
  };
  refused("run --resume " + ck, {"trajectory.csv", "cannot reopen"}, o / "trajectory.csv");
  refused("run --resume " + ck, {"energy.csv", "cannot reopen"}, o / "energy.csv");
  refused("run --resume " + ck, {"ParaView frame 1", "missing"}, o / "vtk" / "frame_000001.vtp");
  refused("run --resume " + ck + " --steps 99", {"--steps", "before the checkpoint's step 100"}, {});
  refused("run --resume " + ck + " --duration 0.05", {"--duration", "before the checkpoint's step 100"}, {});
  fs::create_directories(dir_ / "elsewhere" / "final.csv");
  refused("run --resume " + ck + " --out " + out("elsewhere"), {"--out", "final.csv"}, {});
  // The outputs are still whole: the resume goes through once nothing is missing.
  const auto r = psys("run --resume " + ck + " -q");
  EXPECT_EQ(r.code, 0) << r.err;
}

// Class: a checkpoint forged past its checksum (plan and application data edited,
// CRC recomputed) is checked as strictly as a scene file: refused, exit 2,
// nothing changed.
TEST_F(CliHostile, ForgedCheckpointPlansAreRefused) {
  const fs::path o = out("run");
  ASSERT_EQ(psys("run octagon --steps 300 --every 50 --checkpoint-every 100 -q --out " + o.string()).code, 0);
  const std::string good = bytes_of(o / "checkpoint.bin");
  const psys::Checkpoint original = psys::decode_checkpoint(good, "checkpoint.bin");
  ASSERT_EQ(original.state.steps, 200);
  using Edit = void (*)(nlohmann::json&);
  const std::vector<std::tuple<std::string, Edit, std::string>> cases = {
      {"every0", [](nlohmann::json& a) { a["outputs"]["every"] = 0; }, "trajectory stream"},
      {"every_neg", [](nlohmann::json& a) { a["outputs"]["every"] = -4; }, "outputs.every"},
      {"energy_every", [](nlohmann::json& a) { a["outputs"]["energy_every"] = -1; }, "outputs.energy_every"},
      {"checkpoint_every", [](nlohmann::json& a) { a["outputs"]["checkpoint_every"] = -3; }, "checkpoint_every"},
      {"frame_every", [](nlohmann::json& a) { a["outputs"]["frame_every"] = 0; }, "outputs.frame_every"},
      {"fps", [](nlohmann::json& a) { a["outputs"]["fps"] = 100000; }, "outputs.fps"},
      {"size",
       [](nlohmann::json& a) {
         a["outputs"]["render_size"] = {0, 0};
       },
       "render_size"},
      {"view",
       [](nlohmann::json& a) {
         a["outputs"]["view"] = {1.0, 1.0, 0.0, 0.0};
       },
       "outputs.view"},
      {"steps_neg", [](nlohmann::json& a) { a["steps"] = -5; }, "steps = -5"},
      {"steps_huge", [](nlohmann::json& a) { a["steps"] = std::int64_t(1) << 60; }, "outside [0, 10^12]"},
      {"beyond_end", [](nlohmann::json& a) { a["steps"] = 150; }, "beyond the end"},
      {"energy_step", [](nlohmann::json& a) { a["energy"]["last_step"] = 1000000; }, "energy.last_step"},
      {"frames", [](nlohmann::json& a) { a["frames"]["count"] = -1; }, "frames.count"},
      {"vtk_times", [](nlohmann::json& a) { a["frames"]["vtk_times"] = {0.0}; }, "vtk_times"},
      {"relative", [](nlohmann::json& a) { a["outputs"]["vtk"] = "rel/dir"; }, "absolute"},
  };
  for (const auto& [name, edit, expected] : cases) {
    SCOPED_TRACE(name);
    const fs::path d = dir_ / name;
    fs::copy(o, d, fs::copy_options::recursive);
    psys::Checkpoint c = original;
    nlohmann::json app = nlohmann::json::parse(c.application);
    edit(app);
    c.application = app.dump();
    std::ofstream(d / "checkpoint.bin", std::ios::binary | std::ios::trunc) << psys::encode_checkpoint(c);
    const auto before = contents_below(d);
    const auto r = psys("run --resume " + (d / "checkpoint.bin").string());
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_NE(r.err.find("not a psys run checkpoint"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(expected), std::string::npos) << r.err;
    EXPECT_TRUE(contents_below(d) == before) << "a refused resume changed a file";
  }
  // The unedited checkpoint, encoded the same way, is taken: the edits are what is refused.
  const fs::path d = dir_ / "unedited";
  fs::copy(o, d, fs::copy_options::recursive);
  std::ofstream(d / "checkpoint.bin", std::ios::binary | std::ios::trunc) << psys::encode_checkpoint(original);
  EXPECT_EQ(psys("run --resume " + (d / "checkpoint.bin").string() + " -q").code, 0);
}

// Class: the checkpoint's own values past its checksum (options, clock, counters,
// ids, the neighbour list's build positions) are checked as strictly as the
// command line: refused, exit 2, the field named, nothing changed.
TEST_F(CliHostile, ForgedCheckpointStatesAreRefused) {
  const std::string newton_range = "[1, " + std::to_string(psys::kMaxNewtonIterations) + "]";
  const fs::path o = out("run");
  ASSERT_EQ(psys("run octagon --steps 300 --every 50 --checkpoint-every 100 -q --out " + o.string()).code, 0);
  const psys::Checkpoint original = psys::decode_checkpoint(bytes_of(o / "checkpoint.bin"), "checkpoint.bin");
  const std::size_t n = original.scene.particles.x.size();
  ASSERT_GE(n, 4u);
  using Edit = void (*)(psys::Checkpoint&);
  const std::vector<std::tuple<std::string, Edit, std::string>> cases = {
      {"newton_huge",
       [](psys::Checkpoint& c) {
         c.options.implicit.newton_iterations = 1000000;
         c.options.implicit.newton_tolerance = 0;
       },
       "options.newton_iterations: must be 0 (auto) or in " + newton_range},
      {"newton_above",
       [](psys::Checkpoint& c) { c.options.implicit.newton_iterations = psys::kMaxNewtonIterations + 1; },
       "got " + std::to_string(psys::kMaxNewtonIterations + 1)},
      {"newton_tolerance", [](psys::Checkpoint& c) { c.options.implicit.newton_tolerance = -1e-300; },
       "options.newton_tolerance"},
      {"reorder_every", [](psys::Checkpoint& c) { c.options.reorder_every = -1; }, "options.reorder_every"},
      {"time", [](psys::Checkpoint& c) { c.state.time = 1e308; }, "state.time: 1e+308"},
      {"clock", [](psys::Checkpoint& c) { c.state.time = c.state.clock_base = 1e308; }, "state.clock_base"},
      {"reorders", [](psys::Checkpoint& c) { c.state.reorders = -3; }, "state.reorders"},
      {"unconverged", [](psys::Checkpoint& c) { c.state.solver.unconverged_steps = -7; },
       "state.solver.unconverged_steps"},
      {"cg_iterations", [](psys::Checkpoint& c) { c.state.solver.cg_iterations = -1; }, "state.solver.cg_iterations"},
      {"solver_steps", [](psys::Checkpoint& c) { c.state.solver.steps = -3; }, "state.solver.steps"},
      {"ids",
       [](psys::Checkpoint& c) {
         const psys::Index last = c.scene.particles.size() - 1;
         c.scene.particles.id[0] = c.scene.particles.id[1] = c.scene.particles.id[2] = last;
         c.scene.particles.id[3] = -5;
       },
       "particles[1].id"},
      {"list_nan",
       [](psys::Checkpoint& c) {
         c.state.neighbour_list_x = c.scene.particles.x;
         c.state.neighbour_list_x[1].x() = NAN;
       },
       "neighbour_list[1]: position not finite"},
      {"list_count", [](psys::Checkpoint& c) { c.state.neighbour_list_x.assign(2, psys::Vec2(0, 0)); },
       "2 entries for"},
      {"escaped", [](psys::Checkpoint& c) { c.scene.params.escape_radius = 1e-6; }, "escape_radius 1e-06"},
  };
  for (const auto& [name, edit, expected] : cases) {
    SCOPED_TRACE(name);
    const fs::path d = dir_ / name;
    fs::copy(o, d, fs::copy_options::recursive);
    psys::Checkpoint c = original;
    edit(c);
    std::ofstream(d / "checkpoint.bin", std::ios::binary | std::ios::trunc) << psys::encode_checkpoint(c);
    const auto before = contents_below(d);
    const auto r = psys("run --resume " + (d / "checkpoint.bin").string());
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_NE(r.err.find("checkpoint.bin"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(expected), std::string::npos) << r.err;
    EXPECT_TRUE(contents_below(d) == before) << "a refused resume changed a file";
  }
}

// Class: a checkpoint whose neighbour list was built from positions packed too
// densely is refused up front (exit 2, before any output is reopened), as a scene
// packed that densely is, not a blow-up at the first step.
TEST_F(CliHostile, AForgedDenseNeighbourListIsRefusedUpFront) {
  const fs::path o = out("gas");
  ASSERT_EQ(psys("run gas --n 5000 --steps 4 --checkpoint-every 2 -q --out " + o.string()).code, 0);
  psys::Checkpoint c = psys::decode_checkpoint(bytes_of(o / "checkpoint.bin"), "checkpoint.bin");
  ASSERT_FALSE(c.state.neighbour_list_x.empty());
  c.state.neighbour_list_x.assign(c.state.neighbour_list_x.size(), psys::Vec2(0, 0));
  std::ofstream(o / "checkpoint.bin", std::ios::binary | std::ios::trunc) << psys::encode_checkpoint(c);
  const auto before = contents_below(o);
  const auto r = psys("run --resume " + (o / "checkpoint.bin").string() + " --steps 8");
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("checkpoint.bin: neighbour_list: repulsion:"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("packed so densely"), std::string::npos) << r.err;
  EXPECT_TRUE(contents_below(o) == before) << "a refused resume changed a file";
  EXPECT_FALSE(fs::exists(o / "last_good.bin"));
}

// Class: command-line values of every command in the same ranges as psys run's,
// refused with exit 2 and a message naming the option (and the value as written).
TEST_F(CliHostile, EveryCommandRefusesWhatPsysRunRefuses) {
  expect_refused({{"stability octagon --dt-range 20:1000 --out " + out("st"), {"--dt-range", "10 s"}},
                  {"stability octagon --dt-range 1e-3:10.5 --out " + out("st"), {"--dt-range", "10.5"}},
                  {"stability octagon --plot-dt 11 --out " + out("st"), {"--plot-dt", "(0, 10]"}},
                  {"stability octagon --ratio 1.0000000001 --out " + out("st"), {"--ratio", "(1 + 1e-9, 2]"}},
                  {"stability octagon --ratio 1 --out " + out("st"), {"--ratio"}},
                  {"stability octagon --duration 1e300 --out " + out("st"), {"--duration", "10^8"}},
                  {"scene --list --n 30", {"--list", "takes no NAME"}},
                  {"scene --list -o " + out("list.txt") + " octagon", {"--list"}},
                  {"scene", {"NAME", "preset name is required"}},
                  {"bogus", {"unknown subcommand 'bogus'"}},
                  {"run octagon --steps 99999999999999999999 --out " + out("o"),
                   {"--steps: must be in [0, 10^12], got 99999999999999999999"}},
                  {"run octagon --steps 5 --set time_step=10.000001 --out " + out("o"),
                   {"time step 10.000001 s is outside [1e-9, 10] s"}},
                  {"run octagon --steps 5 --set escape_radius=0.1 --out " + out("o"),
                   {"preset octagon", "].x: |x| = ", "escape_radius 0.1"}},
                  {"run octagon --steps 5 --set escape_radius=1e-300 --out " + out("o"), {"escape_radius 1e-300"}},
                  {"run gas --n 6000 --steps 1 --set repulsion_radius=1e100 --out " + out("o"),
                   {"within repulsion_radius 1e+100 of one another"}},
                  {"run gas --n 6000 --steps 1 --set repulsion_radius=1e300 --out " + out("o"),
                   {"parameters.repulsion_radius", "overflows when squared"}},
                  {"scene jelly --n 40 --list", {"--list", "takes no NAME"}},
                  {"run octagon --steps 5 --set particle_mass=1e-320 --out " + out("o"),
                   {"--set: particle_mass: 1e-320 is too small"}}},
                 false);
  const std::string planes = write("planes.json", R"({"version": 1, "particles": [{"x": [0, 0]}],
     "planes": [{"a": 1e-320, "b": 0, "c": 1}]})");
  const std::string mass = write("mass.json", R"({"version": 1, "particles": [{"x": [0, 0]}, {"x": [0.2, 0.5],
     "mass": 1e-320}]})");
  expect_refused({{"run " + planes + " --steps 1", {"planes.json: planes[0]: (a, b) = (1e-320, 0) is too small"}},
                  {"run " + mass + " --steps 1", {"mass.json: particles[1].mass: mass 1e-320 is too small"}}},
                 true);
}

// Class: --max-memory bounds the whole run, parsing included. A scene of many
// small elements parses to about 16 times its text; it is refused before it is
// parsed when that does not fit, whatever the file's size alone would say.
TEST_F(CliHostile, TheMemoryLimitHoldsWhileParsing) {
  std::string text = R"({"version": 1, "particles": [{"x": [0, 0]}, {"x": [1, 0]}], "springs": [)";
  for (int k = 0; k < 100000; ++k) text += std::string(k ? "," : "") + R"({"i":0,"j":1})";
  text += "]}";
  const std::string scene = write("springs.json", text);  // 1.4 MB: 22 MB to parse
  expect_refused({{"run " + scene + " --steps 1 --max-memory 0.01", {"springs.json", "needs about", "--max-memory"}},
                  {"run " + scene + " --steps 1 --max-memory 0.001", {"springs.json", "2 times", "--max-memory"}}},
                 true);
  const auto r = psys("run " + scene + " --steps 1 -q --max-memory 0.05 --out " + out("fits"));
  EXPECT_EQ(r.code, 0) << r.err;
}

// ---------------------------------------------------------------------------
// The options as `psys SUB --help` lists them and as docs/cli.md's tables do.

using psys::kAmgIterationCost;
using psys::kAmgIterationsGuess;
using psys::kAmgRefreshCost;
using psys::kAmgSetupCost;
using psys::kAutoProbeEvery;
using psys::ParameterInfo;
using psys::Parameters;
using psys::PresetInfo;

// One option of a help text: its names ("-q", "--quiet"; a positional's
// "SCENE"), its type (TEXT, INT, UINT, FLOAT; empty for a flag), its default
// (after '=') and whether it is required.
struct HelpOption {
  std::vector<std::string> names;
  std::string type;
  std::optional<std::string> def;
  bool required = false;
  std::string help;  // the description
  bool named(const std::string& n) const { return std::find(names.begin(), names.end(), n) != names.end(); }
  // The name messages give it: the first long name, else the first.
  std::string name() const {
    for (const auto& n : names)
      if (n.rfind("--", 0) == 0) return n;
    return names.front();
  }
};

std::vector<HelpOption> help_options(const std::string& help) {
  std::vector<HelpOption> out;
  std::vector<std::string> lines;
  for (std::stringstream in(help); std::getline(in, lines.emplace_back());) {
  }
  for (std::size_t k = 0; k < lines.size(); ++k) {
    const std::string& line = lines[k];
    // "  --steps INT Excludes: --duration" / "  -q,--quiet   No progress ...": two spaces, then the names.
    if (line.size() < 3 || line.compare(0, 2, "  ") != 0 || line[2] == ' ') continue;
    const std::size_t gap = line.find("  ", 2);
    const std::string head = line.substr(2, gap == std::string::npos ? std::string::npos : gap - 2);
    HelpOption o;
    std::stringstream words(head);
    std::string names;
    words >> names;
    for (std::stringstream ns(names); std::getline(ns, o.names.emplace_back(), ',');) {
    }
    o.names.pop_back();
    for (std::string w; words >> w;) {
      if (w == "Excludes:") break;
      if (w == "REQUIRED") o.required = true;
      for (const char* t : {"TEXT", "INT", "UINT", "FLOAT"})
        if (w == t || w.rfind(std::string(t) + "=", 0) == 0) {
          o.type = t;
          if (w.size() > std::string(t).size()) o.def = w.substr(std::string(t).size() + 1);
        }
    }
    if (gap != std::string::npos) {
      o.help = line.substr(line.find_first_not_of(' ', gap));
    } else if (k + 1 < lines.size()) {
      const std::string& next = lines[k + 1];
      o.help = next.substr(std::min(next.find_first_not_of(' '), next.size()));
    }
    if (!o.named("--help")) out.push_back(o);
  }
  return out;
}

// A row of one of docs/cli.md's option tables: the names in its first cell (the
// first word of each `code` span that is an option or a positional), its default
// and range cells (backticks removed).
struct DocRow {
  std::vector<std::string> names;
  std::string meaning, def, range;
};

std::string strip_backticks(std::string s) {
  s.erase(std::remove(s.begin(), s.end(), '`'), s.end());
  return s;
}

// The table under "## `psys SUB` options".
std::vector<DocRow> doc_table(const std::string& sub) {
  std::ifstream in(fs::path(PSYS_SOURCE_DIR) / "docs" / "cli.md");
  const std::string heading = "## `psys " + sub + "` options";
  std::vector<DocRow> rows;
  bool in_section = false;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("## ", 0) == 0) in_section = line == heading;
    if (!in_section || line.rfind("| ", 0) != 0 || line.rfind("| option", 0) == 0 || line.rfind("| ---", 0) == 0)
      continue;
    std::vector<std::string> cells;  // split at '|' not escaped as "\|"
    std::string cell;
    for (std::size_t i = 1; i < line.size(); ++i) {
      if (line[i] == '|' && line[i - 1] != '\\') {
        cells.push_back(
            cell.substr(cell.find_first_not_of(' ') == std::string::npos ? 0 : cell.find_first_not_of(' ')));
        while (!cells.back().empty() && cells.back().back() == ' ') cells.back().pop_back();
        cell.clear();
      } else {
        cell += line[i];
      }
    }
    if (cells.size() != 4) {
      ADD_FAILURE() << "docs/cli.md: a row of " << heading << " without 4 cells: " << line;
      continue;
    }
    DocRow r{{}, cells[1], strip_backticks(cells[2]), strip_backticks(cells[3])};
    for (std::size_t b = cells[0].find('`'); b != std::string::npos; b = cells[0].find('`', b + 1)) {
      const std::size_t e = cells[0].find('`', b + 1);
      const std::string code = cells[0].substr(b + 1, e - b - 1), word = code.substr(0, code.find(' '));
      if (!word.empty() && (word[0] == '-' || std::all_of(word.begin(), word.end(), ::isupper)))
        r.names.push_back(word);
      b = e;
    }
    rows.push_back(r);
  }
  EXPECT_FALSE(rows.empty()) << "docs/cli.md has no table under " << heading;
  return rows;
}

// The row naming `name`, and the part of a cell that is its own: "4096, 16384"
// is --grain's and --serial-below's; a cell that does not split into one part
// per name is every name's. "as for `psys run`" is psys run's row.
const DocRow* doc_row(const std::vector<DocRow>& rows, const std::string& name) {
  for (const DocRow& r : rows)
    if (std::find(r.names.begin(), r.names.end(), name) != r.names.end()) return &r;
  return nullptr;
}
std::string own_part(const DocRow& r, const std::string& name, const std::string& cell) {
  std::vector<std::string> parts;
  for (std::size_t at = 0;;) {
    const std::size_t comma = cell.find(", ", at);
    parts.push_back(cell.substr(at, comma == std::string::npos ? std::string::npos : comma - at));
    if (comma == std::string::npos) break;
    at = comma + 2;
  }
  if (parts.size() != r.names.size()) return cell;
  return parts[std::size_t(std::find(r.names.begin(), r.names.end(), name) - r.names.begin())];
}

const std::vector<std::string> kSubcommands = {"run", "scale", "stability", "accuracy", "view", "scene"};

class CliDocs : public CliHostile {
 protected:
  // `psys SUB --help`'s options; view's are empty in a build without the viewer.
  std::vector<HelpOption> options_of(const std::string& sub) {
    const auto r = psys(sub + " --help");
    EXPECT_EQ(r.code, 0) << r.err;
    return help_options(read(dir_ / "stdout.txt"));
  }
  bool viewer_built() {
    return psys("view --help").code == 0 && read(dir_ / "stdout.txt").find("--size") != std::string::npos;
  }
  // Runs psys with dir_ as the working directory: an output left at its default
  // (out/scale-jelly.csv, ...) lands there too, where files_below sees it.
  Result psys_here(const std::string& args) const { return psys_in(dir_, args); }
  Result psys_in(const fs::path& cwd, const std::string& args) const {
    const fs::path err = dir_ / "stderr.txt";
    const std::string cmd = "cd " + cwd.string() + " && " + std::string(PSYS_BINARY) + " " + args + " > " +
                            (dir_ / "stdout.txt").string() + " 2> " + err.string();
    const int status = std::system(cmd.c_str());
    return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, read(err)};
  }
  // What a subcommand needs before the option under test, and a flag it has.
  static std::string base_of(const std::string& sub) {
    if (sub == "run") return "run octagon";
    if (sub == "scale") return "scale jelly --n 100";  // --n is required
    if (sub == "scene") return "scene jelly";
    return sub + " octagon";  // stability, accuracy, view
  }
  static std::string flag_of(const std::string& sub) {
    if (sub == "scene") return "--list";
    if (sub == "view") return "--paused";
    return "-q";
  }
  // The one line of a refusal: exit 2, nothing written below dir_, nothing on
  // stdout, and a line "psys: error: OPTION: ..." that names the option once.
  std::string expect_refusal_naming(const std::string& args, const std::string& option) {
    SCOPED_TRACE(args);
    const auto before = files_below(dir_);
    const auto r = psys_here(args);
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_EQ(files_below(dir_), before) << "something was written";
    EXPECT_EQ(read(dir_ / "stdout.txt"), "");
    const std::string prefix = "psys: error: " + option + ": ";
    EXPECT_EQ(r.err.rfind(prefix, 0), 0u) << r.err;
    if (r.err.rfind(prefix, 0) != 0) return r.err;
    const std::string rest = r.err.substr(prefix.size());
    for (std::size_t at = rest.find(option); at != std::string::npos; at = rest.find(option, at + 1)) {
      const char after = at + option.size() < rest.size() ? rest[at + option.size()] : ' ';
      EXPECT_FALSE(std::isalnum(static_cast<unsigned char>(after)) || after == '-')
          << "names " << option << " twice: " << r.err;
    }
    return rest;
  }
};

// Class: every option that takes a value, of every subcommand, refuses an empty
// value (`--opt=`, `--opt ''`), a missing one (last on the line) and the next
// option taken as its value (`--out= -q`, `--dt --steps 5`), naming the option,
// with nothing written.
TEST_F(CliDocs, EveryValueOptionRefusesAnEmptyOrMissingValue) {
  int checked = 0;
  for (const std::string& sub : kSubcommands) {
    if (sub == "view" && !viewer_built()) continue;
    for (const HelpOption& o : options_of(sub)) {
      if (o.type.empty() || o.names.front()[0] != '-') continue;  // a flag, a positional
      const std::string name = o.name(), base = base_of(sub), flag = flag_of(sub);
      for (const std::string& given : o.names) {
        const bool long_form = given.rfind("--", 0) == 0;
        if (long_form) {
          EXPECT_NE(expect_refusal_naming(base + " " + given + "= " + flag, name).find("empty value"),
                    std::string::npos);
          EXPECT_NE(expect_refusal_naming(base + " " + given + "=", name).find("empty value"), std::string::npos);
        }
        EXPECT_NE(expect_refusal_naming(base + " " + given + " ''", name).find("empty value"), std::string::npos);
        EXPECT_NE(expect_refusal_naming(base + " " + given, name).find("missing value"), std::string::npos);
        const std::string next = expect_refusal_naming(base + " " + given + " " + flag + " x", name);
        EXPECT_NE(next.find("missing value: the next word, " + flag + ", is an option"), std::string::npos) << next;
      }
      ++checked;
    }
  }
  EXPECT_GE(checked, 50);  // run alone has 34
  // The cases users met: the next option taken as --out's or --dt's value.
  for (const char* args : {"run octagon --steps 5 --out= --profile", "run octagon --out= --steps 5"})
    expect_refusal_naming(args, "--out");
  expect_refusal_naming("run octagon --dt= --steps 5", "--dt");
  expect_refusal_naming("run octagon --dt --steps 5", "--dt");
  // A value after '=' may begin with '-'; a negative number is a value.
  EXPECT_NE(expect_refusal_naming("run octagon --steps 1 --set=-x=1", "--set").find("-x: unknown parameter"),
            std::string::npos);
  EXPECT_NE(expect_refusal_naming("run octagon --threads -1", "--threads").find("[0, 1024]"), std::string::npos);
}

// Class: every integer option, of every subcommand, takes a whole number in
// decimal within its range, and refuses anything else naming the option and its
// range: past 64 bits, past 32 bits (where the range ends below), negative, not
// a whole number.
TEST_F(CliDocs, IntegerOptionsRefuseValuesOutsideTheirRangeSayingIt) {
  int checked = 0;
  for (const std::string& sub : kSubcommands) {
    if (sub == "view" && !viewer_built()) continue;
    for (const HelpOption& o : options_of(sub)) {
      if (o.type != "INT" && o.type != "UINT") continue;
      const std::string name = o.name(), base = base_of(sub);
      // The range, as the refusal of a word states it: "[a, b]" (then what its bounds mean).
      const std::string words = expect_refusal_naming(base + " " + name + " abc", name);
      const std::string lead = "expected a whole number in [";
      ASSERT_EQ(words.rfind(lead, 0), 0u) << words;
      const std::string range = words.substr(lead.size() - 1, words.find(']') - lead.size() + 2);
      const std::int64_t lo = std::stoll(range.substr(1));
      EXPECT_GE(lo, 0) << name;  // so that -1 is outside every range below
      std::vector<std::string> bad = {
          "99999999999999999999", "-99999999999999999999", "-1", "1.5", "1e3", "0x10", "12abc", "+"};
      const std::string past = range.substr(range.find(", ") + 2);
      if (past.find('^') == std::string::npos && std::stoll(past) < 2147483648LL) bad.push_back("2147483648");
      // One past each bound: values the option's variable holds, which its
      // subcommand's plan refuses (the parser checks only what the variable holds).
      if (lo > 0) bad.push_back(std::to_string(lo - 1));
      if (past.find('^') == std::string::npos) bad.push_back(std::to_string(std::stoll(past) + 1));
      for (const std::string& v : bad) {
        const std::string m = expect_refusal_naming(base + " " + name + " " + v, name);
        EXPECT_NE(m.find(range), std::string::npos) << sub << " " << name << " " << v << ": " << m;
      }
      ++checked;
    }
  }
  EXPECT_GE(checked, 20);
  // The documented cases, word for word.
  EXPECT_EQ(expect_refusal_naming("run octagon --steps 5 --reorder-every 2147483648", "--reorder-every"),
            "must be in [0, 2^31 - 1] (0: never), got 2147483648\n");
  EXPECT_EQ(expect_refusal_naming("run jelly --n 3 --steps 1", "--n"), "must be in [4, 20000000], got 3\n");
  EXPECT_EQ(expect_refusal_naming("run octagon --steps 1.5", "--steps"),
            "expected a whole number in [0, 10^12], got \"1.5\"\n");
  EXPECT_EQ(expect_refusal_naming("run octagon --steps 5 --grain -1", "--grain"), "must be in [1, 2^30], got -1\n");
  EXPECT_EQ(expect_refusal_naming("run octagon --dt abc", "--dt"), "expected a number, got \"abc\"\n");
  // Lists of integers (psys scale) say their range too.
  for (const char* v : {"-1", "2000", "99999999999999999999"})
    EXPECT_NE(expect_refusal_naming(std::string("scale jelly --n 100 --threads ") + v, "--threads").find("[0, 1024]"),
              std::string::npos);
  for (const char* v : {"3", "100,3e7", "99999999999999999999"})
    EXPECT_NE(expect_refusal_naming(std::string("scale jelly --n ") + v, "--n").find("[4, 20000000]"),
              std::string::npos);
  // A fixed-size preset given --n says which presets take one, naming --n once.
  EXPECT_NE(expect_refusal_naming("run octagon --n 100 --steps 1", "--n").find("jelly, gas, bodies"),
            std::string::npos);
  // Decimal: 010 is ten steps (CLI11 alone would read octal 8), +5 five.
  ASSERT_EQ(psys_here("run octagon --steps 010 -q --out o").code, 0);
  EXPECT_EQ(nlohmann::json::parse(read(dir_ / "o" / "summary.json"))["steps"], 10);
  ASSERT_EQ(psys_here("run octagon --steps +5 -q --out p").code, 0);
  EXPECT_EQ(nlohmann::json::parse(read(dir_ / "p" / "summary.json"))["steps"], 5);
}

// docs/cli.md's option tables are the help's: every option `psys SUB --help`
// lists is in SUB's table and every option of the table is in the help, with
// the same default (a flag's is "off", a required option's "required"), and
// every integer option's documented range is the one the program refuses
// values outside of.
TEST_F(CliDocs, DocsTablesListTheHelpsOptionsDefaultsAndRanges) {
  const std::vector<DocRow> run_rows = doc_table("run");
  for (const std::string& sub : kSubcommands) {
    SCOPED_TRACE(sub);
    if (sub == "view" && !viewer_built()) continue;
    const std::vector<HelpOption> help = options_of(sub);
    const std::vector<DocRow> rows = doc_table(sub);
    ASSERT_GE(help.size(), 4u);
    for (const HelpOption& o : help) {
      const std::string name = o.name();
      const DocRow* row = nullptr;
      std::string doc_name;
      for (const std::string& n : o.names)
        if ((row = doc_row(rows, n))) {
          doc_name = n;
          break;
        }
      ASSERT_NE(row, nullptr) << name << " (psys " << sub << " --help) is not in docs/cli.md's table";
      // "as for `psys run`": psys run's row says.
      const bool as_run = row->def == "as for psys run";
      const DocRow* own = as_run ? doc_row(run_rows, doc_name) : row;
      ASSERT_NE(own, nullptr) << name << ": as for psys run, but psys run's table does not have it";
      const std::string def = own_part(*own, doc_name, own->def);
      if (o.type.empty()) {
        EXPECT_EQ(def, "off") << name << " is a flag";
      } else if (o.required) {
        EXPECT_EQ(def.rfind("required", 0), 0u) << name << ": required, docs say " << def;
      } else if (o.def) {
        EXPECT_TRUE(def == *o.def || def.rfind(*o.def + " ", 0) == 0)
            << name << ": help says the default is " << *o.def << ", docs/cli.md " << def;
      }
      if (o.type == "INT" || o.type == "UINT") {
        const auto r = psys_here(base_of(sub) + " " + name + " abc");
        const std::size_t a = r.err.find('['), b = r.err.find(']');
        ASSERT_TRUE(a != std::string::npos && b != std::string::npos) << r.err;
        const std::string range = r.err.substr(a, b - a + 1);
        EXPECT_NE(own->range.find(range), std::string::npos)
            << name << ": the program's range is " << range << ", docs/cli.md says " << own->range;
      }
    }
    for (const DocRow& r : rows)
      for (const std::string& n : r.names) {
        const bool in_help = std::any_of(help.begin(), help.end(), [&](const HelpOption& o) { return o.named(n); });
        EXPECT_TRUE(in_help) << n << " is in docs/cli.md's table of psys " << sub << " but not in its --help";
      }
  }
}

// The help and the docs say how --preconditioner auto chooses with the numbers
// the solver uses (psys/implicit.hpp); every --n says which presets it sizes,
// from the presets table.
TEST_F(CliDocs, HelpTextsSayWhatTheCodeDoes) {
  auto num = [](double v) {
    std::ostringstream s;
    s << v;
    return s.str();
  };
  const std::string cost = num(kAmgRefreshCost) + " + " + num(kAmgIterationCost) + " k";
  std::string rule;
  for (const std::string sub : {"run", "scale", "view"}) {
    if (sub == "view" && !viewer_built()) continue;
    for (const HelpOption& o : options_of(sub))
      if (o.named("--preconditioner")) {
        const std::size_t at = o.help.find("(auto: ");
        ASSERT_NE(at, std::string::npos) << o.help;
        const std::string text = o.help.substr(at + 7, o.help.size() - at - 8);
        if (rule.empty()) rule = text;
        EXPECT_EQ(text, rule) << sub;
      }
  }
  for (const std::string& piece : std::vector<std::string>{
           cost, "(" + num(kAmgIterationsGuess) + " before its first solve)", num(kAmgSetupCost) + " more",
           "every " + std::to_string(kAutoProbeEvery) + " to " + std::to_string(4 * kAutoProbeEvery) + " solves",
           "twice that cost"})
    EXPECT_NE(rule.find(piece), std::string::npos) << piece << " in: " << rule;
  const auto run_table = doc_table("run");  // doc_row points into it
  const DocRow* row = doc_row(run_table, "--preconditioner");
  ASSERT_NE(row, nullptr);
  EXPECT_NE(strip_backticks(row->meaning).find(rule), std::string::npos)
      << "docs/cli.md's --preconditioner is not the help's:\n"
      << row->meaning << "\n"
      << rule;
  const std::string implicit = read(fs::path(PSYS_SOURCE_DIR) / "docs" / "implicit.md");
  std::string flat;  // the paragraphs as one line
  for (char c : implicit) flat += c == '\n' ? ' ' : c;
  for (std::size_t at; (at = flat.find("  ")) != std::string::npos;) flat.erase(at, 1);
  for (const std::string& piece : std::vector<std::string>{
           "costs about " + cost, num(kAmgSetupCost) + " more with repulsion pairs",
           "taken as " + num(kAmgIterationsGuess), "every " + std::to_string(kAutoProbeEvery) + " solves",
           "every " + std::to_string(kAutoProbeEvery) + " to " + std::to_string(4 * kAutoProbeEvery) + " solves",
           "capped at twice that cost"})
    EXPECT_NE(flat.find(piece), std::string::npos) << "docs/implicit.md does not say: " << piece;

  std::vector<std::string> sized, fixed;
  for (const PresetInfo& p : psys::presets()) (p.sized ? sized : fixed).emplace_back(p.name);
  ASSERT_FALSE(sized.empty());
  for (const std::string sub : {"run", "scene", "stability", "view"}) {
    if (sub == "view" && !viewer_built()) continue;
    for (const HelpOption& o : options_of(sub))
      if (o.named("--n")) {
        for (const auto& n : sized) EXPECT_NE(o.help.find(n), std::string::npos) << sub << ": " << o.help;
        for (const auto& n : fixed) EXPECT_EQ(o.help.find(n), std::string::npos) << sub << ": " << o.help;
      }
  }
}

// --help-integrators lists the integrators table's rows in its order, and
// docs/cli.md's table of integrators is that list, row for row.
TEST_F(CliDocs, HelpIntegratorsIsTheDocsTable) {
  ASSERT_EQ(psys("run --help-integrators").code, 0);
  std::vector<std::string> listed;
  {
    std::istringstream out(read(dir_ / "stdout.txt"));
    std::string line;
    std::getline(out, line);  // the heading
    while (std::getline(out, line)) listed.push_back(line);
  }
  ASSERT_EQ(listed.size(), psys::integrators().size());
  for (std::size_t k = 0; k < listed.size(); ++k)
    EXPECT_EQ(listed[k].rfind("  " + std::string(psys::integrators()[k].name) + ": ", 0), 0u) << listed[k];
  std::vector<std::string> documented;
  std::ifstream in(fs::path(PSYS_SOURCE_DIR) / "docs" / "cli.md");
  bool in_section = false;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("## ", 0) == 0) in_section = line == "## Integrators";
    if (!in_section || line.rfind("| `", 0) != 0) continue;
    std::vector<std::string> cells;
    std::string cell;
    for (std::size_t i = 1; i < line.size(); ++i)
      if (line[i] == '|') {
        cell.erase(0, cell.find_first_not_of(' '));
        while (!cell.empty() && cell.back() == ' ') cell.pop_back();
        cells.push_back(strip_backticks(cell));
        cell.clear();
      } else {
        cell += line[i];
      }
    // | name | method | order | explicit / implicit | symplectic | force evaluations a step | what it is |
    ASSERT_EQ(cells.size(), 7u) << line;
    documented.push_back("  " + cells[0] + ": " + cells[1] + ", order " + cells[2] + ", " + cells[3] +
                         (cells[4] == "yes" ? ", symplectic" : "") + ", " + cells[5] + " force evaluation" +
                         (cells[5] == "1" ? "" : "s") + " a step: " + cells[6]);
  }
  EXPECT_EQ(documented, listed);
}

// --help-parameters lists every parameter of the engine's table, each with the
// unit and default docs/scene-format.md's table gives it (and that table lists
// no other).
TEST_F(CliDocs, HelpParametersIsTheSceneFormatsTable) {
  ASSERT_EQ(psys("run --help-parameters").code, 0);
  const std::string listed = read(dir_ / "stdout.txt");
  struct Doc {
    std::string unit;
    double def;
    std::string range;
  };
  std::map<std::string, Doc> docs;
  std::ifstream in(fs::path(PSYS_SOURCE_DIR) / "docs" / "scene-format.md");
  bool in_section = false;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("## ", 0) == 0) in_section = line == "## Parameters";
    if (!in_section || line.rfind("| `", 0) != 0) continue;
    std::vector<std::string> cells;
    std::string cell;
    for (std::size_t i = 1; i < line.size(); ++i)
      if (line[i] == '|' && line[i - 1] != '\\') {
        cells.push_back(strip_backticks(cell));
        cell.clear();
      } else {
        cell += line[i];
      }
    for (auto& c : cells) {
      c.erase(0, c.find_first_not_of(' '));
      while (!c.empty() && c.back() == ' ') c.pop_back();
    }
    // | key | unit | meaning | default | range |
    ASSERT_EQ(cells.size(), 5u) << line;
    docs[cells[0]] = {cells[1], std::strtod(cells[3].c_str(), nullptr), cells[4]};
  }
  // The ranges the scene reader checks (scene_json.cpp), as the table writes them.
  auto range_text = [](ParameterInfo::Range r) -> std::string {
    using R = ParameterInfo::Range;
    switch (r) {
      case R::any: return "any";
      case R::positive: return "> 0";
      case R::non_negative: return ">= 0";
      case R::unit_interval: return "[0, 1]";
      case R::tolerance: return "[1e-15, 1)";
      case R::positive_integer: return "whole number in [1, 10^9]";
    }
    return "?";
  };
  const Parameters defaults;
  std::set<std::string> names;
  for (const ParameterInfo& p : psys::parameter_table()) {
    const std::string name(p.name);
    names.insert(name);
    std::ostringstream line;
    line << "  " << name << " [" << p.unit << "] default " << defaults.*(p.member) << ": ";
    EXPECT_NE(listed.find(line.str()), std::string::npos) << line.str() << "\n" << listed;
    ASSERT_TRUE(docs.count(name)) << name << " is not in docs/scene-format.md's parameters";
    EXPECT_EQ(docs[name].unit, std::string(p.unit)) << name;
    EXPECT_EQ(docs[name].def, defaults.*(p.member)) << name;
    EXPECT_EQ(docs[name].range.rfind(range_text(p.range), 0), 0u) << name << ": " << docs[name].range;
  }
  for (const auto& [name, _] : docs) EXPECT_TRUE(names.count(name)) << name << " is documented but no parameter";
}

}  // namespace
