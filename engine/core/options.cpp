#include "engine/core/options.h"

#include <algorithm>
#include <cctype>
#include <map>

namespace citylod {

std::size_t parseBytes(const std::string& text) {
  std::string s = text;
  s.erase(std::remove_if(s.begin(), s.end(), [](unsigned char c) { return std::isspace(c); }), s.end());
  const std::string bad = "'" + text + "' is not a byte size (examples: 2GiB, 512MiB, 1000000)";
  double v = 0;
  auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  if (r.ec != std::errc() || r.ptr == s.data()) throw OptionValueError(bad);
  std::string unit(r.ptr, static_cast<const char*>(s.data() + s.size()));
  std::transform(unit.begin(), unit.end(), unit.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  static const std::map<std::string, double> units = {
      {"", 1}, {"b", 1}, {"k", 1024.0}, {"kb", 1e3}, {"kib", 1024.0}, {"m", 1048576.0}, {"mb", 1e6},
      {"mib", 1048576.0}, {"g", 1073741824.0}, {"gb", 1e9}, {"gib", 1073741824.0},
      {"t", 1099511627776.0}, {"tb", 1e12}, {"tib", 1099511627776.0}};
  auto it = units.find(unit);
  if (it == units.end() || !(v > 0) || !std::isfinite(v) || v * it->second > 9.2e18) throw OptionValueError(bad);
  return std::size_t(v * it->second);
}

}  // namespace citylod
