#include "cli/vtk_output.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <stdexcept>
#include <string_view>
#include <system_error>

#include "psys/atomic_file.hpp"

namespace psys::cli {

namespace fs = std::filesystem;

namespace {

static_assert(std::endian::native == std::endian::little || std::endian::native == std::endian::big,
              "VTK files are either little- or big-endian");
// Raw data go out in memory order; the header says which order that is.
constexpr std::string_view kByteOrder = std::endian::native == std::endian::little ? "LittleEndian" : "BigEndian";

// Appends make(0), ..., make(n - 1), each a T, straight into the file's buffer.
template <class T, class Make>
void put_each(AtomicFile& f, std::size_t n, Make make) {
  constexpr std::size_t kChunk = std::size_t{1} << 14;  // items formatted per reserve()
  for (std::size_t i = 0; i < n;) {
    const std::size_t m = std::min(n - i, kChunk);
    char* out = f.reserve(m * sizeof(T));
    for (std::size_t k = 0; k < m; ++k, out += sizeof(T)) {
      const T item = make(i + k);
      std::memcpy(out, &item, sizeof(T));
    }
    f.advance(m * sizeof(T));
    i += m;
  }
}

// One DataArray of the appended section. Its block is a UInt64 byte count followed
// by the values; `offset` counts from the byte after the section's '_'.
struct Block {
  std::string_view name, type;
  int components;
  std::uint64_t tuples, value_bytes;
  std::uint64_t offset = 0;
  std::uint64_t bytes() const { return tuples * std::uint64_t(components) * value_bytes; }
};

void append_number(std::string& s, std::uint64_t v) {
  char buf[24];
  s.append(buf, std::to_chars(buf, buf + sizeof buf, v).ptr);
}

void append_array(std::string& xml, std::string_view indent, const Block& b, bool field_data) {
  xml += indent;
  xml += "<DataArray type=\"";
  xml += b.type;
  xml += "\" Name=\"";
  xml += b.name;
  xml += '"';
  if (b.components != 1) {
    xml += " NumberOfComponents=\"";
    append_number(xml, std::uint64_t(b.components));
    xml += '"';
  }
  if (field_data) {  // field data has no point count to take the length from
    xml += " NumberOfTuples=\"";
    append_number(xml, b.tuples);
    xml += '"';
  }
  xml += " format=\"appended\" offset=\"";
  append_number(xml, b.offset);
  xml += "\"/>\n";
}

using Xyz = std::array<double, 3>;

void check_sizes(const Scene& scene, std::span<const Vec2> forces) {
  const auto& p = scene.particles;
  const std::size_t n = p.x.size();
  if (p.v.size() != n || p.mass.size() != n || p.radius.size() != n || p.locked.size() != n || p.id.size() != n)
    throw std::invalid_argument("VTK export: the particle arrays of the scene differ in length");
  if (!forces.empty() && forces.size() != n)
    throw std::invalid_argument("VTK export: " + std::to_string(forces.size()) + " forces for " + std::to_string(n) +
                                " particles");
}

void write_frame_file(const fs::path& path, const Scene& scene, std::span<const Vec2> forces, std::int64_t step,
                      double time) {
  check_sizes(scene, forces);
  const Particles& p = scene.particles;
  const std::uint64_t n = p.x.size();
  const std::uint64_t springs = scene.springs.ij.size();
  const std::uint64_t triangles = scene.triangles.ijk.size();
  const bool with_forces = !forces.empty();

  // Every array in the order its block is written. Cell arrays are Int64, as VTK
  // writes them itself; XML cell offsets are each cell's end.
  enum : std::size_t { kTime, kStep, kVelocity, kForce, kMass, kRadius, kLocked, kId, kPoints };
  enum : std::size_t { kVertConn = kPoints + 1, kVertOff, kLineConn, kLineOff, kStripConn, kStripOff };
  enum : std::size_t { kPolyConn = kStripOff + 1, kPolyOff, kBlocks };
  std::array<Block, kBlocks> b{{
      {"TimeValue", "Float64", 1, 1, 8},
      {"step", "Int64", 1, 1, 8},
      {"velocity", "Float64", 3, n, 8},
      {"force", "Float64", 3, with_forces ? n : 0, 8},
      {"mass", "Float64", 1, n, 8},
      {"radius", "Float64", 1, n, 8},
      {"locked", "UInt8", 1, n, 1},
      {"id", "Int64", 1, n, 8},
      {"Points", "Float64", 3, n, 8},
      {"connectivity", "Int64", 1, n, 8},
      {"offsets", "Int64", 1, n, 8},
      {"connectivity", "Int64", 1, 2 * springs, 8},
      {"offsets", "Int64", 1, springs, 8},
      {"connectivity", "Int64", 1, 0, 8},
      {"offsets", "Int64", 1, 0, 8},
      {"connectivity", "Int64", 1, 3 * triangles, 8},
      {"offsets", "Int64", 1, triangles, 8},
  }};
  std::uint64_t offset = 0;
  for (std::size_t k = 0; k < kBlocks; ++k) {
    if (k == kForce && !with_forces) continue;
    b[k].offset = offset;
    offset += sizeof(std::uint64_t) + b[k].bytes();
  }
  const std::uint64_t data_bytes = offset;

  std::string xml;
  xml.reserve(4096);
  xml += "<?xml version=\"1.0\"?>\n<VTKFile type=\"PolyData\" version=\"1.0\" byte_order=\"";
  xml += kByteOrder;
  xml += "\" header_type=\"UInt64\">\n  <PolyData>\n    <FieldData>\n";
  append_array(xml, "      ", b[kTime], true);
  append_array(xml, "      ", b[kStep], true);
  xml += "    </FieldData>\n    <Piece NumberOfPoints=\"";
  append_number(xml, n);
  xml += "\" NumberOfVerts=\"";
  append_number(xml, n);
  xml += "\" NumberOfLines=\"";
  append_number(xml, springs);
  xml += "\" NumberOfStrips=\"0\" NumberOfPolys=\"";
  append_number(xml, triangles);
  xml += "\">\n      <PointData Vectors=\"velocity\">\n";
  for (std::size_t k = kVelocity; k <= kId; ++k)
    if (k != kForce || with_forces) append_array(xml, "        ", b[k], false);
  xml += "      </PointData>\n      <Points>\n";
  append_array(xml, "        ", b[kPoints], false);
  xml += "      </Points>\n";
  constexpr std::array<std::string_view, 4> cells{"Verts", "Lines", "Strips", "Polys"};
  for (std::size_t c = 0; c < cells.size(); ++c) {
    xml += "      <";
    xml += cells[c];
    xml += ">\n";
    append_array(xml, "        ", b[kVertConn + 2 * c], false);
    append_array(xml, "        ", b[kVertOff + 2 * c], false);
    xml += "      </";
    xml += cells[c];
    xml += ">\n";
  }
  xml += "    </Piece>\n  </PolyData>\n  <AppendedData encoding=\"raw\">\n   _";

  AtomicFile f(path);
  f.put(xml);
  const std::uint64_t data_start = f.size();
  auto header = [&](std::size_t k) { f.put_value<std::uint64_t>(b[k].bytes()); };
  auto xyz = [](std::span<const Vec2> a) { return [a](std::size_t i) { return Xyz{a[i].x(), a[i].y(), 0.0}; }; };

  header(kTime);
  f.put_value(time);
  header(kStep);
  f.put_value(step);
  header(kVelocity);
  put_each<Xyz>(f, n, xyz(p.v));
  if (with_forces) {
    header(kForce);
    put_each<Xyz>(f, n, xyz(forces));
  }
  header(kMass);
  f.put(p.mass.data(), n * sizeof(double));
  header(kRadius);
  f.put(p.radius.data(), n * sizeof(double));
  header(kLocked);
  f.put(p.locked.data(), n);
  header(kId);
  put_each<std::int64_t>(f, n, [&](std::size_t i) { return std::int64_t{p.id[i]}; });
  header(kPoints);
  put_each<Xyz>(f, n, xyz(p.x));

  header(kVertConn);
  put_each<std::int64_t>(f, n, [](std::size_t i) { return std::int64_t(i); });
  header(kVertOff);
  put_each<std::int64_t>(f, n, [](std::size_t i) { return std::int64_t(i + 1); });
  header(kLineConn);
  const auto& ij = scene.springs.ij;
  put_each<std::array<std::int64_t, 2>>(f, springs, [&](std::size_t s) {
    return std::array<std::int64_t, 2>{ij[s][0], ij[s][1]};
  });
  header(kLineOff);
  put_each<std::int64_t>(f, springs, [](std::size_t s) { return std::int64_t(2 * (s + 1)); });
  header(kStripConn);
  header(kStripOff);
  header(kPolyConn);
  const auto& ijk = scene.triangles.ijk;
  put_each<std::array<std::int64_t, 3>>(f, triangles, [&](std::size_t t) {
    return std::array<std::int64_t, 3>{ijk[t][0], ijk[t][1], ijk[t][2]};
  });
  header(kPolyOff);
  put_each<std::int64_t>(f, triangles, [](std::size_t t) { return std::int64_t(3 * (t + 1)); });

  // The offsets in the XML were computed from the same counts; a mismatch here
  // would make every later array unreadable, so refuse to publish the file.
  if (f.size() - data_start != data_bytes)
    throw std::logic_error(path.string() + ": VTK appended data do not match their offsets");
  f.put("\n  </AppendedData>\n</VTKFile>\n");
  f.commit();
}

}  // namespace

void write_vtp(const fs::path& path, const Scene& scene, std::span<const Vec2> forces, std::int64_t step, double time) {
  write_frame_file(path, scene, forces, step, time);
}

VtkSeries::VtkSeries(fs::path dir, std::string collection) : dir_(std::move(dir)) {
  if (collection.empty() || collection.find('/') != std::string::npos)
    throw std::invalid_argument("VTK collection name '" + collection + "' must be a file name");
  collection_file_ = collection.ends_with(".pvd") ? collection : collection + ".pvd";
  std::error_code ec;
  fs::create_directories(dir_, ec);
  if (ec) throw std::runtime_error(dir_.string() + ": cannot create the directory (" + ec.message() + ")");
  if (!fs::is_directory(dir_, ec)) throw std::runtime_error(dir_.string() + ": not a directory");
  write_collection();
}

std::string VtkSeries::frame_file(std::size_t k) {
  char digits[24];
  const auto end = std::to_chars(digits, digits + sizeof digits, k).ptr;
  const std::size_t len = static_cast<std::size_t>(end - digits);
  std::string name = "frame_";
  if (len < 6) name.append(6 - len, '0');
  name.append(digits, end);
  name += ".vtp";
  return name;
}

void VtkSeries::write_frame(const Scene& scene, std::span<const Vec2> forces, std::int64_t step, double time) {
  // The frame is in place before the collection names it.
  write_frame_file(dir_ / frame_file(frames_), scene, forces, step, time);
  const std::string line = entry(frames_, time);
  entries_ += line;
  try {
    write_collection();
  } catch (...) {
    entries_.resize(entries_.size() - line.size());
    throw;
  }
  ++frames_;
}

std::string VtkSeries::entry(std::size_t k, double time) {
  char t[32];
  return "    <DataSet timestep=\"" + std::string(t, std::to_chars(t, t + sizeof t, time).ptr) +  // shortest exact form
         "\" group=\"\" part=\"0\" file=\"" + frame_file(k) + "\"/>\n";
}

void VtkSeries::continue_after(std::span<const double> times) {
  entries_.clear();
  for (std::size_t k = 0; k < times.size(); ++k) entries_ += entry(k, times[k]);
  frames_ = times.size();
  write_collection();
}

// Rewritten whole each frame (a few dozen bytes per frame) so that it is a valid
// collection at every moment, even if the run is killed.
void VtkSeries::write_collection() {
  AtomicFile f(collection_path());
  f.put("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"");
  f.put(kByteOrder);
  f.put("\">\n  <Collection>\n");
  f.put(entries_);
  f.put("  </Collection>\n</VTKFile>\n");
  f.commit();
}

}  // namespace psys::cli
