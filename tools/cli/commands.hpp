// The subcommands of the psys program. Each registers its options on the app and
// returns the function that runs it; exit codes are those of ExitCode
// (exit_codes.hpp).
#pragma once

#include <CLI/CLI.hpp>
#include <functional>

#include "cli/exit_codes.hpp"

namespace psys::cli {

using Command = std::function<int()>;

// The command-line fuzzer's seam (tests/fuzz/fuzz_cli.cpp sets it; nothing else
// does): when set, run, scale, stability and accuracy return kOk as soon as every option
// and input has been checked, before anything is simulated (and, for run,
// stability and accuracy, before anything is written; scale has created its CSV's directory).
bool dry_run();
void set_dry_run(bool on);

Command add_run_command(CLI::App& app);
Command add_scene_command(CLI::App& app);
Command add_scale_command(CLI::App& app);
Command add_stability_command(CLI::App& app);
Command add_accuracy_command(CLI::App& app);
// tools/viewer: the interactive viewer, or a stub that says it was not built.
Command add_view_command(CLI::App& app);

}  // namespace psys::cli
