// libFuzzer target for the scene parser and validator (tools/fuzz builds and runs
// it with clang). Any input must either load or be refused with a SceneError; a
// scene that loads must write and read back to the same counts. Anything else (a
// crash, a sanitizer report, another exception) is a bug: save the input under
// tests/fuzz/regressions/, where the FuzzRegressions test replays it.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "psys/scene_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    const psys::Scene s = psys::scene_from_json(text, "fuzz");
    const psys::Scene t = psys::scene_from_json(psys::scene_to_json(s), "fuzz (written back)");
    if (t.particles.size() != s.particles.size() || t.springs.size() != s.springs.size() ||
        t.triangles.size() != s.triangles.size() || t.planes.size() != s.planes.size())
      std::abort();
  } catch (const psys::SceneError&) {
  }
  return 0;
}
