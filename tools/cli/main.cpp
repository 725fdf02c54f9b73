// psys: run a simulation, time it at several sizes, find each integrator's largest stable step, write a preset as a
// scene file.
#include <iostream>
#include <map>

#include "cli/commands.hpp"
#include "cli/options.hpp"
#include "psys/scene_io.hpp"

int main(int argc, char** argv) {
  using namespace psys::cli;
  CLI::App app{"psys: a data-oriented, multithreaded 2D particle and mass-spring simulator"};
  app.require_subcommand(1);
  std::map<CLI::App*, Command> commands;
  auto add = [&](Command (*fn)(CLI::App&)) {
    const auto before = app.get_subcommands({});
    Command c = fn(app);
    for (CLI::App* sub : app.get_subcommands({}))
      if (std::find(before.begin(), before.end(), sub) == before.end()) commands[sub] = std::move(c);
  };
  add(add_run_command);
  add(add_scene_command);
  add(add_scale_command);
  add(add_stability_command);
  add(add_view_command);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return kBadInput;
  } catch (const psys::SceneError& e) {  // a subcommand's parse callback (refuse_empty_values)
    std::cerr << "psys: error: " << e.what() << "\n";
    return kBadInput;
  }
  try {
    for (auto& [sub, run] : commands)
      if (sub->parsed()) {
        refuse_empty_values(*sub);
        return run();
      }
  } catch (const psys::SceneError& e) {
    std::cerr << "psys: error: " << e.what() << "\n";
    return kBadInput;
  } catch (const std::exception& e) {
    std::cerr << "psys: internal error: " << e.what() << "\n";
    return kInternalError;
  }
  return kInternalError;
}
