// ParaView export (`psys run --vtk DIR`): one VTK XML PolyData file (.vtp) per
// frame and a .pvd collection that lists the frames with their times.
//
// A frame holds the particles as points (x, y, 0) with one vertex cell each (so
// they show without a glyph filter), every spring as a line and every triangle as
// a polygon, indexing the points in scene order. Point data: velocity and force
// (3 components, z = 0), mass, radius, locked (UInt8) and id (Int64: the particle's
// stable id, so ParaView can follow particles when the arrays are reordered).
// Field data: TimeValue (the time, which ParaView shows when a single file is
// opened) and step.
//
// The data are raw binary in one appended block per array (format version 1.0,
// header_type UInt64, the machine's byte order), so a frame is 113 bytes per
// particle (89 without forces) plus 24 per spring and 32 per triangle and about
// 2 kB of XML, written without formatting any value. Every file is written to a temporary file and renamed into place:
// a reader (ParaView reloading while the run goes on) never sees half a file, and the .pvd only ever lists frames that
// are complete.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include "psys/math.hpp"
#include "psys/scene.hpp"

namespace psys::cli {

class VtkSeries {
 public:
  // Creates `dir` if missing and writes an empty collection dir/<collection>.pvd
  // at once, so an unusable directory is reported before a run starts. Throws
  // std::runtime_error naming the path if the directory cannot be created or
  // written; std::invalid_argument if `collection` is empty or has a '/'.
  explicit VtkSeries(std::filesystem::path dir, std::string collection = "series");

  // Writes frame k = frames() as dir/frame_%06d.vtp (more digits past 999999),
  // then rewrites the .pvd with every frame so far. `forces` is the total force on
  // every particle in scene order, or empty to leave the force array out. Throws
  // std::runtime_error naming the file on a write error (the frame is then not
  // counted), std::invalid_argument if `forces` or the particle arrays do not
  // match the particle count.
  void write_frame(const Scene& scene, std::span<const Vec2> forces, std::int64_t step, double time);

  // A resumed run: frames 0 .. times.size() - 1 are already in the directory, at
  // these times (the run that wrote the checkpoint made them). The collection is
  // rewritten to list them, and the next frame continues the numbering.
  void continue_after(std::span<const double> times);

  std::size_t frames() const { return frames_; }
  const std::filesystem::path& dir() const { return dir_; }
  std::filesystem::path collection_path() const { return dir_ / collection_file_; }
  // "frame_000042.vtp" for k = 42.
  static std::string frame_file(std::size_t k);

 private:
  void write_collection();
  static std::string entry(std::size_t k, double time);  // the collection's DataSet line of frame k

  std::filesystem::path dir_;
  std::string collection_file_;  // "<collection>.pvd"
  std::string entries_;          // the collection's DataSet lines so far
  std::size_t frames_ = 0;
};

// Writes one frame as a .vtp file at `path` (atomically), as VtkSeries does.
void write_vtp(const std::filesystem::path& path, const Scene& scene, std::span<const Vec2> forces, std::int64_t step,
               double time);

}  // namespace psys::cli
