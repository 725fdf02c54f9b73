// The options the subcommands share, registered on the program's CLI11 app: each
// fills a request of options.hpp, whose checks then decide. Compiled into
// psys_cli only, so that the requests and their checks (psys_cli_common, which
// the Python module links) need no CLI11.
#pragma once

#include <CLI/CLI.hpp>
#include <optional>
#include <string>

#include "cli/options.hpp"

namespace psys::cli {

// An option given an empty value (`--dt ''`, `--out=`, an empty SCENE) is bad
// input, whatever the option: CLI11 would take "" as the type's default (0, an
// empty path) and the command would go on as if it had not been given. The
// program (app.cpp) checks every option of the subcommand that was given before
// it runs (a subcommand's parse callback may call it earlier). SceneError naming
// the option.
void refuse_empty_values(const CLI::App& sub);

// --integrator of psys run and psys view. Not given: the scene's recommended
// integrator, else kDefaultIntegrator (resolve_integrator, which every command
// uses to decide).
void add_integrator_option(CLI::App& sub, std::optional<std::string>& value);
// --n, --dt, --external, --collisions, --area, --repulsion and --set.
void add_scene_options(CLI::App& sub, SceneArgs& a);
// EngineArgs' options: --pin-threads, --reorder-every, the implicit step's,
// --max-memory, --grain and --serial-below.
void add_engine_options(CLI::App& sub, EngineArgs& a);

}  // namespace psys::cli
