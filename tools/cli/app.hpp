// The psys program's command line: the CLI11 app with every subcommand and its
// options, the function that parses a command line and runs it (main() calls
// it), and the one that parses it and only checks it (the command-line fuzzer,
// tests/fuzz/fuzz_cli.cpp, which draws its argument vectors from the same
// option table).
#pragma once

#include <CLI/CLI.hpp>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "cli/commands.hpp"

namespace psys::cli {

struct Program {
  CLI::App app{"psys: a data-oriented, multithreaded 2D particle and mass-spring simulator"};
  std::map<CLI::App*, Command> commands;  // each subcommand's run and check
};

// Every subcommand (run, scene, scale, stability, accuracy, view) with its options.
std::unique_ptr<Program> make_program();

// Parses the command line and runs the subcommand it names; the exit code
// (ExitCode). Bad input (CLI11's parse errors, SceneError) is reported on stderr
// and gives kBadInput; help gives 0. Any other exception propagates: main()
// reports it as an internal error (exit 1), the fuzzer as a crash.
int run_program(Program& program, int argc, const char* const* argv);

// `argv` (the program's name, then its arguments) parsed as run_program parses
// it, by a program of its own, and the subcommand it names only checked (its
// Command's `check`): every option and input as the program checks them, and
// nothing simulated or written by run, scale, stability or accuracy. The exit
// code the program gives for bad input (kBadInput, reported on stderr), help's
// 0, or kOk when everything checks. Other exceptions propagate.
int check_command_line(const std::vector<std::string>& argv);

}  // namespace psys::cli
