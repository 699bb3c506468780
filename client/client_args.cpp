#include "client/client_args.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <sstream>

namespace relight::client {

Args ParseArgs(int argc, char** argv, const std::vector<std::string>& booleans) {
  Args out;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if (a.size() > 2 && a.rfind("--", 0) == 0) {
      std::string name = a.substr(2);
      if (size_t eq = name.find('='); eq != std::string::npos) {
        out.flags[name.substr(0, eq)] = name.substr(eq + 1);
      } else if (std::find(booleans.begin(), booleans.end(), name) != booleans.end() ||
                 i + 1 >= argc) {
        out.flags[name] = "true";
      } else {
        out.flags[name] = argv[++i];
      }
    } else {
      out.positional.push_back(a);
    }
  }
  return out;
}

std::optional<double> NumberFlag(const Args& a, const std::string& name, double fallback,
                                 double min, double max, bool integral) {
  if (!a.Has(name)) return fallback;
  const std::string text = a.Get(name);
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || end == nullptr || *end != '\0' || !std::isfinite(v) || v < min || v > max)
    return std::nullopt;
  if (integral && std::floor(v) != v) return std::nullopt;
  return v;
}

std::optional<std::vector<double>> ParseDoubles(const std::string& text, size_t count) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    char* end = nullptr;
    const double v = std::strtod(item.c_str(), &end);
    if (item.empty() || end == nullptr || *end != '\0') return std::nullopt;
    out.push_back(v);
  }
  if (out.size() != count) return std::nullopt;
  return out;
}

}  // namespace relight::client
