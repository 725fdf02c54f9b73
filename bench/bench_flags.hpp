// The --psys_* flags of the benchmark binaries that have their own main, mixed
// freely with Google Benchmark's own --benchmark_* flags.
#pragma once

#include <benchmark/benchmark.h>

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace psys::bench {

// "1000,10000" -> {1000, 10000}.
inline std::vector<std::int64_t> parse_list(std::string_view s) {
  std::vector<std::int64_t> out;
  while (!s.empty()) {
    const auto comma = s.find(',');
    out.push_back(std::stoll(std::string(s.substr(0, comma))));
    s = comma == std::string_view::npos ? std::string_view{} : s.substr(comma + 1);
  }
  return out;
}

// The text after `flag` if `arg` starts with it ("--psys_leaf=" and "--psys_leaf=20" -> "20").
inline std::optional<std::string_view> flag_value(std::string_view arg, std::string_view flag) {
  if (arg.substr(0, flag.size()) == flag) return arg.substr(flag.size());
  return std::nullopt;
}

struct PsysFlags {
  std::vector<std::int64_t> sizes;    // --psys_sizes=a,b,...
  std::vector<std::int64_t> threads;  // --psys_threads=a,b,...
  bool pin = false;                   // --psys_pin
};

// Takes the common flags into `flags`, and any argument `extra(arg)` returns true
// for; returns the others (argv[0] first), for benchmark::Initialize.
template <class Extra>
std::vector<char*> parse_psys_flags(int argc, char** argv, PsysFlags& flags, Extra&& extra) {
  std::vector<char*> rest;
  for (int i = 0; i < argc; ++i) {
    const std::string_view a = argv[i];
    if (a == "--psys_pin")
      flags.pin = true;
    else if (auto v = flag_value(a, "--psys_sizes="))
      flags.sizes = parse_list(*v);
    else if (auto w = flag_value(a, "--psys_threads="))
      flags.threads = parse_list(*w);
    else if (!extra(a))
      rest.push_back(argv[i]);
  }
  return rest;
}

// The start of every benchmark main: the --psys_* flags into `sizes`, `threads`
// and `pin` (left as they are when absent), any argument `extra(arg)` takes, and
// the rest to Google Benchmark. False on an argument nobody recognised.
template <class Extra>
bool initialize(int argc, char** argv, std::vector<std::int64_t>& sizes, std::vector<std::int64_t>& threads, bool& pin,
                Extra&& extra) {
  PsysFlags flags{sizes, threads, pin};
  std::vector<char*> rest = parse_psys_flags(argc, argv, flags, std::forward<Extra>(extra));
  sizes = flags.sizes;
  threads = flags.threads;
  pin = flags.pin;
  int rest_argc = int(rest.size());
  benchmark::Initialize(&rest_argc, rest.data());
  return !benchmark::ReportUnrecognizedArguments(rest_argc, rest.data());
}

}  // namespace psys::bench
