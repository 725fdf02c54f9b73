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
#include "psys/scene_io.hpp"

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
  sub->add_option("--n", args->n, "Particle count of a sized preset (" + sized_preset_names() + ")");
  const auto run = [args] {
    if (args->list) {
      // --list takes nothing else: a NAME, -o or --n with it is a mistake, not to be ignored.
      if (!args->name.empty() || !args->out.empty() || args->n)
        bad_option("--list", "lists the presets and takes no NAME, -o or --n");
      for (const auto& p : presets()) std::cout << p.name << "\t" << p.description << "\n";
      return kOk;
    }
    if (args->name.empty()) bad_option("NAME", "a preset name is required (see `psys scene --list`)");
    if (args->n) check_preset_size(args->name, *args->n, false, 0.0);  // before it is built
    const std::optional<Scene> scene = build_preset(args->name, PresetOptions{args->n});
    if (!scene) throw SceneError(args->name, "", "no such preset (see `psys scene --list`)");
    // The scene psys run would refuse for its size is refused here too (its text and
    // the scene it is written from need no less), before the text is built.
    check_run_size(*scene, resolve_integrator(std::nullopt, *scene).kind, 0, 0.0, "preset " + args->name);
    if (args->out.empty()) {
      errno = 0;
      std::cout.clear();  // this write's failure, not an earlier one's
      std::cout << scene_to_json(*scene) << std::flush;
      if (!std::cout) {  // a full disk or a closed pipe: known only now, so not bad input
        std::cerr << "psys: error: cannot write the scene to standard output"
                  << (errno ? std::string(" (") + std::strerror(errno) + ")" : std::string()) << "\n";
        return kOutputError;
      }
    } else {
      check_output_file("--output", args->out, true);  // a path that cannot take the file: exit 2 now
      try {
        save_scene_file(*scene, args->out);
      } catch (const std::runtime_error& e) {
        // Found only while writing (no space, a file-size limit): an output error,
        // as psys run's; the file is written atomically, so nothing is left half written.
        std::cerr << "psys: error: --output: " << printable_text(e.what()) << "\n";
        return kOutputError;
      }
    }
    return kOk;
  };
  return {run, {}};  // no plan of its own: checking runs it
}

}  // namespace psys::cli
