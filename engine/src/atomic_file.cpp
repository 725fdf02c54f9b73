#include "psys/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <string>
#include <system_error>

namespace psys {

namespace {
// Large enough that write() calls cost nothing next to formatting, small enough
// to stay in cache while it is filled.
constexpr std::size_t kBufferBytes = kAtomicFileBufferBytes;
std::string errno_text(int err) { return std::error_code(err, std::generic_category()).message(); }
}  // namespace

std::filesystem::path temporary_path(const std::filesystem::path& path) {
  std::filesystem::path tmp = path;
  tmp += ".tmp." + std::to_string(::getpid());
  return tmp;
}

AtomicFile::AtomicFile(std::filesystem::path path) : path_(std::move(path)), tmp_(temporary_path(path_)) {
  fd_ = ::open(tmp_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);
  if (fd_ < 0) fail("cannot create the file", errno);
}

AtomicFile::~AtomicFile() {
  if (fd_ >= 0) ::close(fd_);
  if (!committed_) ::unlink(tmp_.c_str());
}

void AtomicFile::put(const void* data, std::size_t n) {
  if (buf_.empty()) buf_.resize(std::min(kBufferBytes, std::max<std::size_t>(n, 1 << 16)));
  if (n <= buf_.size() - used_) {
    if (n) std::memcpy(buf_.data() + used_, data, n);
    used_ += n;
    return;
  }
  flush();
  if (n < buf_.size() / 2) return put(data, n);
  if (buf_.size() < kBufferBytes) buf_.resize(kBufferBytes);  // a large file: a full-size buffer from now on
  write_all(static_cast<const char*>(data), n);
  written_ += n;
}

char* AtomicFile::reserve(std::size_t n) {
  if (buf_.size() < std::max(n, kBufferBytes)) {
    flush();
    buf_.resize(std::max(n, kBufferBytes));
  }
  if (buf_.size() - used_ < n) flush();
  return buf_.data() + used_;
}

void AtomicFile::commit(bool durable) {
  flush();
  if (durable && ::fsync(fd_) != 0) fail("fsync failed", errno);
  const int fd = fd_;
  fd_ = -1;
  if (::close(fd) != 0) fail("write failed", errno);
  std::error_code ec;
  std::filesystem::rename(tmp_, path_, ec);  // the destructor removes the temporary if this fails
  if (ec) throw std::runtime_error(path_.string() + ": cannot replace the file (" + ec.message() + ")");
  committed_ = true;
  if (durable) sync_directory(path_.parent_path());
}

void AtomicFile::flush() {
  write_all(buf_.data(), used_);
  written_ += used_;
  used_ = 0;
}

void AtomicFile::write_all(const char* p, std::size_t n) {
  while (n > 0) {
    const ssize_t w = ::write(fd_, p, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) fail("write failed", w < 0 ? errno : EIO);
    p += w;
    n -= static_cast<std::size_t>(w);
  }
}

void AtomicFile::fail(const std::string& what, int err) const {
  throw std::runtime_error(path_.string() + ": " + what + " (" + errno_text(err) + ")");
}

void write_file_atomically(const std::filesystem::path& path, std::string_view text, bool durable) {
  AtomicFile f(path);
  f.put(text);
  f.commit(durable);
}

void sync_directory(const std::filesystem::path& dir) {
  const std::filesystem::path d = dir.empty() ? "." : dir;
  const int fd = ::open(d.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) throw std::runtime_error(d.string() + ": cannot open the directory (" + errno_text(errno) + ")");
  const int r = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  if (r != 0) throw std::runtime_error(d.string() + ": fsync failed (" + errno_text(err) + ")");
}

}  // namespace psys
