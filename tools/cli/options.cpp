#include "cli/options.hpp"

#include <cmath>
#include <cstdlib>

namespace psys::cli {

std::vector<std::string> split_list(const std::string& option, const std::string& text) {
  std::vector<std::string> out;
  std::size_t begin = 0;
  while (true) {
    const std::size_t comma = text.find(',', begin);
    const std::string item = text.substr(begin, comma == std::string::npos ? std::string::npos : comma - begin);
    if (item.empty()) bad_option(option, "empty item in the list \"" + text + "\"");
    out.push_back(item);
    if (comma == std::string::npos) return out;
    begin = comma + 1;
  }
}

std::vector<std::int64_t> parse_int_list(const std::string& option, const std::string& text, std::int64_t min) {
  std::vector<std::int64_t> out;
  for (const std::string& item : split_list(option, text)) {
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);  // accepts 1e5 as well as 100000
    if (end == item.c_str() || *end != '\0' || !std::isfinite(v) || v != std::floor(v) || std::abs(v) > 9e15)
      bad_option(option, "\"" + item + "\" is not an integer");
    if (v < double(min)) bad_option(option, "\"" + item + "\" must be >= " + std::to_string(min));
    out.push_back(std::int64_t(v));
  }
  return out;
}

}  // namespace psys::cli
