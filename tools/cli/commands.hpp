// The subcommands of the psys program. Each registers its options on the app and
// returns its Command: the functions that run it and that only check it; exit
// codes are those of ExitCode (exit_codes.hpp).
#pragma once

#include <CLI/CLI.hpp>
#include <functional>
#include <memory>

#include "cli/exit_codes.hpp"

namespace psys::cli {

// A subcommand's work, in two steps. `check` is its plan alone: every option
// checked and every input loaded and validated, with the errors `run` gives for
// them (SceneError: exit 2), nothing simulated and nothing written; kOk when all
// is well. `run` makes the same plan and then executes it: the exit code.
// Without a `check` (psys scene, psys view's stub) the command has no plan of its
// own and checking it runs it.
struct Command {
  std::function<int()> run;
  std::function<int()> check;
};

// The Command of a subcommand that is a plan and its execution: `plan(*args)`
// makes the plan (throwing for bad input), `execute(*args, plan)` carries it out.
template <class Args, class Plan, class Execute>
Command planned_command(std::shared_ptr<const Args> args, Plan plan, Execute execute) {
  const auto run = [args, plan, execute] {
    auto p = plan(*args);
    return execute(*args, p);
  };
  const auto check = [args, plan] {
    (void)plan(*args);
    return int(kOk);
  };
  return {run, check};
}

Command add_run_command(CLI::App& app);
Command add_scene_command(CLI::App& app);
Command add_scale_command(CLI::App& app);
Command add_stability_command(CLI::App& app);
Command add_accuracy_command(CLI::App& app);
// tools/viewer: the interactive viewer, or a stub that says it was not built.
Command add_view_command(CLI::App& app);

}  // namespace psys::cli
