// The files `psys run --out DIR` writes: energy.csv, final.csv, trajectory.csv
// (CSV, doubles in shortest round-trip form, so they read back bit-exact) and
// summary.json.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

#include "psys/forces.hpp"
#include "psys/scene.hpp"

namespace psys::cli {

// A CSV file that grows while a run goes on (energy.csv, trajectory.csv).
//
// Rows are buffered and written whole, one write() per flush, so a run killed
// between flushes leaves whole rows (a SIGKILL inside the write() itself, a few
// microseconds per flush, can cut it at a page boundary; a resumed run truncates
// the file back to its checkpoint either way). The file's length and CRC-32 are
// tracked, so a checkpoint can record them and a resumed run find exactly the
// rows the checkpoint saw.
class CsvFile {
 public:
  CsvFile() = default;
  // Creates (truncates) `path` and writes the header.
  CsvFile(const std::filesystem::path& path, std::string_view header);
  // Reopens a file this class wrote, for appending after its first `bytes` bytes,
  // which must have CRC-32 `crc`; the rest is cut off. Throws std::runtime_error
  // naming the file if it is shorter or its first bytes differ.
  static CsvFile resume(const std::filesystem::path& path, std::uint64_t bytes, std::uint32_t crc);
  CsvFile(CsvFile&& o) noexcept;
  CsvFile& operator=(CsvFile&& o) noexcept;
  CsvFile(const CsvFile&) = delete;
  CsvFile& operator=(const CsvFile&) = delete;
  ~CsvFile();

  bool is_open() const { return fd_ >= 0; }
  CsvFile& field(double v);
  CsvFile& field(std::int64_t v);
  void end_row();
  // Writes the buffered rows; with `durable`, also fsyncs. Throws on a write error.
  void flush(bool durable = false);
  // Flushes and closes; throws if anything failed to write.
  void close(bool durable = false);
  // The file's length and CRC-32 with every row so far (buffered ones included).
  std::uint64_t bytes() const { return bytes_; }
  std::uint32_t crc() const { return crc_; }

 private:
  void separator();
  void append(std::string_view text);
  void release() noexcept;  // flushes what it can and closes (destructor, move-assignment)
  std::filesystem::path path_;
  int fd_ = -1;
  std::string row_, buffer_;
  std::uint64_t bytes_ = 0;
  std::uint32_t crc_ = 0;
  std::chrono::steady_clock::time_point last_flush_ = std::chrono::steady_clock::now();
};

// `step,time,kinetic,potential,total`
void write_energy_row(CsvFile& f, std::int64_t step, double t, const EnergyBreakdown& e);
// `step,time,id,x,y,vx,vy`, one row per particle (trajectory.csv).
void write_trajectory_rows(CsvFile& f, const Particles& p, std::int64_t step, double t);
// final.csv: `id,x,y,vx,vy`, written atomically.
void write_final_csv(const std::filesystem::path& path, const Particles& p);

// {"external", "collisions", "area", "repulsion"} for summary.json and view.json.
nlohmann::ordered_json toggles_json(const Toggles& t);

// A measured value in 6 significant digits (timings, shares: not state to read
// back), or 9 with `digits`.
std::string measured(double v, int digits = 6);
// A CSV field, quoted if it holds a comma, a quote or a newline.
std::string csv_quote(const std::string& s);

// Writes `text` to `path` through a temporary file and a rename, so a reader never
// sees half of it. With `durable`, the file and then its directory are fsynced
// (checkpoints: the new file survives a crash of the machine, not only of psys).
void write_file_atomically(const std::filesystem::path& path, std::string_view text, bool durable = false);
// fsync of a directory, so that a rename in it is on disk.
void sync_directory(const std::filesystem::path& dir);

}  // namespace psys::cli
