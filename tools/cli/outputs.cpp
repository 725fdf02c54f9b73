#include "cli/outputs.hpp"

#include "cli/options.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <utility>
#include <vector>

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <stdexcept>

namespace psys::cli {

namespace {

std::uint32_t crc_update(std::uint32_t crc, std::string_view bytes) {
  return std::uint32_t(crc32_z(crc, reinterpret_cast<const Bytef*>(bytes.data()), z_size_t(bytes.size())));
}

[[noreturn]] void fail_errno(const std::filesystem::path& path, const char* what) {
  throw std::runtime_error(path.string() + ": " + what + ": " + std::strerror(errno));
}

// Writes `bytes` whole; on an error, the errno (0: none) and in `done` how many
// went out before it.
int write_all(int fd, std::string_view bytes, std::size_t& done) {
  done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return n < 0 ? errno : EIO;
    done += std::size_t(n);
  }
  return 0;
}

constexpr std::size_t kFlushBytes = 1 << 16;

}  // namespace

CsvFile::CsvFile(const std::filesystem::path& path, std::string_view header) : path_(path) {
  fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0) fail_errno(path, "cannot create the file");
  crc_ = crc_update(0, {});
  append(std::string(header) + "\n");
  try {
    flush();  // a file that exists holds at least its header
  } catch (...) {
    ::close(fd_);
    throw;
  }
}

void CsvFile::verify_prefix(const std::filesystem::path& path, std::uint64_t bytes, std::uint32_t crc) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) fail_errno(path, "cannot reopen the file to continue it");
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  std::uint32_t c = crc_update(0, {});
  std::vector<char> chunk(1 << 20);
  std::uint64_t done = 0;
  while (done < bytes) {
    const ssize_t n = ::read(fd, chunk.data(), std::size_t(std::min<std::uint64_t>(chunk.size(), bytes - done)));
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) fail_errno(path, "read failed");
    if (n == 0)
      throw std::runtime_error(path.string() + ": has " + std::to_string(done) + " bytes, the checkpoint saw " +
                               std::to_string(bytes) + " (not this run's file, or cut short)");
    c = crc_update(c, {chunk.data(), std::size_t(n)});
    done += std::uint64_t(n);
  }
  if (c != crc)
    throw std::runtime_error(path.string() + ": its first " + std::to_string(bytes) +
                             " bytes differ from the ones the checkpoint saw (changed since, or another run's)");
}

CsvFile CsvFile::reopen_at(const std::filesystem::path& path, std::uint64_t bytes, std::uint32_t crc) {
  CsvFile f;
  f.path_ = path;
  f.fd_ = ::open(path.c_str(), O_RDWR | O_CLOEXEC);
  if (f.fd_ < 0) fail_errno(path, "cannot reopen the file to continue it");
  if (::ftruncate(f.fd_, off_t(bytes)) != 0) fail_errno(path, "cannot cut back to the checkpoint");
  if (::lseek(f.fd_, off_t(bytes), SEEK_SET) < 0) fail_errno(path, "seek failed");
  f.bytes_ = bytes;
  f.crc_ = crc;
  return f;
}

CsvFile::CsvFile(CsvFile&& o) noexcept
    : path_(std::move(o.path_)),
      fd_(std::exchange(o.fd_, -1)),
      row_(std::move(o.row_)),
      buffer_(std::move(o.buffer_)),
      bytes_(o.bytes_),
      crc_(o.crc_),
      error_(std::move(o.error_)),
      error_reason_(std::move(o.error_reason_)),
      last_flush_(o.last_flush_) {}

CsvFile& CsvFile::operator=(CsvFile&& o) noexcept {
  if (this != &o) {
    release();
    path_ = std::move(o.path_);
    fd_ = std::exchange(o.fd_, -1);
    row_ = std::move(o.row_);
    buffer_ = std::move(o.buffer_);
    bytes_ = o.bytes_;
    crc_ = o.crc_;
    error_ = std::move(o.error_);
    error_reason_ = std::move(o.error_reason_);
    last_flush_ = o.last_flush_;
  }
  return *this;
}

CsvFile::~CsvFile() { release(); }

void CsvFile::release() noexcept {
  if (fd_ < 0) return;
  try {
    flush();
  } catch (...) {  // nowhere to report it from here; close() does
  }
  ::close(fd_);
  fd_ = -1;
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

void CsvFile::append(std::string_view text) {
  buffer_ += text;
  bytes_ += text.size();
  crc_ = crc_update(crc_, text);
}

void CsvFile::end_row() {
  if (!error_.empty()) {  // a file that failed takes no more rows
    row_.clear();
    return;
  }
  row_ += '\n';
  append(row_);
  row_.clear();
  // Flushed at 64 KiB or a second after the last flush: a reader (tail -f) or a
  // run killed outright misses at most a second of rows.
  if (buffer_.size() >= kFlushBytes || std::chrono::steady_clock::now() - last_flush_ > std::chrono::seconds(1))
    flush();
}

void CsvFile::flush(bool durable) {
  if (fd_ < 0) return;
  if (!error_.empty()) throw OutputWriteError(error_, error_reason_);
  std::size_t done = 0;
  if (const int err = write_all(fd_, buffer_, done); err != 0) fail("write failed", err, done);
  buffer_.clear();
  last_flush_ = std::chrono::steady_clock::now();
  if (durable && ::fsync(fd_) != 0) fail("fsync failed", errno, 0);
}

void CsvFile::fail(const char* what, int err, std::size_t done) {
  // The buffer holds whole rows and went out from a row's end: the file is cut
  // back to the end of the last row that went out whole.
  const std::uint64_t start = bytes_ - buffer_.size();
  const std::size_t last_newline = std::string_view(buffer_).substr(0, done).rfind('\n');
  const std::uint64_t keep = start + (last_newline == std::string_view::npos ? 0 : last_newline + 1);
  const std::string cut = ::ftruncate(fd_, off_t(keep)) == 0
                              ? "it ends at its last whole row, byte " + std::to_string(keep)
                              : std::string("could not cut it back to its last whole row: ") + std::strerror(errno);
  error_reason_ = std::string(what) + ": " + std::strerror(err);
  error_ = path_.string() + ": " + error_reason_ + " (" + cut + "; nothing more is written to it)";
  buffer_.clear();
  row_.clear();
  throw OutputWriteError(error_, error_reason_);
}

void CsvFile::close(bool durable) {
  if (fd_ < 0) return;
  const int fd = fd_;
  try {
    flush(durable);
  } catch (...) {
    ::close(fd);
    fd_ = -1;
    throw;
  }
  fd_ = -1;
  if (::close(fd) != 0) {
    error_reason_ = std::string("write failed: ") + std::strerror(errno);
    error_ = path_.string() + ": " + error_reason_;
    throw OutputWriteError(error_, error_reason_);
  }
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
  const std::filesystem::path tmp = temporary_path(path);
  try {
    CsvFile f(tmp, "id,x,y,vx,vy");
    for (Index i : by_id(p)) particle_fields(f, p, i);
    f.close(true);
    std::filesystem::rename(tmp, path);
  } catch (const std::exception& e) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    const auto* w = dynamic_cast<const OutputWriteError*>(&e);
    const std::string why = w ? w->reason() : e.what();
    throw OutputWriteError(path.string() + ": cannot write the file (" + why + ")", why);
  }
  sync_directory(path.parent_path());
}

nlohmann::ordered_json energy_json(const EnergyBreakdown& e) {
  nlohmann::ordered_json j;
  j["kinetic"] = e.kinetic;
  j["potential"] = e.potential_total();
  j["total"] = e.total();
  nlohmann::ordered_json by_kind;
  for (ForceKind k : kAllForceKinds) by_kind[std::string(to_string(k))] = e.potential[int(k)];
  j["potential_by_force"] = by_kind;
  return j;
}

nlohmann::ordered_json solver_json(const Simulation& sim) {
  const ImplicitSettings& o = sim.options().implicit;
  const Parameters& p = sim.scene().params;
  const SolverSummary& ss = sim.solver_summary();
  const SolveReport* last = sim.last_solve();
  return {{"preconditioner", to_string(o.preconditioner)},
          {"preconditioner_used",
           last && sim.steps_taken() > 0 ? to_string(last->preconditioner) : to_string(o.preconditioner)},
          {"newton_iterations", o.newton_iterations == kNewtonAuto ? nlohmann::ordered_json("auto")
                                                                   : nlohmann::ordered_json(o.newton_iterations)},
          {"newton_tolerance", o.newton_tolerance},
          {"matrix_precision", o.single_precision_matrix ? "float" : "double"},
          {"warm_start", to_string(o.warm_start)},
          {"cg_tolerance", p.cg_tolerance},
          {"cg_max_iterations", p.cg_max_iterations},
          {"cg_iterations_mean", ss.mean_cg_iterations()},
          {"cg_iterations_max", ss.max_cg_iterations},
          {"cg_iterations_total", ss.cg_iterations},
          {"linear_solves", ss.newton_iterations},
          {"linear_solves_mean", ss.mean_linear_solves()},
          {"linear_solves_max", ss.max_linear_solves},
          {"line_search_evaluations", ss.line_search_evaluations},
          {"line_search_evaluations_mean", ss.mean_line_search_evaluations()},
          {"newton_unconverged_steps", ss.newton_unconverged_steps},
          {"unconverged_steps", ss.unconverged_steps},
          {"worst_relative_residual", ss.worst_residual}};
}

nlohmann::ordered_json toggles_json(const Toggles& t) {
  nlohmann::ordered_json j = nlohmann::ordered_json::object();
  for (const ToggleInfo& info : toggle_table()) {
    const int v = info.get(t);
    j[std::string(info.name)] =
        info.on_off() ? nlohmann::ordered_json(v != 0) : nlohmann::ordered_json(std::string(info.choice(v)));
  }
  return j;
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

namespace {
// The nearest ancestor of `path` that exists must be a directory.
void check_ancestors(const std::string& option, const std::filesystem::path& path, bool parent_must_exist) {
  std::error_code ec;
  const std::filesystem::path parent = std::filesystem::absolute(path, ec).parent_path();
  for (std::filesystem::path p = parent;; p = p.parent_path()) {
    const auto st = std::filesystem::status(p, ec);
    if (std::filesystem::exists(st)) {
      if (!std::filesystem::is_directory(st)) bad_option(option, p.string() + " is not a directory");
      if (parent_must_exist && p != parent) bad_option(option, "the directory " + parent.string() + " does not exist");
      return;
    }
    if (p == p.root_path() || p.empty()) return;
  }
}

[[noreturn]] void cannot_write(const std::string& option, const std::filesystem::path& path, int err) {
  bad_option(option, path.string() + ": cannot be written there (" + std::strerror(err) + ")");
}

// Creating what the command will create, and removing it at once, is the only
// check that sees every way a path fails (a read-only file system, an immutable
// directory, /proc, a name too long): permission bits say nothing for root.
// `path` does not exist; `directory`: it will be a directory, else a file written
// through its temporary_path. Components below the first missing one are only
// checked for length (creating them would need the first). Errors name `named`
// (default: `path`).
void probe_create(const std::string& option, const std::filesystem::path& path, bool directory,
                  std::filesystem::path named = {}) {
  if (named.empty()) named = path;
  std::error_code ec;
  std::filesystem::path first = path;  // the first missing component on the way to `path`
  while (first.has_relative_path() && !std::filesystem::exists(first.parent_path(), ec)) first = first.parent_path();
  if (first == path && !directory) {
    const std::filesystem::path tmp = temporary_path(path);
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd < 0 && errno != EEXIST) cannot_write(option, named, errno);
    if (fd >= 0) ::close(fd), ::unlink(tmp.c_str());
    return;
  }
  if (::mkdir(first.c_str(), 0755) != 0) {
    if (errno != EEXIST) cannot_write(option, named, errno);
  } else {
    ::rmdir(first.c_str());
  }
  const long name_max = ::pathconf(first.parent_path().c_str(), _PC_NAME_MAX);
  if (name_max <= 0) return;
  for (const auto& part : path.lexically_relative(first.parent_path()))
    if (part.string().size() > std::size_t(name_max)) cannot_write(option, named, ENAMETOOLONG);
  if (!directory && temporary_path(path.filename()).string().size() > std::size_t(name_max))
    cannot_write(option, named, ENAMETOOLONG);
}

// An existing file the command replaces (or appends to, energy.csv on --resume):
// a regular file it can open for writing (not immutable, not on a read-only file
// system), in a directory where its temporary can be created.
void probe_replace(const std::string& option, const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    bad_option(option, path.string() + " exists and is not a regular file (psys would replace it)");
  const int fd = ::open(path.c_str(), O_WRONLY | O_CLOEXEC);
  if (fd < 0) cannot_write(option, path, errno);
  ::close(fd);
  probe_create(option, path.parent_path() / ".psys-probe", false, path);
}
}  // namespace

void check_output_file(const std::string& option, const std::filesystem::path& path, bool parent_must_exist) {
  if (path.empty()) bad_option(option, "empty path (give a file name)");
  check_ancestors(option, path, parent_must_exist);
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) bad_option(option, path.string() + " is a directory (give a file name)");
  const std::filesystem::path p = std::filesystem::absolute(path, ec);
  if (std::filesystem::exists(std::filesystem::symlink_status(p, ec)))
    probe_replace(option, p);
  else
    probe_create(option, p, false);
}

std::filesystem::path default_output_dir(const std::string& prefix, const std::string& scene_name) {
  std::string safe;
  for (const char c : scene_name)
    safe += std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.' ? c : '_';
  if (safe.empty() || safe.find_first_not_of('.') == std::string::npos) safe = "scene";
  return std::filesystem::path("out") / (prefix + "-" + safe);
}

void check_output_dir(const std::string& option, const std::filesystem::path& dir,
                      const std::vector<std::string_view>& files) {
  check_ancestors(option, dir, false);
  std::error_code ec;
  const std::filesystem::path d = std::filesystem::absolute(dir, ec);
  const auto st = std::filesystem::status(d, ec);
  if (!std::filesystem::exists(st)) return probe_create(option, d, true);
  if (!std::filesystem::is_directory(st)) bad_option(option, dir.string() + " exists and is not a directory");
  for (std::string_view f : files)
    if (std::filesystem::is_directory(dir / f, ec))
      bad_option(option, (dir / f).string() + " is a directory where psys writes a file");
  probe_create(option, d / ".psys-probe", false, dir);
  for (std::string_view f : files)
    if (std::filesystem::exists(std::filesystem::symlink_status(d / f, ec))) probe_replace(option, d / f);
}

namespace {
std::filesystem::path canonical_path(const std::filesystem::path& p) {
  std::error_code ec;
  std::filesystem::path c = std::filesystem::weakly_canonical(std::filesystem::absolute(p, ec), ec);
  if (ec) c = std::filesystem::absolute(p).lexically_normal();
  return c.has_filename() ? c : c.parent_path();  // o/ is o
}
// `inner` is `outer` or lies below it (both canonical).
bool within(const std::filesystem::path& inner, const std::filesystem::path& outer) {
  auto i = inner.begin();
  for (auto o = outer.begin(); o != outer.end(); ++o, ++i)
    if (i == inner.end() || *i != *o) return false;
  return true;
}
}  // namespace

void check_output_conflicts(const OutputPaths& paths) {
  auto refuse = [](const std::string& option, const std::filesystem::path& p, const std::string& what) {
    bad_option(option, p.string() + " " + what);
  };
  for (std::size_t k = 0; k < paths.files.size(); ++k) {
    const auto& [option, file] = paths.files[k];
    const std::filesystem::path f = canonical_path(file);
    for (const auto* inputs : {&paths.inputs, &paths.scene_inputs})
      for (const auto& [in_option, in] : *inputs)
        if (f == canonical_path(in)) refuse(option, file, "is the input " + in_option + " (psys would replace it)");
    for (std::size_t j = 0; j < k; ++j)
      if (f == canonical_path(paths.files[j].second))
        refuse(option, file, "is also the output of " + paths.files[j].first);
    for (const OutputPaths::Dir& d : paths.dirs)
      if (within(f, canonical_path(d.path)))
        refuse(option, file, "lies in the output directory of " + d.option + " (give a file outside it)");
  }
  for (std::size_t k = 0; k < paths.dirs.size(); ++k) {
    const OutputPaths::Dir& d = paths.dirs[k];
    const std::filesystem::path c = canonical_path(d.path);
    for (std::size_t j = 0; j < k; ++j)
      if (c == canonical_path(paths.dirs[j].path))
        refuse(d.option, d.path, "is also the output directory of " + paths.dirs[j].option);
    for (const auto& [in_option, in] : paths.scene_inputs)
      for (std::string_view f : d.files)
        if (canonical_path(in) == canonical_path(c / f))
          refuse(d.option, d.path,
                 "holds the input of " + in_option + " as " + std::string(f) + " (psys would replace it)");
  }
}

}  // namespace psys::cli
