// The files `psys run --out DIR` writes: energy.csv, final.csv, trajectory.csv
// (CSV, doubles in shortest round-trip form, so they read back bit-exact) and
// summary.json.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "psys/atomic_file.hpp"
#include "psys/forces.hpp"
#include "psys/scene.hpp"
#include "psys/simulation.hpp"

namespace psys::cli {

// A file psys run writes during the run could not be written (disk full, the
// file-size limit): what the run reports as its output error.
class OutputWriteError : public std::runtime_error {
 public:
  OutputWriteError(const std::string& message, std::string reason)
      : std::runtime_error(message), reason_(std::move(reason)) {}
  // What failed, without the file: "write failed: No space left on device".
  const std::string& reason() const { return reason_; }

 private:
  std::string reason_;
};

// A CSV file that grows while a run goes on (energy.csv, trajectory.csv).
//
// Rows are buffered and written whole, one write() per flush, so a run killed
// between flushes leaves whole rows (a SIGKILL inside the write() itself, a few
// microseconds per flush, can cut it at a page boundary; a resumed run truncates
// the file back to its checkpoint either way). A flush that fails (disk full, the
// file-size limit) cuts the file back to the last row it wrote whole and throws
// OutputWriteError; the file then takes no more rows, and every later flush or
// close throws the same error. The file's length and CRC-32 are tracked, so a
// checkpoint can record them and a resumed run find exactly the rows the
// checkpoint saw.
class CsvFile {
 public:
  CsvFile() = default;
  // Creates (truncates) `path` and writes the header.
  CsvFile(const std::filesystem::path& path, std::string_view header);
  // Checks, reading only, that a file this class wrote still begins with the
  // `bytes` bytes of CRC-32 `crc` a checkpoint recorded. Throws std::runtime_error
  // naming the file if it is missing, shorter or its first bytes differ.
  static void verify_prefix(const std::filesystem::path& path, std::uint64_t bytes, std::uint32_t crc);
  // Reopens such a file (verify_prefix first: this does not check again) for
  // appending after its first `bytes` bytes; the rest is cut off.
  static CsvFile reopen_at(const std::filesystem::path& path, std::uint64_t bytes, std::uint32_t crc);
  CsvFile(CsvFile&& o) noexcept;
  CsvFile& operator=(CsvFile&& o) noexcept;
  CsvFile(const CsvFile&) = delete;
  CsvFile& operator=(const CsvFile&) = delete;
  ~CsvFile();

  bool is_open() const { return fd_ >= 0; }
  CsvFile& field(double v);
  CsvFile& field(std::int64_t v);
  void end_row();
  // Writes the buffered rows; with `durable`, also fsyncs. Throws OutputWriteError
  // on a write error (or after one).
  void flush(bool durable = false);
  // Flushes and closes; throws if anything failed to write.
  void close(bool durable = false);
  // The write error that stopped the file (empty: none).
  const std::string& error() const { return error_; }
  // The file's length and CRC-32 with every row so far (buffered ones included).
  std::uint64_t bytes() const { return bytes_; }
  std::uint32_t crc() const { return crc_; }

 private:
  void separator();
  void append(std::string_view text);
  void release() noexcept;  // flushes what it can and closes (destructor, move-assignment)
  // After a write error: cuts the file back to its last whole row (`done` bytes of
  // the buffer went out), keeps the error and throws it.
  [[noreturn]] void fail(const char* what, int err, std::size_t done);
  std::filesystem::path path_;
  int fd_ = -1;
  std::string row_, buffer_;
  std::uint64_t bytes_ = 0;
  std::uint32_t crc_ = 0;
  std::string error_, error_reason_;
  std::chrono::steady_clock::time_point last_flush_ = std::chrono::steady_clock::now();
};

// `step,time,kinetic,potential,total`
void write_energy_row(CsvFile& f, std::int64_t step, double t, const EnergyBreakdown& e);
// `step,time,id,x,y,vx,vy`, one row per particle (trajectory.csv).
void write_trajectory_rows(CsvFile& f, const Particles& p, std::int64_t step, double t);
// final.csv: `id,x,y,vx,vy`, written atomically.
void write_final_csv(const std::filesystem::path& path, const Particles& p);

// {"kinetic", "potential", "total", "potential_by_force": {KIND: ...}} (summary.json, psys.run).
nlohmann::ordered_json energy_json(const EnergyBreakdown& e);
// summary.json's "solver" of an implicit run: the settings, what `auto` chose
// (the last step's; the one given otherwise) and the solve counters.
nlohmann::ordered_json solver_json(const Simulation& sim);
// The toggles by name (toggle_table(): {"external": "gravity", ..., "area": false, ...})
// for summary.json and view.json.
nlohmann::ordered_json toggles_json(const Toggles& t);

// A measured value in 6 significant digits (timings, shares: not state to read
// back), or 9 with `digits`.
std::string measured(double v, int digits = 6);
// A CSV field, quoted if it holds a comma, a quote or a newline.
std::string csv_quote(const std::string& s);

// Output paths that can be seen to be unusable before anything runs are bad
// input (SceneError naming the option: exit 2, nothing written): something on
// the way to them that is not a directory, a file output that is a directory or
// not a regular file, and anything that cannot be created or replaced there (a
// read-only or immutable directory, /proc, a name too long), found by creating
// and removing at once what the command would create. Every output path of
// every command goes through these two before anything runs.
// `parent_must_exist`: the command does not create the file's directory.
void check_output_file(const std::string& option, const std::filesystem::path& path, bool parent_must_exist = false);
// A study's default output directory, out/PREFIX-NAME: the scene's name kept to one
// safe path component (a scene named "../x" or with a slash writes under out/ all
// the same).
std::filesystem::path default_output_dir(const std::string& prefix, const std::string& scene_name);
// A directory output: it is not something else, files can be created in it (or
// it can be created), and none of `files` (the files the command writes in it)
// is a directory or a file that cannot be replaced.
void check_output_dir(const std::string& option, const std::filesystem::path& dir,
                      const std::vector<std::string_view>& files = {});

// A command's inputs and outputs, compared by canonical path (./o/../o/x is o/x).
struct OutputPaths {
  struct Dir {
    std::string option;
    std::filesystem::path path;
    std::vector<std::string_view> files;  // the files written in it
  };
  // Files read: scene files, which nothing may replace, and other inputs (the
  // checkpoint of a --resume), which only file outputs may not replace (a resumed
  // run rewrites its own directory's checkpoint.bin on purpose).
  std::vector<std::pair<std::string, std::filesystem::path>> scene_inputs, inputs;
  std::vector<std::pair<std::string, std::filesystem::path>> files;  // file outputs
  std::vector<Dir> dirs;                                             // directory outputs
};
// Outputs never replace an input or each other: a file output is no input, no
// other file output, and neither is nor lies in a directory output; no two
// directory outputs are the same; no file written in a directory output is a
// scene input. SceneError naming the option otherwise.
void check_output_conflicts(const OutputPaths& paths);

}  // namespace psys::cli
