// libFuzzer target for the command line itself (tools/fuzz builds and runs it
// with clang; tests/fuzz/replay_main.cpp replays its seeds and regressions in
// the ordinary suite as CliFuzzRegressions).
//
// The input bytes choose an argument vector from psys's own option table (the
// app that main() runs, cli/app.hpp: every subcommand and every option, read
// from CLI11): the subcommand, the options, how each is written (--opt V,
// --opt=V, no value, two values, repeated) and the values, drawn from pools of
// hostile ones (empty, huge, negative, NaN, inf, overflowing integers, unicode,
// bytes that are not UTF-8, files that do not exist, directories, a device, a
// malformed scene, a real and a truncated checkpoint) or taken raw from the
// input. The vector is parsed and checked (check_command_line, cli/app.hpp):
// every command makes its plan, checking its options and inputs, and neither
// simulates nor writes anything (commands.hpp). psys scene, which has no plan
// of its own, runs and writes its small file.
//
// Everything happens in a temporary directory (the working directory, made at
// start): relative paths land there, raw values never contain '/', and the only
// absolute paths are the input pool's (read, never written).
//
// A crash is anything but an exit code: an exception other than the documented
// ones (CLI11's parse errors, SceneError: exit 2), which escapes
// check_command_line, a sanitizer report, a timeout. Sizes are capped by
// rejecting the input (--n above 20 000): building a 20-million-particle preset
// is valid but slow.
//
// PSYS_FUZZ_VERBOSE=1 shows every argument vector and psys's own output.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "cli/app.hpp"
#include "psys/presets.hpp"
#include "psys/scene_io.hpp"

namespace fs = std::filesystem;

namespace {

enum class Kind { value, input, output };

struct Opt {
  std::string name;  // "--steps", "-q", or a positional's name ("SCENE")
  bool positional = false;
  bool takes_value = true;
  Kind kind = Kind::value;
};
struct Sub {
  std::string name;
  std::vector<Opt> options;
};

Kind kind_of(const std::string& name) {
  for (const char* n : {"SCENE", "NAME", "--resume"})
    if (name == n) return Kind::input;
  for (const char* n : {"--out", "-o", "--output", "--trace", "--vtk", "--render", "--video"})
    if (name == n) return Kind::output;
  return Kind::value;
}

// Every subcommand and option of the program, as CLI11 holds them.
std::vector<Sub> option_table() {
  const auto program = psys::cli::make_program();
  std::vector<Sub> table;
  for (CLI::App* sub : program->app.get_subcommands({})) {
    Sub s{sub->get_name(), {}};
    for (const CLI::Option* o : sub->get_options()) {
      const bool takes_value = o->get_expected_max() > 0;  // a flag expects none
      if (!o->nonpositional()) {
        s.options.push_back({o->get_name(), true, true, kind_of(o->get_name())});
        continue;
      }
      for (const std::string& l : o->get_lnames())
        s.options.push_back({"--" + l, false, takes_value, kind_of("--" + l)});
      for (const std::string& n : o->get_snames()) s.options.push_back({"-" + n, false, takes_value, kind_of("-" + n)});
    }
    table.push_back(std::move(s));
  }
  return table;
}

// Values for any option: numbers at and past every range's ends, names the
// options know and do not, lists, ranges, sizes, unicode.
const std::vector<std::string> kValues = {"",
                                          "0",
                                          "1",
                                          "-1",
                                          "2",
                                          "3",
                                          "4",
                                          "5",
                                          "7",
                                          "16",
                                          "100",
                                          "1000",
                                          "1e3",
                                          "1e5",
                                          "1024",
                                          "1025",
                                          "65537",
                                          "2147483647",
                                          "2147483648",
                                          "-2147483649",
                                          "4294967297",
                                          "9223372036854775807",
                                          "9223372036854775808",
                                          "-9223372036854775808",
                                          "18446744073709551616",
                                          "1000000000000",
                                          "1000000000001",
                                          "1e300",
                                          "-1e300",
                                          "1e-300",
                                          "4.9e-324",
                                          "1e-9",
                                          "1e-10",
                                          "10",
                                          "10.5",
                                          "0.001",
                                          "0.5",
                                          "1.5",
                                          "-0",
                                          "-0.0",
                                          "nan",
                                          "-nan",
                                          "NaN",
                                          "inf",
                                          "-inf",
                                          "Infinity",
                                          "0x10",
                                          "1e",
                                          "e5",
                                          "5x",
                                          " 5",
                                          "5 ",
                                          "+5",
                                          "1,2",
                                          "1_000",
                                          "true",
                                          "false",
                                          "on",
                                          "off",
                                          "none",
                                          "center",
                                          "gravity",
                                          "force",
                                          "impulse",
                                          "euler",
                                          "symplectic-euler",
                                          "midpoint",
                                          "verlet",
                                          "implicit-euler",
                                          "rk4",
                                          "auto",
                                          "amg",
                                          "jacobi",
                                          "block-jacobi",
                                          "float",
                                          "double",
                                          "previous",
                                          "extrapolated",
                                          "octagon",
                                          "jelly",
                                          "gas",
                                          "bodies",
                                          "chain",
                                          "single",
                                          "circle",
                                          "triangle",
                                          "origin",
                                          "nosuchpreset",
                                          "800x800",
                                          "16x16",
                                          "15x16",
                                          "16384x16384",
                                          "16385x1",
                                          "0x0",
                                          "-16x16",
                                          "x",
                                          "1x",
                                          "1e2x1e2",
                                          "1e-5:0.1",
                                          "0.1:1e-5",
                                          "0:1",
                                          "1:1",
                                          ":",
                                          "1:",
                                          ":1",
                                          "1:2:3",
                                          "nan:1",
                                          "1e-300:1e300",
                                          "100,300",
                                          "4,4,4,4",
                                          "1,,2",
                                          ",",
                                          "0,1024",
                                          "0,65537",
                                          "verlet,euler",
                                          "euler,",
                                          "verlet,verlet",
                                          "time_step=0.001",
                                          "time_step=nan",
                                          "time_step=1e300",
                                          "time_step=",
                                          "=1",
                                          "=",
                                          "spring_stiffness=-1",
                                          "restitution=2",
                                          "nosuchkey=1",
                                          "time_step=1=2",
                                          "\xc3\xa9",
                                          "\xe6\x97\xa5\xe6\x9c\xac",
                                          "\xf0\x9f\x98\x80",
                                          "\xff\xfe",
                                          "\x01",
                                          "--",
                                          "-",
                                          "--steps",
                                          "-q",
                                          "a\nb",
                                          "x.mp4",
                                          "x.gif",
                                          "x.avi",
                                          "out",
                                          "out.csv",
                                          "adir",
                                          "afile",
                                          std::string(300, '9'),
                                          std::string(5000, 'a')};

// Files to read (SCENE, --resume, NAME): made in the directory at start, plus
// paths that are not files. Read only: these are never given to an output.
const std::vector<std::string> kInputs = {"scene.json",
                                          "bad.json",
                                          "dup.json",
                                          "empty.json",
                                          "ck/checkpoint.bin",
                                          "truncated.bin",
                                          "adir",
                                          "adir/",
                                          "afile",
                                          "nosuch.json",
                                          "nosuch/scene.json",
                                          "afile/scene.json",
                                          ".",
                                          "..",
                                          "/",
                                          "/dev/null",
                                          "/nonexistent/psys/scene.json",
                                          "octagon",
                                          "jelly",
                                          "gas",
                                          "triangle",
                                          "\xc3\xa9.json"};

// Where outputs go: relative, inside the directory.
const std::vector<std::string> kOutputs = {
    "out", "out/",   "o2",       "adir",  "afile", "afile/sub",   "nosuch/deeper/out",
    "ck",  "x.json", "x.csv",    "x.mp4", "x.gif", "adir/x.json", "trace.json",
    ".",   "..",     "\xc3\xa9", "sp ace"};

const std::vector<std::string> kTokens = {"--",  "-",         "---",  "--unknown", "-x",        "--help", "-h",
                                          "=",   "--=",       "-qq",  "--n",       "run",       "scene",  "scale",
                                          "--q", "--steps=5", "-q=1", "--quiet=0", "--no-quiet"};

class Bytes {
 public:
  Bytes(const std::uint8_t* p, std::size_t n) : p_(p), n_(n) {}
  bool empty() const { return n_ == 0; }
  std::uint8_t next() {
    if (n_ == 0) return 0;
    --n_;
    return *p_++;
  }
  // Up to `max` bytes as a value; '/' and NUL replaced, so that it stays in the
  // directory and fits in argv.
  std::string raw(std::size_t max) {
    std::size_t len = next() % (max + 1);
    std::string s;
    while (len-- > 0 && n_ > 0) {
      const char c = char(next());
      s += c == '/' ? '_' : c == '\0' ? '?' : c;
    }
    return s;
  }

 private:
  const std::uint8_t* p_;
  std::size_t n_;
};

template <class V>
const typename V::value_type& pick(const V& v, std::uint8_t b) {
  return v[b % v.size()];
}

std::string value_for(const Opt& o, Bytes& in) {
  const std::uint8_t k = in.next();
  if (k < 24) return in.raw(24);
  if (k < 48 || o.kind == Kind::value) return pick(kValues, in.next());
  return o.kind == Kind::input ? pick(kInputs, in.next()) : pick(kOutputs, in.next());
}

std::vector<std::string> argument_vector(const std::vector<Sub>& table, Bytes& in) {
  std::vector<std::string> args = {"psys"};
  const std::size_t s = in.next() % (table.size() + 1);
  const Sub* sub = s < table.size() ? &table[s] : nullptr;
  if (sub) args.push_back(sub->name);
  std::vector<std::string> last;  // the last option as written, to repeat
  for (int item = 0; item < 16 && !in.empty(); ++item) {
    const std::uint8_t c = in.next();
    if (c % 8 < 5 && sub && !sub->options.empty()) {
      const Opt& o = pick(sub->options, in.next());
      std::vector<std::string> written;
      if (o.positional) {
        written = {value_for(o, in)};
      } else if (!o.takes_value) {
        written = {o.name};
        if (c % 8 == 4) written = {o.name + "=" + pick(kValues, in.next())};  // a flag given a value
      } else {
        switch (in.next() % 6) {
          case 0: written = {o.name}; break;                                      // no value
          case 1: written = {o.name + "=" + value_for(o, in)}; break;             // --opt=V
          case 2: written = {o.name, value_for(o, in), value_for(o, in)}; break;  // two values
          default: written = {o.name, value_for(o, in)};                          // --opt V
        }
      }
      args.insert(args.end(), written.begin(), written.end());
      last = std::move(written);
    } else if (c % 8 == 5 && !last.empty()) {
      args.insert(args.end(), last.begin(), last.end());  // the same option again
    } else if (c % 8 == 6) {
      args.push_back(pick(kTokens, in.next()));
    } else {
      args.push_back(in.raw(24));
    }
  }
  return args;
}

// Sizes that would build large scenes (valid, but slow under the sanitizers).
bool too_large(const std::vector<std::string>& args) {
  for (std::size_t i = 1; i < args.size(); ++i) {
    std::string v;
    if (args[i - 1] == "--n") v = args[i];
    if (args[i].rfind("--n=", 0) == 0) v = args[i].substr(4);
    std::stringstream list(v);
    for (std::string item; std::getline(list, item, ',');) {
      const double n = std::strtod(item.c_str(), nullptr);
      if (n > 20000) return true;
    }
  }
  return false;
}

std::vector<Sub>& table() {
  static std::vector<Sub> t = option_table();
  return t;
}

bool verbose() { return std::getenv("PSYS_FUZZ_VERBOSE") != nullptr; }

// `args` run as the program runs them (set_up's real run, which writes the checkpoint).
int run(const std::vector<std::string>& args) {
  std::vector<const char*> argv;
  for (const std::string& a : args) argv.push_back(a.c_str());
  const auto program = psys::cli::make_program();
  return psys::cli::run_program(*program, int(argv.size()), argv.data());
}

void write_file(const fs::path& p, const std::string& text) { std::ofstream(p, std::ios::binary) << text; }

std::vector<fs::path>& fixture_dirs() {
  static std::vector<fs::path> d;
  return d;
}
std::vector<std::pair<fs::path, std::string>>& fixture_files() {
  static std::vector<std::pair<fs::path, std::string>> f;
  return f;
}

// Back to the directory set_up made, after every input: what an input wrote
// (psys scene's files) must not change what the next one meets, or a crash
// would depend on the inputs before it.
void reset_directory() {
  std::vector<fs::path> extra;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(".", ec); !ec && it != fs::recursive_directory_iterator();
       it.increment(ec)) {
    const fs::path& p = it->path();
    const bool dir = std::find(fixture_dirs().begin(), fixture_dirs().end(), p) != fixture_dirs().end();
    const bool file = std::find_if(fixture_files().begin(), fixture_files().end(),
                                   [&](const auto& f) { return f.first == p; }) != fixture_files().end();
    if (!dir && !file) {
      extra.push_back(p);
      if (it->is_directory()) it.disable_recursion_pending();
    }
  }
  for (const fs::path& p : extra) fs::remove_all(p, ec);
  for (const fs::path& d : fixture_dirs()) {
    if (!fs::is_directory(d)) fs::remove_all(d, ec);
    fs::create_directories(d, ec);
  }
  for (const auto& [p, text] : fixture_files()) {
    if (fs::is_directory(p)) fs::remove_all(p, ec);
    // Rewritten only if changed: rewriting a file in place costs a flush to disk (ext4).
    std::ifstream in(p, std::ios::binary);
    if (!in || std::string((std::istreambuf_iterator<char>(in)), {}) != text) write_file(p, text);
  }
}

// The directory and its files, once.
void set_up() {
  static bool done = false;
  if (done) return;
  done = true;
  std::string tmpl = (fs::temp_directory_path() / "psys_fuzz_cli.XXXXXX").string();
  if (!::mkdtemp(tmpl.data()) || ::chdir(tmpl.c_str()) != 0) {
    std::perror("psys_fuzz_cli: temporary directory");
    std::abort();
  }
  static fs::path dir = tmpl;
  std::atexit([] {  // at a normal exit (a crash leaves it to look at)
    std::error_code ec;
    fs::remove_all(dir, ec);
  });
  write_file("scene.json", psys::scene_to_json(*psys::make_preset("triangle", {})));
  write_file("bad.json", "{\"particles\": [");
  write_file("dup.json", "{\"name\": \"a\", \"name\": \"b\", \"particles\": []}");
  write_file("empty.json", "");
  write_file("afile", "x");
  write_file("\xc3\xa9.json", psys::scene_to_json(*psys::make_preset("single", {})));
  fs::create_directories("adir");
  // A real checkpoint for --resume (and a truncated one), from a real run.
  static std::stringstream discard;
  std::streambuf* out = std::cout.rdbuf();
  std::streambuf* err = std::cerr.rdbuf();
  if (!verbose()) std::cout.rdbuf(discard.rdbuf()), std::cerr.rdbuf(discard.rdbuf());
  const int made = run({"psys", "run", "triangle", "--steps", "3", "--checkpoint-every", "1", "-q", "--out", "ck"});
  std::ifstream ck("ck/checkpoint.bin", std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(ck)), std::istreambuf_iterator<char>());
  if (made != 0 || bytes.empty()) {
    std::cout.rdbuf(out), std::cerr.rdbuf(err);
    std::fprintf(stderr, "psys_fuzz_cli: the checkpoint was not made (exit %d)\n", made);
    std::abort();
  }
  write_file("truncated.bin", bytes.substr(0, bytes.size() / 2));
  // What the directory holds now is what every input starts from.
  for (const auto& e : fs::recursive_directory_iterator(".")) {
    if (e.is_directory()) {
      fixture_dirs().push_back(e.path());
    } else {
      std::ifstream in(e.path(), std::ios::binary);
      fixture_files().emplace_back(e.path(), std::string((std::istreambuf_iterator<char>(in)), {}));
    }
  }
  (void)table();
  if (!verbose()) {
    // psys's messages (and CLI11's help) are not the fuzzer's: discarded, by a
    // buffer that takes every byte (a stream without one fails its writes, and
    // psys scene reports a standard output it cannot write to).
    struct Discard : std::streambuf {
      int overflow(int c) override { return traits_type::not_eof(c); }
      std::streamsize xsputn(const char*, std::streamsize n) override { return n; }
    };
    static std::ostream* sink = new std::ostream(new Discard);
    std::cout.rdbuf(sink->rdbuf()), std::cerr.rdbuf(sink->rdbuf());
  }
}

// The bytes that argument_vector decodes to `args` (without "psys"): the seeds.
// Values with a '/' must be in their option's pool; others are written raw.
std::string encode(const std::vector<std::string>& args) {
  const std::vector<Sub>& t = table();
  std::string b;
  std::size_t s = 0;
  while (s < t.size() && t[s].name != args.at(0)) ++s;
  if (s == t.size()) throw std::invalid_argument("no subcommand " + args[0]);
  b += char(s);
  const Sub& sub = t[s];
  auto index_of = [&](const std::string& name, bool positional) {
    for (std::size_t i = 0; i < sub.options.size(); ++i)
      if (sub.options[i].positional == positional && (positional || sub.options[i].name == name)) return int(i);
    return -1;
  };
  auto value = [&](const Opt& o, const std::string& v) {
    if (v.find('/') == std::string::npos && v.size() <= 24) {
      b += char(0);  // raw
      b += char(v.size());
      b += v;
      return;
    }
    const std::vector<std::string>& pool = o.kind == Kind::input    ? kInputs
                                           : o.kind == Kind::output ? kOutputs
                                                                    : kValues;
    const auto at = std::find(pool.begin(), pool.end(), v);
    if (at == pool.end()) throw std::invalid_argument("not in the pool: " + v);
    b += char(48);
    b += char(at - pool.begin());
  };
  for (std::size_t i = 1; i < args.size(); ++i) {
    const int named = index_of(args[i], false);
    const int k = named >= 0 ? named : index_of("", true);
    if (k < 0) {  // an argument of its own (psys view's stub takes any)
      if (args[i].size() > 24 || args[i].find('/') != std::string::npos) throw std::invalid_argument(args[i]);
      b += char(7);
      b += char(args[i].size());
      b += args[i];
      continue;
    }
    const Opt& o = sub.options[std::size_t(k)];
    b += char(0);
    b += char(k);
    if (o.positional) {
      value(o, args[i]);
    } else if (o.takes_value) {
      b += char(3);  // --opt V
      value(o, args.at(++i));
    }
  }
  return b;
}

}  // namespace

// Writes the seed corpus (psys_cli_fuzz_replay --write-seeds DIR): typical
// command lines of every subcommand, as bytes the fuzzer decodes to them.
extern "C" int psys_fuzz_write_seeds(const char* dir) {
  const std::vector<std::vector<std::string>> seeds = {
      {"run", "octagon", "--steps", "5"},
      {"run", "octagon", "--steps", "10", "--out", "out", "--every", "2", "--energy-every", "1", "-q"},
      {"run", "jelly", "--n", "100", "--integrator", "implicit-euler", "--preconditioner", "amg", "--newton", "2",
       "--matrix-precision", "float", "--warm-start", "previous", "--require-convergence"},
      {"run", "gas", "--n", "200", "--repulsion", "on", "--threads", "2", "--grain", "8", "--serial-below", "0",
       "--reorder-every", "10", "--pin-threads"},
      {"run", "scene.json", "--dt", "0.001", "--set", "time_step=0.002", "--duration", "0.5", "--external", "gravity",
       "--collisions", "impulse", "--area", "off"},
      {"run", "octagon", "--render", "out", "--render-size", "64x64", "--video", "x.mp4", "--fps", "10",
       "--show-forces"},
      {"run", "octagon", "--vtk", "o2", "--frame-every", "3", "--trace", "trace.json", "--profile"},
      {"run", "--resume", "ck/checkpoint.bin", "--steps", "10"},
      {"run", "--resume", "ck/checkpoint.bin", "--out", "o2", "--dt", "0.0005", "--integrator", "verlet"},
      {"run", "--resume", "truncated.bin"},
      {"run", "octagon", "--checkpoint-every", "2", "--out", "out", "--max-memory", "0.5"},
      {"run", "adir"},
      {"run", "bad.json"},
      {"run", "--help-parameters"},
      {"scene", "octagon", "-o", "x.json"},
      {"scene", "--list"},
      {"scene", "jelly", "--n", "100"},
      {"scale", "gas", "--n", "100,300", "--steps", "2", "--threads", "1,2", "--integrator", "verlet,euler", "--out",
       "x.csv"},
      {"scale", "jelly", "--n", "100", "--warmup", "0", "--steps", "1", "--set", "spring_stiffness=100", "--dt",
       "0.001", "-q"},
      {"stability", "octagon", "--integrators", "euler,verlet", "--dt-range", "1e-3:0.1", "--duration", "0.5",
       "--ratio", "1.1", "--out", "st"},
      {"stability", "scene.json", "--max-growth", "1", "--end-growth", "0.1", "--plot-dt", "0.001", "--threads", "1",
       "--set", "damping=0.1"},
      {"stability", "jelly", "--n", "64", "--integrators", "implicit-euler"},
      {"accuracy", "circle", "--integrators", "euler,rk4", "--dt-range", "1e-3:1e-2", "--points", "3", "--duration",
       "0.5", "--repeats", "2", "--out", "acc"},
      {"accuracy", "octagon", "--reference", "scene.json", "--threads", "2", "--set", "damping=0.1", "-q"},
      {"view", "octagon"},
  };
  int n = 0;
  for (const auto& args : seeds) {
    char name[32];
    std::snprintf(name, sizeof name, "%s-%02d", args[0].c_str(), n++);
    write_file(fs::path(dir) / name, encode(args));
  }
  std::printf("wrote %d seeds into %s\n", n, dir);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  set_up();
  Bytes in(data, size);
  const std::vector<std::string> args = argument_vector(table(), in);
  if (too_large(args)) return -1;  // not kept in the corpus
  if (verbose()) {
    std::fprintf(stderr, "psys_fuzz_cli:");
    for (const std::string& a : args) std::fprintf(stderr, " '%s'", a.c_str());
    std::fprintf(stderr, "\n");
  }
  const auto start = std::chrono::steady_clock::now();
  const int code = psys::cli::check_command_line(args);
  reset_directory();
  if (verbose())
    std::fprintf(stderr, "psys_fuzz_cli: exit %d (%.3g s)\n", code,
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  // The documented exit codes of a command that stops before it runs: 0 (help,
  // a command line that checks, psys scene), 2 (bad input), 1 only from psys
  // view's stub in a build without the viewer.
  if (code != 0 && code != 2 && !(code == 1 && args.size() > 1 && args[1] == "view")) {
    std::fprintf(stderr, "psys_fuzz_cli: unexpected exit code %d\n", code);
    std::abort();
  }
  return 0;
}
