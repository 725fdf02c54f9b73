#include "cli/app.hpp"

#include <algorithm>
#include <iostream>

#include "cli/options.hpp"
#include "psys/scene_io.hpp"

namespace psys::cli {

namespace {
bool g_dry_run = false;
}  // namespace

bool dry_run() { return g_dry_run; }
void set_dry_run(bool on) { g_dry_run = on; }

std::unique_ptr<Program> make_program() {
  auto p = std::make_unique<Program>();
  CLI::App& app = p->app;
  app.require_subcommand(1);
  auto add = [&](Command (*fn)(CLI::App&)) {
    const auto before = app.get_subcommands({});
    Command c = fn(app);
    for (CLI::App* sub : app.get_subcommands({}))
      if (std::find(before.begin(), before.end(), sub) == before.end()) p->commands[sub] = std::move(c);
  };
  add(add_run_command);
  add(add_scene_command);
  add(add_scale_command);
  add(add_stability_command);
  add(add_view_command);
  return p;
}

int run_program(Program& program, int argc, const char* const* argv) {
  CLI::App& app = program.app;
  // A first word that is no subcommand is named (CLI11 would only say one is required).
  if (argc > 1 && argv[1][0] != '-') {
    std::string names;
    bool known = false;
    for (const CLI::App* sub : app.get_subcommands({})) {
      names += (names.empty() ? "" : ", ") + sub->get_name();
      known = known || sub->check_name(argv[1]);
    }
    if (!known) {
      std::cerr << "psys: error: unknown subcommand '" << argv[1] << "' (expected one of: " << names << ")\n";
      return kBadInput;
    }
  }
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
    for (auto& [sub, run] : program.commands)
      if (sub->parsed()) {
        refuse_empty_values(*sub);
        return run();
      }
  } catch (const psys::SceneError& e) {
    std::cerr << "psys: error: " << e.what() << "\n";
    return kBadInput;
  }
  return kInternalError;
}

}  // namespace psys::cli
