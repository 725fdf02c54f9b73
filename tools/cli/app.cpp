#include "cli/app.hpp"

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <iostream>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "cli/cli_options.hpp"
#include "cli/options.hpp"
#include "psys/scene_io.hpp"

namespace psys::cli {

namespace {
// The range of every integer option, by subcommand ("" for every subcommand
// that has the option). make_program refuses to build an integer option that
// has none here.
const std::map<std::pair<std::string, std::string>, IntRange>& int_ranges() {
  static const std::map<std::pair<std::string, std::string>, IntRange> ranges = {
      {{"", "--n"}, kPresetSizeRange},
      {{"", "--threads"}, kThreadsRange},
      {{"", "--reorder-every"}, kReorderEveryRange},
      {{"", "--grain"}, kGrainRange},
      {{"", "--serial-below"}, kSerialBelowRange},
      {{"run", "--steps"}, kRunStepsRange},
      {{"run", "--every"}, kEveryRange},
      {{"run", "--energy-every"}, kEnergyEveryRange},
      {{"run", "--checkpoint-every"}, kCheckpointEveryRange},
      {{"run", "--frame-every"}, kFrameEveryRange},
      {{"run", "--fps"}, kFpsRange},
      {{"scale", "--steps"}, kScaleStepsRange},
      {{"scale", "--warmup"}, kWarmupRange},
      {{"accuracy", "--points"}, kAccuracyPointsRange},
      {{"accuracy", "--repeats"}, kAccuracyRepeatsRange},
  };
  return ranges;
}

bool is_integer_type(const std::string& type) { return type == "INT" || type == "UINT"; }

// Every value is checked as CLI11 takes it, before it is converted: an integer
// option's text as a whole number (parse_int_option; the value is then handed to
// CLI11 in decimal, which alone would read 010 as octal 8, wrap -1 into an
// unsigned type and refuse 2^31 for an int without the range), a number option's
// text as a number. Each is a SceneError naming the option. An integer that the
// option's variable can hold is left to the subcommand's plan to check against
// its range, so that the first bad value reported is the one the plan meets
// first, as it is for Python's keyword arguments; one it cannot hold (past
// 2^31 - 1 or, for an unsigned one, negative) is refused here, with the range.
void check_values_as_parsed(CLI::App& sub) {
  for (CLI::Option* o : sub.get_options()) {
    if (o->get_expected_max() == 0) continue;  // a flag
    const std::string name = o->get_name(), type = o->get_type_name();
    if (is_integer_type(type)) {
      auto it = int_ranges().find({sub.get_name(), name});
      if (it == int_ranges().end()) it = int_ranges().find({"", name});
      if (it == int_ranges().end())
        throw std::logic_error("psys " + sub.get_name() + " " + name + ": an integer option without a range");
      const IntRange range = it->second;
      // What the variable holds for certain: an int (or wider), or an unsigned one.
      const IntRange held{type == "UINT" ? 0 : std::min<std::int64_t>(range.min, INT32_MIN),
                          std::max<std::int64_t>(range.max, INT32_MAX), range.meaning};
      o->transform(CLI::Validator(
          [name, range, held](std::string& text) {
            const std::int64_t v = parse_int_option(name, text, range, held);
            text = std::to_string(v);
            return std::string();
          },
          ""));
    } else if (type == "FLOAT") {
      o->transform(CLI::Validator(
          [name](std::string& text) {
            char* end = nullptr;
            if (text.empty()) bad_option(name, kEmptyValue);
            (void)std::strtod(text.c_str(), &end);
            if (std::isspace(static_cast<unsigned char>(text[0])) || end != text.c_str() + text.size())
              bad_option(name, "expected a number, got \"" + text + "\"");
            return std::string();
          },
          ""));
    }
  }
}

// Whether CLI11 reads `word` as an option rather than a value: it begins with '-'
// and is not a number ("-1", "-0.5" and "-inf" are values; "-" alone is one too).
bool names_an_option(const std::string& word) {
  if (word.size() < 2 || word[0] != '-') return false;
  char* end = nullptr;
  (void)std::strtod(word.c_str(), &end);
  return end != word.c_str() + word.size();
}

// CLI11 takes `--out=` as `--out` and then the next word as its value, whatever
// that is (`--out= --profile` would write into a directory named --profile), and
// `--dt --steps 5` would give --dt the value "--steps". So every option of `sub`
// that takes a value is checked here, before CLI11 parses `words` (what follows
// the subcommand), to be given one: not empty, not missing, not another option.
// An unknown option is left to CLI11, which refuses it.
void check_values_given(const CLI::App& sub, const std::vector<std::string>& words) {
  for (std::size_t i = 0; i < words.size(); ++i) {
    const std::string& word = words[i];
    if (word == "--") return;  // positionals only from here
    if (!names_an_option(word)) continue;
    const bool long_form = word.rfind("--", 0) == 0;
    const std::size_t eq = long_form ? word.find('=') : std::string::npos;
    const std::string given = long_form ? word.substr(0, eq) : word.substr(0, 2);
    const CLI::Option* o = sub.get_option_no_throw(given);
    if (o == nullptr || o->get_expected_max() == 0) continue;  // unknown, or a flag
    const std::string name = o->get_name();
    std::optional<std::string> attached;  // --opt=VALUE, -oVALUE
    if (eq != std::string::npos)
      attached = word.substr(eq + 1);
    else if (!long_form && word.size() > 2)
      attached = word.substr(2);
    if (attached) {
      if (attached->empty()) bad_option(name, kEmptyValue);
      continue;
    }
    if (i + 1 == words.size()) bad_option(name, "missing value (give one, or leave the option out)");
    const std::string& next = words[i + 1];
    if (next.empty()) bad_option(name, kEmptyValue);
    if (names_an_option(next))
      bad_option(name, "missing value: the next word, " + next +
                           ", is an option (a value that begins with '-' is given after '=')");
    ++i;  // the value
  }
}

}  // namespace

std::unique_ptr<Program> make_program() {
  auto p = std::make_unique<Program>();
  CLI::App& app = p->app;
  app.require_subcommand(1);
  auto add = [&](Command (*fn)(CLI::App&)) {
    const auto before = app.get_subcommands({});
    Command c = fn(app);
    for (CLI::App* sub : app.get_subcommands({}))
      if (std::find(before.begin(), before.end(), sub) == before.end()) p->commands[sub] = std::move(c);
  };
  add(add_run_command);
  add(add_scene_command);
  add(add_scale_command);
  add(add_stability_command);
  add(add_accuracy_command);
  add(add_view_command);
  for (CLI::App* sub : app.get_subcommands({})) check_values_as_parsed(*sub);
  // CLI11's own refusals (an unknown option, one given twice, a missing SCENE) as psys's.
  app.failure_message(
      [](const CLI::App*, const CLI::Error& e) { return "psys: error: " + printable_text(e.what()) + "\n"; });
  return p;
}

namespace {

// What parse_and_call calls of the subcommand's Command.
enum class Step { run, check };

// run_program and check_command_line: the parse, then the subcommand's `step`.
int parse_and_call(Program& program, int argc, const char* const* argv, Step step) {
  CLI::App& app = program.app;
  // A first word that is no subcommand is named (CLI11 would only say one is required).
  const CLI::App* command = nullptr;
  if (argc > 1 && argv[1][0] != '-') {
    std::string names;
    for (const CLI::App* sub : app.get_subcommands({})) {
      names += (names.empty() ? "" : ", ") + sub->get_name();
      if (sub->check_name(argv[1])) command = sub;
    }
    if (command == nullptr) {
      std::cerr << "psys: error: unknown subcommand '" << printable_text(argv[1]) << "' (expected one of: " << names
                << ")\n";
      return kBadInput;
    }
  }
  try {
    if (command != nullptr) check_values_given(*command, std::vector<std::string>(argv + 2, argv + argc));
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return kBadInput;
  } catch (const psys::SceneError& e) {  // check_values_given, a value's check, a subcommand's parse callback
    std::cerr << "psys: error: " << e.what() << "\n";
    return kBadInput;
  }
  try {
    for (auto& [sub, c] : program.commands)
      if (sub->parsed()) {
        refuse_empty_values(*sub);
        return step == Step::check && c.check ? c.check() : c.run();
      }
  } catch (const psys::SceneError& e) {
    std::cerr << "psys: error: " << e.what() << "\n";
    return kBadInput;
  }
  return kInternalError;
}

}  // namespace

int run_program(Program& program, int argc, const char* const* argv) {
  return parse_and_call(program, argc, argv, Step::run);
}

int check_command_line(const std::vector<std::string>& argv) {
  std::vector<const char*> words;
  for (const std::string& w : argv) words.push_back(w.c_str());
  const std::unique_ptr<Program> program = make_program();
  return parse_and_call(*program, int(words.size()), words.data(), Step::check);
}

}  // namespace psys::cli
