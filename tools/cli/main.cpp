// psys: run a simulation, time it at several sizes, find each integrator's largest stable step, write a preset as a
// scene file. The command line itself is cli/app.cpp.
#include <exception>
#include <iostream>

#include "cli/app.hpp"

int main(int argc, char** argv) {
  using namespace psys::cli;
  try {
    const auto program = make_program();
    return run_program(*program, argc, argv);
  } catch (const std::exception& e) {
    std::cerr << "psys: internal error: " << e.what() << "\n";
    return kInternalError;
  }
}
