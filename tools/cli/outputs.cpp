#include "cli/outputs.hpp"

#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <stdexcept>

namespace psys::cli {

CsvFile::CsvFile(const std::filesystem::path& path, std::string_view header) : path_(path) {
  out_.open(path, std::ios::binary | std::ios::trunc);
  if (!out_) throw std::runtime_error(path.string() + ": cannot create the file");
  out_ << header << '\n';
}

void CsvFile::separator() {
  if (!row_.empty()) row_ += ',';
}

CsvFile& CsvFile::field(double v) {
  separator();
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);  // shortest form that reads back exactly
  row_.append(buf, r.ptr);
  return *this;
}

CsvFile& CsvFile::field(std::int64_t v) {
  separator();
  char buf[24];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  row_.append(buf, r.ptr);
  return *this;
}

void CsvFile::end_row() {
  row_ += '\n';
  out_.write(row_.data(), static_cast<std::streamsize>(row_.size()));
  row_.clear();
}

void CsvFile::close() {
  if (!out_.is_open()) return;
  out_.flush();
  const bool ok = static_cast<bool>(out_);
  out_.close();
  if (!ok) throw std::runtime_error(path_.string() + ": write failed");
}

void write_energy_row(CsvFile& f, std::int64_t step, double t, const EnergyBreakdown& e) {
  f.field(step).field(t).field(e.kinetic).field(e.potential_total()).field(e.total()).end_row();
}

namespace {
void particle_fields(CsvFile& f, const Particles& p, Index i) {
  f.field(std::int64_t{p.id[i]}).field(p.x[i].x()).field(p.x[i].y()).field(p.v[i].x()).field(p.v[i].y()).end_row();
}

// Particle indices in increasing id: rows stay in the user's order when the
// simulation has reordered its arrays.
std::vector<Index> by_id(const Particles& p) {
  std::vector<Index> order(p.x.size());
  for (Index i = 0; i < p.size(); ++i) order[i] = i;
  if (!std::is_sorted(p.id.begin(), p.id.end()))
    std::sort(order.begin(), order.end(), [&](Index a, Index b) { return p.id[a] < p.id[b]; });
  return order;
}
}  // namespace

void write_trajectory_rows(CsvFile& f, const Particles& p, std::int64_t step, double t) {
  for (Index i : by_id(p)) particle_fields(f.field(step).field(t), p, i);
}

void write_final_csv(const std::filesystem::path& path, const Particles& p) {
  std::filesystem::path tmp = path;
  tmp += ".tmp";
  CsvFile f(tmp, "id,x,y,vx,vy");
  for (Index i : by_id(p)) particle_fields(f, p, i);
  f.close();
  std::filesystem::rename(tmp, path);
}

std::string measured(double v, int digits) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.*g", digits, v);
  return buf;
}

std::string csv_quote(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

void write_file_atomically(const std::filesystem::path& path, const std::string& text) {
  std::filesystem::path tmp = path;
  tmp += ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << text;
    out.flush();
    if (!out) throw std::runtime_error(path.string() + ": write failed");
  }
  std::filesystem::rename(tmp, path);
}

}  // namespace psys::cli
