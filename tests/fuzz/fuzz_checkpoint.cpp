// libFuzzer target for the checkpoint decoder. The input is a checkpoint's
// payload: it is framed with a valid header and checksum (seal_checkpoint), so
// that mutations reach the section, count, index and value checks rather than
// stopping at the checksum. Any input must decode or be refused with a
// SceneError; a checkpoint that decodes must encode back to the same bytes.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "psys/checkpoint.hpp"
#include "psys/scene_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string framed = psys::seal_checkpoint(std::string_view(reinterpret_cast<const char*>(data), size));
  try {
    const psys::Checkpoint c = psys::decode_checkpoint(framed, "fuzz");
    if (psys::encode_checkpoint(c) != framed) std::abort();
  } catch (const psys::SceneError&) {
  }
  return 0;
}
