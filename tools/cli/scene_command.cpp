// psys scene NAME [-o FILE.json] | psys scene --list
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <optional>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "cli/outputs.hpp"
#include "cli/scene_source.hpp"
#include "psys/presets.hpp"

namespace psys::cli {

namespace {
struct SceneCommandArgs {
  std::string name;
  std::string out;
  bool list = false;
  std::optional<Index> n;
};
}  // namespace

Command add_scene_command(CLI::App& app) {
  auto args = std::make_shared<SceneCommandArgs>();
  CLI::App* sub = app.add_subcommand("scene", "Write a preset as a scene file (or list the presets)");
  sub->add_option("NAME", args->name, "Preset name");
  sub->add_option("-o,--output", args->out, "Scene file to write (default: standard output)");
  sub->add_flag("--list", args->list, "List the presets");
  sub->add_option("--n", args->n, "Particle count of a sized preset (jelly)");
  return [args] {
    if (args->list || args->name.empty()) {
      for (const auto& p : presets()) std::cout << p.name << "\t" << p.description << "\n";
      return args->list ? kOk : kBadInput;
    }
    std::optional<Scene> scene;
    try {
      scene = make_preset(args->name, PresetOptions{args->n});
    } catch (const std::invalid_argument& e) {
      throw SceneError("--n", "", e.what());
    }
    if (!scene) throw SceneError(args->name, "", "no such preset (see `psys scene --list`)");
    if (args->out.empty()) {
      errno = 0;
      std::cout.clear();  // this write's failure, not an earlier one's
      std::cout << scene_to_json(*scene) << std::flush;
      if (!std::cout) {  // a full disk or a closed pipe: known only now, so not bad input
        std::cerr << "psys: error: cannot write the scene to standard output"
                  << (errno ? std::string(" (") + std::strerror(errno) + ")" : std::string()) << "\n";
        return kInternalError;
      }
    } else {
      check_output_file("--output", args->out, true);  // a path that cannot take the file: exit 2 now
      try {
        save_scene_file(*scene, args->out);
      } catch (const std::runtime_error& e) {
        throw SceneError("--output", "", e.what());  // found only while writing (no space, no permission)
      }
    }
    return kOk;
  };
}

}  // namespace psys::cli
