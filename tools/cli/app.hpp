// The psys program's command line: the CLI11 app with every subcommand and its
// options, and the function that parses a command line and runs it. main()
// calls it; so does the command-line fuzzer (tests/fuzz/fuzz_cli.cpp), which
// draws its argument vectors from the same option table.
#pragma once

#include <CLI/CLI.hpp>
#include <map>
#include <memory>

#include "cli/commands.hpp"

namespace psys::cli {

struct Program {
  CLI::App app{"psys: a data-oriented, multithreaded 2D particle and mass-spring simulator"};
  std::map<CLI::App*, Command> commands;  // each subcommand's function
};

// Every subcommand (run, scene, scale, stability, view) with its options.
std::unique_ptr<Program> make_program();

// Parses the command line and runs the subcommand it names; the exit code
// (ExitCode). Bad input (CLI11's parse errors, SceneError) is reported on stderr
// and gives kBadInput; help gives 0. Any other exception propagates: main()
// reports it as an internal error (exit 1), the fuzzer as a crash.
int run_program(Program& program, int argc, const char* const* argv);

}  // namespace psys::cli
