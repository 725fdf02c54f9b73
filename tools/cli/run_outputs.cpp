// The files psys run writes while it runs (run_outputs.hpp).
#include "cli/run_outputs.hpp"

#include <cstdlib>
#include <iostream>

#include "cli/video.hpp"
#include "psys/checkpoint.hpp"

namespace psys::cli {

RunOutputs::RunOutputs(RunPlan& plan, Simulation& sim, const EnergyBreakdown& e0, Profiler* profiler)
    : plan_(plan), out_(plan.outputs), profiler_(profiler) {
  const std::optional<ResumePoint>& resume = plan.resume;
  if (resume) {
    frames_ = resume->frames;
    last_frame_step_ = resume->last_frame_step;
    vtk_times_ = resume->vtk_times;
  }
  try {
    if (!out_.vtk.empty()) {
      vtk_.emplace(out_.vtk);
      if (resume) vtk_->continue_after(resume->vtk_times);
    }
    if (!out_.render.empty()) {
      std::filesystem::create_directories(out_.render);
      // Frames of an earlier run in the same directory would end up in --video
      // (when resuming: those past the checkpoint, which this run writes again).
      for (const auto& f : std::filesystem::directory_iterator(out_.render)) {
        const std::string name = f.path().filename().string();
        if (name.rfind("frame_", 0) == 0 && f.path().extension() == ".png" &&
            std::strtoll(name.c_str() + 6, nullptr, 10) >= frames_)
          std::filesystem::remove(f.path());
      }
      RenderOptions ro;
      ro.width = out_.render_w;
      ro.height = out_.render_h;
      ro.show_forces = out_.show_forces;
      ro.view = out_.view;
      renderer_.emplace(ro);
    }
  } catch (const std::exception& e) {
    throw SceneError(vtk_ || out_.vtk.empty() ? "--render" : "--vtk", "", e.what());
  }
  const std::filesystem::path& dir = out_.dir;
  if (!dir.empty()) {
    try {
      std::filesystem::create_directories(dir);
      if (resume && !resume->fresh_streams) {
        if (resume->energy_csv)
          energy_csv_ = CsvFile::reopen_at(dir / "energy.csv", resume->energy_csv->first, resume->energy_csv->second);
        if (resume->trajectory_csv)
          trajectory_csv_ =
              CsvFile::reopen_at(dir / "trajectory.csv", resume->trajectory_csv->first, resume->trajectory_csv->second);
      } else {
        energy_csv_ = CsvFile(dir / "energy.csv", "step,time,kinetic,potential,total");
        if (out_.every > 0) trajectory_csv_ = CsvFile(dir / "trajectory.csv", "step,time,id,x,y,vx,vy");
      }
    } catch (const OutputWriteError& e) {
      // A header that could not be written: the files could be made, the disk is full.
      output_failed(e.what());
    } catch (const std::runtime_error& e) {
      // Continuing the checkpoint's own files, the checkpoint's problem; new files, --out's.
      throw SceneError(resume && !resume->fresh_streams ? plan.checkpoint_file : "--out", "", e.what());
    }
  }
  if (!resume && output_error_.empty()) {
    try {
      if (energy_csv_.is_open()) write_energy_row(energy_csv_, 0, 0.0, e0);
      if (trajectory_csv_.is_open()) write_trajectory_rows(trajectory_csv_, sim.scene().particles, 0, 0.0);
    } catch (const OutputWriteError& e) {
      output_failed(e.what());
      return;
    }
    if (vtk_ || renderer_) write_frame(sim, e0);
  }
}

void RunOutputs::output_failed(const std::string& what) {
  if (output_error_.empty()) output_error_ = what;
}

void RunOutputs::energy_row(std::int64_t step, double time, const EnergyBreakdown& e) {
  try {
    write_energy_row(energy_csv_, step, time, e);
  } catch (const OutputWriteError& ex) {
    output_failed(ex.what());
  }
}

bool RunOutputs::after_step(Simulation& sim, EnergyTrack& energy) {
  if (!output_error_.empty()) return false;  // this step's energy row could not be written
  const std::int64_t k = sim.steps_taken();
  if (trajectory_csv_.is_open() && k % out_.every == 0) {
    const PhaseScope timed(profiler_, Phase::output);
    try {
      write_trajectory_rows(trajectory_csv_, sim.scene().particles, k, sim.time());
    } catch (const OutputWriteError& e) {
      output_failed(e.what());
      return false;
    }
  }
  if ((vtk_ || renderer_) && (k % out_.frame_every == 0 || k == plan_.steps)) {
    if (renderer_ && energy.last_step != k && !energy.measure(sim)) return false;
    const PhaseScope timed(profiler_, Phase::output);
    if (!write_frame(sim, energy.last)) return false;
  }
  if (out_.checkpoint_every > 0 && k % out_.checkpoint_every == 0 && k < plan_.steps &&
      !write_checkpoint(out_.dir / "checkpoint.bin", sim, energy))
    return false;
  return true;
}

bool RunOutputs::write_frame(Simulation& sim, const EnergyBreakdown& e) {
  const Scene& sc = sim.scene();
  const std::int64_t k = sim.steps_taken();
  try {
    std::vector<Vec2> forces;
    if (vtk_ || out_.show_forces) forces = sim.current_forces();
    if (vtk_) vtk_->write_frame(sc, forces, k, sim.time());
    if (renderer_)
      renderer_->render_png(
          sc, forces, FrameInfo{sc.name, std::string(to_string(sim.integrator())), plan_.h, sim.time(), e.total(), k},
          frame_path(out_.render, frames_));
  } catch (const TooManyPairs& ex) {
    frame_failure_ = BlowUp{k, sim.time(), -1, -1, ex.what(), std::nullopt, 0.0};
    return false;
  } catch (const std::exception& ex) {
    output_failed(ex.what());
    return false;
  }
  if (vtk_) vtk_times_.push_back(sim.time());
  if (renderer_) plan_.outputs.view = renderer_->view();
  ++frames_;
  last_frame_step_ = k;
  return true;
}

// The whole state and where every output stands, durably: the streamed files
// are flushed and fsynced first, so that the lengths recorded are on disk.
bool RunOutputs::write_checkpoint(const std::filesystem::path& path, const Simulation& sim, const EnergyTrack& energy) {
  const PhaseScope timed(profiler_, Phase::output);
  try {
    energy_csv_.flush(true);
    trajectory_csv_.flush(true);
    nlohmann::ordered_json app;
    app["format"] = "psys run";
    app["source"] = plan_.source;
    app["steps"] = plan_.steps;
    app["integrator_source"] = to_string(plan_.integrator_source);
    app["outputs"] = plan_json(out_);
    app["streams"] = {{"energy_csv", stream_json(energy_csv_)}, {"trajectory_csv", stream_json(trajectory_csv_)}};
    app["energy"] = {{"initial", energy_state_json(energy.e0)},
                     {"last", energy_state_json(energy.last)},
                     {"last_step", energy.last_step},
                     {"last_row", energy.last_row}};
    app["frames"] = {{"count", frames_}, {"last_step", last_frame_step_}, {"vtk_times", vtk_times_}};
    write_file_atomically(path, encode_checkpoint(sim, app.dump()), true);
    last_checkpoint_ = path.string();
    last_checkpoint_step_ = sim.steps_taken();
    return true;
  } catch (const std::exception& ex) {
    output_failed(ex.what());
    return false;
  }
}

std::string RunOutputs::stop_checkpoint(Simulation& sim, const EnergyTrack& energy, bool blew_up, bool signalled) {
  if (out_.dir.empty() || !output_error_.empty() || !(blew_up || signalled)) return "";
  const std::string path = (out_.dir / (blew_up ? "last_good.bin" : "checkpoint.bin")).string();
  return write_checkpoint(path, sim, energy) ? path : "";
}

void RunOutputs::finish(Simulation& sim, const EnergyTrack& energy) {
  // A run that stopped early ends with a frame of its last good state.
  if ((vtk_ || renderer_) && last_frame_step_ != sim.steps_taken() && !energy.failure && !frame_failure_ &&
      output_error_.empty())
    write_frame(sim, energy.last);
  if (!out_.video.empty() && output_error_.empty() &&
      !assemble_video(out_.render, out_.video, out_.fps, video_problem_))
    std::cerr << "psys: warning: --video " << out_.video << " not made: " << video_problem_ << "\n";
  if (!out_.dir.empty()) {
    // A file that cannot be finished is the run's output error (exit 1, said on
    // stderr and in summary.json), after an earlier one (a failed checkpoint)
    // rather than instead of it; each is finished whatever became of the others.
    for (CsvFile* f : {&energy_csv_, &trajectory_csv_}) {
      try {
        f->close();
      } catch (const std::exception& ex) {
        output_failed(ex.what());
      }
    }
    try {
      write_final_csv(out_.dir / "final.csv", sim.scene().particles);
    } catch (const std::exception& ex) {
      output_failed(ex.what());
    }
  }
}

std::string RunOutputs::resume_checkpoint(const Simulation& sim) const {
  return !output_error_.empty() && !last_checkpoint_.empty() && sim.steps_taken() < plan_.steps ? last_checkpoint_ : "";
}

nlohmann::ordered_json RunOutputs::frames_json() const {
  if (frames_ == 0) return nullptr;
  auto path_or_null = [](const std::string& p) {
    return p.empty() ? nlohmann::ordered_json() : nlohmann::ordered_json(p);
  };
  return {{"count", frames_},
          {"every_steps", out_.frame_every},
          {"vtk", path_or_null(out_.vtk)},
          {"render", path_or_null(out_.render)},
          {"video", video_problem_.empty() ? path_or_null(out_.video) : nlohmann::ordered_json()}};
}

}  // namespace psys::cli
