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

// Number option `name`: `fallback` when absent; nullopt when its value is not one number (strtod
// must read every character: "abc", "0,5", "" and a bare --name are refused), is not finite, lies
// outside [min, max], or, with `integral`, has a fractional part.
std::optional<double> NumberFlag(const Args& a, const std::string& name, double fallback,
                                 double min, double max, bool integral);

// "x,y,z" -> 3 doubles; nullopt on a malformed list.
std::optional<std::vector<double>> ParseDoubles(const std::string& text, size_t count);

}  // namespace relight::client
