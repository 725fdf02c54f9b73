// psys view in a build without GLFW, OpenGL or Dear ImGui: the command exists, so
// that `psys view` says why it cannot run instead of "unknown subcommand".
#include <iostream>

#include "cli/commands.hpp"

namespace psys::cli {

Command add_view_command(CLI::App& app) {
  CLI::App* sub = app.add_subcommand("view", "Run a simulation live in a window (not in this build)");
  sub->allow_extras();
  const auto run = [] {
    std::cerr << "psys: built without the viewer (GLFW, OpenGL or Dear ImGui were not found when it was built; "
                 "on Debian: apt-get install libglfw3-dev libimgui-dev libgl-dev, then rebuild)\n";
    return kInternalError;
  };
  return {run, {}};  // no plan of its own: checking runs it
}

}  // namespace psys::cli
