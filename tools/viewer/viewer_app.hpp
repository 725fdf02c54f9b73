// The viewer's window: GLFW + OpenGL 3.3 core, Dear ImGui for the panel. Runs on
// the thread that calls run_viewer(); the simulation runs on SimWorker's thread.
#pragma once

#include <filesystem>
#include <string>

#include "viewer/sim_worker.hpp"

namespace psys::viewer {

struct ViewerOptions {
  int width = 1280, height = 800;    // window size [screen coordinates]
  double exit_after_seconds = 0;     // close by itself after this much wall time (0: never)
  std::filesystem::path screenshot;  // written at exit and on the p key (empty: p writes psys-view.png)
  double max_fps = 60;               // frame rate cap (vsync is not always there, e.g. under Xvfb)
  std::string title = "psys view";
};

struct ViewerReport {
  long frames = 0;                // frames drawn
  double wall_seconds = 0;        // window open
  double frame_seconds_mean = 0;  // work per frame (events, panel, upload, draw, swap), without the cap's sleep
  double frame_seconds_max = 0;
  std::string error;  // why the window could not open or failed
};

// Opens the window and runs until it is closed (window close button, q or Escape,
// or exit_after_seconds). Returns false (with report.error) if no window could be
// opened.
bool run_viewer(SimWorker& worker, const ViewerOptions& options, ViewerReport& report);

}  // namespace psys::viewer
