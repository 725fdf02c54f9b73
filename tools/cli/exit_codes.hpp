// The psys program's exit codes, which its commands return and the run summary
// (run_summary.hpp) decides for psys run.
#pragma once

namespace psys::cli {

enum ExitCode : int {
  kOk = 0,
  kInternalError = 1,
  kOutputError = 1,  // an output could not be written while running (summary.json's output_error)
  kBadInput = 2,     // a scene file or command-line value was rejected; nothing was written
  kBlowUp = 3,       // the simulation blew up; outputs hold the run up to the last good step
  // 128 + the signal's number (130 for SIGINT, 143 for SIGTERM): the run was
  // stopped by a signal after a whole step, and its outputs are complete up to it.
  kSignalled = 128,
};

}  // namespace psys::cli
