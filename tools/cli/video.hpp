// The assembly of a run's rendered frames (cli/render.hpp) into a video: MP4 or
// animated GIF, with ffmpeg (run as a child process) when it is installed.
#pragma once

#include <filesystem>
#include <optional>
#include <string>

namespace psys::cli {

// ffmpeg's path if it is on PATH.
std::optional<std::filesystem::path> find_ffmpeg();

// Assembles frames_dir/frame_%06d.png (numbered consecutively from any start)
// into `out` at `fps` frames per second with ffmpeg: .mp4 as H.264 (libx264, or
// MPEG-4 part 2 if this ffmpeg lacks libx264), yuv420p, padded to even width and
// height; .gif with a palette made from the frames (palettegen/paletteuse). The
// video is written through a temporary file and a rename. Returns false with the
// reason in `why` if ffmpeg is not on PATH, there are no frames, the numbering has
// a gap, the extension is neither, or ffmpeg fails (the tail of its stderr).
bool assemble_video(const std::filesystem::path& frames_dir, const std::filesystem::path& out, int fps,
                    std::string& why);

}  // namespace psys::cli
