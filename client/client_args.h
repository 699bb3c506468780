// Command-line parsing for the `relight` client: positional arguments and --flag[=value] options.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <vector>

namespace relight::client {

struct Args {
  std::vector<std::string> positional;
  std::map<std::string, std::string>
      flags;  // "--name=value" / "--name value"; bare "--x" -> "true"

  bool Has(const std::string& name) const { return flags.count(name) > 0; }
  std::string Get(const std::string& name, const std::string& fallback = "") const {
    auto it = flags.find(name);
    return it == flags.end() ? fallback : it->second;
  }
};

// Flags in `booleans` take no value.
Args ParseArgs(int argc, char** argv, const std::vector<std::string>& booleans);

// "x,y,z" -> 3 doubles; nullopt on a malformed list.
std::optional<std::vector<double>> ParseDoubles(const std::string& text, size_t count);

}  // namespace relight::client
