#include "engine/core/diagnostics.h"

namespace citylod {

const char* severityName(Severity s) {
  switch (s) {
    case Severity::Info: return "info";
    case Severity::Warning: return "warning";
    default: return "error";
  }
}

std::string Diagnostics::summary() const {
  std::string out;
  for (Severity s : {Severity::Error, Severity::Warning, Severity::Info})
    for (const auto& d : items) {
      if (d.severity != s) continue;
      out += severityName(s);
      out += ": ";
      if (!d.file.empty()) out += d.file + ": ";
      out += d.message;
      out += '\n';
    }
  return out;
}

}  // namespace citylod
