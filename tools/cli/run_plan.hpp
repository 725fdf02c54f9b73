// psys run's options made into a plan: every option checked, the scene loaded
// (or the checkpoint of a --resume read and checked against its own state), the
// number of steps and what the run writes decided, before anything is written.
// Also the checkpoint's application data ("psys run"'s schema): how a run's
// outputs and energy bookkeeping are recorded in it and read back.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "cli/run_request.hpp"
#include "psys/checkpoint.hpp"
#include "psys/simulation.hpp"

namespace psys::cli {

// psys run's command line: the run (as psys.run asks for one too) and what
// only the command line has, its files, frames and --resume.
struct RunArgs : RunRequest {
  std::string out;
  std::int64_t every = 0;
  bool quiet = false;
  bool help_parameters = false;
  bool help_integrators = false;
  bool profile = false;
  std::string trace;
  std::string vtk, render, video, render_size = "800x800";
  std::int64_t frame_every = 0;  // 0: steps per 1/30 s of simulated time
  int fps = 30;
  bool show_forces = false;
  std::int64_t checkpoint_every = 0;  // 0: only at a signal or a blow-up
  std::string resume;                 // a checkpoint to continue from
  std::vector<std::string> given;     // the options given on the command line
  bool was_given(const std::string& name) const { return std::find(given.begin(), given.end(), name) != given.end(); }
};

// The files psys run writes into --out.
extern const std::vector<std::string_view> kRunFiles;

// What a run writes and how often: from the command line, or from the checkpoint
// of the run being resumed.
struct OutputPlan {
  std::filesystem::path dir;  // empty: no --out
  std::int64_t every = 0, energy_every = 1, checkpoint_every = 0;
  std::int64_t frame_every = 0;  // resolved: steps between frames
  std::string vtk, render, video;
  int render_w = 0, render_h = 0, fps = 30;
  bool show_forces = false;
  std::optional<std::array<double, 4>> view;  // the rendered frames' view box, once chosen
};

// Where the outputs of the run being resumed stood at its checkpoint.
struct ResumePoint {
  std::string checkpoint;  // the file
  std::int64_t step = 0;
  std::optional<std::pair<std::uint64_t, std::uint32_t>> energy_csv, trajectory_csv;  // bytes, CRC-32
  EnergyBreakdown e0, e_last;
  std::int64_t last_energy_step = 0, last_energy_row = 0;
  std::int64_t frames = 0, last_frame_step = -1;
  std::vector<double> vtk_times;
  bool fresh_streams = false;  // resumed into another directory: new energy.csv, trajectory.csv
};

// A run, checked whole: what is simulated (the scene is moved into the
// Simulation; `source` is the scene argument, or the resumed run's), from where,
// for how long, and what it writes.
struct RunPlan : RunCore {
  std::optional<SimulationState> state;  // a resumed run's starting state
  std::optional<ResumePoint> resume;
  OutputPlan outputs;
  std::string scene_arg, checkpoint_file;  // SCENE and --resume as given (error messages)
};

// Checks every option, loads the scene or reads the checkpoint, and checks a
// resume against the files it continues, in that order; SceneError (or the
// option's error) on the first problem, with nothing written.
RunPlan make_run_plan(const RunArgs& a);
// The plan's state restored into the Simulation made from it (a resumed run).
void restore_state(Simulation& sim, const RunPlan& plan);
// The energy at the run's start: the checkpoint's, or measured (the first pair
// sweep: a scene packed too densely is refused here).
EnergyBreakdown initial_energy(Simulation& sim, const RunPlan& plan);

// The checkpoint's application data: the plan, the streams, the energy.
nlohmann::ordered_json plan_json(const OutputPlan& o);
OutputPlan plan_from_json(const nlohmann::json& j);
nlohmann::ordered_json stream_json(const CsvFile& f);
nlohmann::ordered_json energy_state_json(const EnergyBreakdown& e);

// The application data of a checkpoint checked against its own state (`step`,
// the checkpoint's step): what a run at that step can have written.
void check_resume_point(const ResumePoint& r, const OutputPlan& plan, std::int64_t end);
// Everything a resume into the checkpoint's own directory relies on, checked
// before any file is touched (a refused resume changes nothing): the streamed
// files still begin with what the checkpoint saw, and the frames it counted are
// there.
void verify_resume_outputs(const OutputPlan& plan, const ResumePoint& r);

}  // namespace psys::cli
