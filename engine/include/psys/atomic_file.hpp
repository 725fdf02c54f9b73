// Files written whole or not at all. Every output that replaces a file (scene
// files, summaries, checkpoints, final.csv, ParaView frames, PNG frames) goes
// through here, so that a failed or interrupted write never leaves a half file
// in the reader's place, nor a temporary beside it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string_view>
#include <vector>

namespace psys {

// PATH.tmp.PID: where a file is written before it is renamed over PATH. The pid
// keeps two processes writing the same path from sharing a temporary.
std::filesystem::path temporary_path(const std::filesystem::path& path);

// AtomicFile's buffer at most (what writing a large file holds besides its data).
inline constexpr std::size_t kAtomicFileBufferBytes = std::size_t{1} << 22;

// A file written through temporary_path(path) and renamed over `path` by
// commit(). Destroyed without a successful commit() (an exception, a failed
// rename onto a directory) it removes the temporary. Bytes collect in a buffer
// and go out in large write() calls; large blocks go straight from memory.
// Errors are std::runtime_error naming `path` and the reason.
class AtomicFile {
 public:
  explicit AtomicFile(std::filesystem::path path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  void put(const void* data, std::size_t n);
  void put(std::string_view s) { put(s.data(), s.size()); }
  template <class T>
  void put_value(const T& v) {
    put(&v, sizeof v);
  }
  // Room for at least `n` bytes at the end of the buffer (flushing first if
  // needed), for a caller that formats in place; advance() commits them.
  char* reserve(std::size_t n);
  void advance(std::size_t n) { used_ += n; }
  std::size_t room() const { return buf_.size() - used_; }
  // Bytes put so far.
  std::uint64_t size() const { return written_ + used_; }
  // Writes what is buffered, closes, and renames into place; `durable`: fsync the
  // file before and its directory after, so that it survives a power cut.
  void commit(bool durable = false);

 private:
  void flush();
  void write_all(const char* p, std::size_t n);
  [[noreturn]] void fail(const std::string& what, int err) const;

  std::filesystem::path path_, tmp_;
  std::vector<char> buf_;
  int fd_ = -1;
  std::size_t used_ = 0;
  std::uint64_t written_ = 0;
  bool committed_ = false;
};

// `text` as the whole content of `path`, atomically (AtomicFile).
void write_file_atomically(const std::filesystem::path& path, std::string_view text, bool durable = false);
// fsync of a directory: a rename or a new file in it is on disk.
void sync_directory(const std::filesystem::path& dir);

}  // namespace psys
