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

  // The first output that could not be written (empty: none).
  const std::string& output_error() const { return output_error_; }
  // A frame's force evaluation met a too-dense state.
  const std::optional<BlowUp>& frame_failure() const { return frame_failure_; }
  // summary.json's "frames" (null without frames).
  nlohmann::ordered_json frames_json() const;

 private:
  bool write_frame(Simulation& sim, const EnergyBreakdown& e);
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
  // A frame that cannot be written (disk full) stops the run; the other outputs
  // are still closed and summary.json says why.
  std::string output_error_;
  std::optional<BlowUp> frame_failure_;
  std::string video_problem_;
};

}  // namespace psys::cli
