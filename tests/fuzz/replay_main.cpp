// A main() for a libFuzzer target built without libFuzzer (the ordinary suite):
// runs LLVMFuzzerTestOneInput on every file of the directories (or files) given,
// as `FUZZER DIR...` would. A crash is the target's abort; prints how many ran.
//
//   REPLAY DIR|FILE...        replay
//   REPLAY --write-seeds DIR  the target's seed corpus, if it makes one
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size);
// `--write-seeds DIR`: a target that defines it writes its seed corpus there.
extern "C" __attribute__((weak)) int psys_fuzz_write_seeds(const char* dir);

int main(int argc, char** argv) {
  namespace fs = std::filesystem;
  if (argc == 3 && std::string(argv[1]) == "--write-seeds" && psys_fuzz_write_seeds)
    return psys_fuzz_write_seeds(fs::absolute(argv[2]).c_str());
  // Every path first, absolute: a target may change its working directory.
  std::vector<fs::path> files;
  for (int i = 1; i < argc; ++i) {
    const fs::path p = fs::absolute(argv[i]);
    if (fs::is_directory(p)) {
      for (const auto& e : fs::directory_iterator(p))
        if (e.is_regular_file()) files.push_back(e.path());
    } else {
      files.push_back(p);
    }
  }
  std::sort(files.begin(), files.end());
  for (const fs::path& f : files) {
    std::ifstream in(f, std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::fprintf(stderr, "%s\n", f.string().c_str());
    LLVMFuzzerTestOneInput(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size());
  }
  std::printf("replayed %zu inputs\n", files.size());
  return files.empty() ? 1 : 0;
}
