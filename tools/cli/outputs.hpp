// The files `psys run --out DIR` writes: energy.csv, final.csv, trajectory.csv
// (CSV, doubles in shortest round-trip form, so they read back bit-exact) and
// summary.json.
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>

#include "psys/forces.hpp"
#include "psys/scene.hpp"

namespace psys::cli {

// A buffered CSV file. Rows are built with field() and ended with end_row().
class CsvFile {
 public:
  CsvFile() = default;
  CsvFile(const std::filesystem::path& path, std::string_view header);
  bool is_open() const { return out_.is_open(); }
  CsvFile& field(double v);
  CsvFile& field(std::int64_t v);
  void end_row();
  // Flushes and closes; throws if anything failed to write.
  void close();

 private:
  void separator();
  std::filesystem::path path_;
  std::ofstream out_;
  std::string row_;
};

// `step,time,kinetic,potential,total`
void write_energy_row(CsvFile& f, std::int64_t step, double t, const EnergyBreakdown& e);
// `step,time,id,x,y,vx,vy`, one row per particle (trajectory.csv).
void write_trajectory_rows(CsvFile& f, const Particles& p, std::int64_t step, double t);
// final.csv: `id,x,y,vx,vy`, written atomically.
void write_final_csv(const std::filesystem::path& path, const Particles& p);

// A measured value in 6 significant digits (timings, shares: not state to read
// back), or 9 with `digits`.
std::string measured(double v, int digits = 6);
// A CSV field, quoted if it holds a comma, a quote or a newline.
std::string csv_quote(const std::string& s);

// Writes `text` to `path` through a temporary file and a rename, so a reader never
// sees half of it.
void write_file_atomically(const std::filesystem::path& path, const std::string& text);

}  // namespace psys::cli
