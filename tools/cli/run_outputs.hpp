// The files psys run writes while it runs: energy.csv and trajectory.csv in
// --out, the frames (ParaView files of --vtk, PNGs of --render), the checkpoints
// (--checkpoint-every, and one at a signal or a blow-up), and at the end the
// closing frame, the --video and final.csv. A StepHooks of the step loop
// (run_loop.hpp) through psys run's own hooks.
#pragma once

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "cli/outputs.hpp"
#include "cli/render.hpp"
#include "cli/run_loop.hpp"
#include "cli/run_plan.hpp"
#include "cli/vtk_output.hpp"

namespace psys::cli {

class RunOutputs {
 public:
  // Creates every output of the plan, the frame writers first (their directories
  // are the ones most likely to be refused): SceneError naming the option (or the
  // checkpoint) if one cannot be. A run from step 0 then writes its first energy
  // and trajectory rows and its first frame. `profiler` (null: none) times the
  // writes during the loop and the checkpoints.
  RunOutputs(RunPlan& plan, Simulation& sim, const EnergyBreakdown& e0, Profiler* profiler);

  // energy.csv is written (--out): the loop's energy rows go there.
  bool energy_rows() const { return energy_csv_.is_open(); }
  void energy_row(std::int64_t step, double time, const EnergyBreakdown& e);
  // After a step's energy row: trajectory.csv's rows, a frame (at frame_every
  // steps and the last step), a checkpoint (checkpoint_every). False: a frame or a
  // checkpoint could not be written, or the energy of a frame could not be measured.
  bool after_step(Simulation& sim, EnergyTrack& energy);

  // After the loop of a run that stopped early (a blow-up, a signal): a checkpoint
  // to continue from or to look at, taken before the closing rows so that a
  // resumed run writes exactly the rows an uninterrupted one would. Returns its
  // path, empty if none was written.
  std::string stop_checkpoint(Simulation& sim, const EnergyTrack& energy, bool blew_up, bool signalled);
  // After the closing energy row: the closing frame of a run that stopped early,
  // the video, the streams closed and final.csv written.
  void finish(Simulation& sim, const EnergyTrack& energy);

  // The first output that could not be written (empty: none). Such a failure
  // stops the run: after_step returns false from then on, the failed stream
  // (energy.csv, trajectory.csv) ends at its last whole row and takes no more,
  // and no stop checkpoint is taken (the streams no longer match the state);
  // finish() still finishes the others.
  const std::string& output_error() const { return output_error_; }
  bool failed() const { return !output_error_.empty(); }
  // After an output error that stopped the run early: the last checkpoint this
  // run wrote (--checkpoint-every), which a resume continues from; empty if none.
  std::string resume_checkpoint(const Simulation& sim) const;
  std::int64_t resume_checkpoint_step() const { return last_checkpoint_step_; }
  // A frame's force evaluation met a too-dense state.
  const std::optional<BlowUp>& frame_failure() const { return frame_failure_; }
  // summary.json's "frames" (null without frames).
  nlohmann::ordered_json frames_json() const;

 private:
  bool write_frame(Simulation& sim, const EnergyBreakdown& e);
  void output_failed(const std::string& what);  // records the first output error
  bool write_checkpoint(const std::filesystem::path& path, const Simulation& sim, const EnergyTrack& energy);

  RunPlan& plan_;
  const OutputPlan& out_;
  Profiler* const profiler_;
  std::optional<VtkSeries> vtk_;
  std::optional<FrameRenderer> renderer_;
  CsvFile energy_csv_, trajectory_csv_;
  // Frames (ParaView files, rendered PNGs) at step 0, every frame_every steps and
  // at the last step.
  std::int64_t frames_ = 0, last_frame_step_ = -1;
  std::vector<double> vtk_times_;
  // An output that cannot be written (disk full) stops the run; the other outputs
  // are still closed and summary.json says why.
  std::string output_error_;
  std::string last_checkpoint_;  // the last checkpoint written (--checkpoint-every), and its step
  std::int64_t last_checkpoint_step_ = 0;
  std::optional<BlowUp> frame_failure_;
  std::string video_problem_;
};

}  // namespace psys::cli
