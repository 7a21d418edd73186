// Diagnostics: what went wrong with an input, named by file, never thrown across a stage.
#pragma once

#include <string>
#include <vector>

namespace citylod {

enum class Severity { Info, Warning, Error };

struct Diagnostic {
  Severity severity = Severity::Error;
  std::string file;     ///< the file the problem is in (empty if none applies)
  std::string message;  ///< what is wrong, in words a user understands
};

/// Errors and warnings collected by one stage invocation (cesium-native ErrorList style).
struct Diagnostics {
  std::vector<Diagnostic> items;

  void error(std::string file, std::string message) {
    items.push_back({Severity::Error, std::move(file), std::move(message)});
  }
  void warning(std::string file, std::string message) {
    items.push_back({Severity::Warning, std::move(file), std::move(message)});
  }
  void info(std::string file, std::string message) {
    items.push_back({Severity::Info, std::move(file), std::move(message)});
  }
  bool hasErrors() const {
    for (const auto& d : items)
      if (d.severity == Severity::Error) return true;
    return false;
  }
  void merge(const Diagnostics& other) { items.insert(items.end(), other.items.begin(), other.items.end()); }
  /// "file: message" lines, errors first.
  std::string summary() const;
};

const char* severityName(Severity s);

}  // namespace citylod
