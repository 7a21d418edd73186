// Diagnostics: what went wrong with an input, named by file, never thrown across a stage.
#pragma once

#include <cstddef>
#include <map>
#include <string>
#include <vector>

namespace citylod {

enum class Severity { Info, Warning, Error };

struct Diagnostic {
  Severity severity = Severity::Error;
  std::string file;     ///< the file the problem is in (empty if none applies)
  std::string message;  ///< what is wrong, in words a user understands
  /// A producer quirk read as meant (a snake_case word, e.g. "integer_as_float"; the readers'
  /// tables in stages/ingest/README.md): counted per kind in the run report. Empty otherwise.
  std::string kind;
};

/// Errors and warnings collected by one stage invocation (cesium-native ErrorList style).
struct Diagnostics {
  std::vector<Diagnostic> items;

  void error(std::string file, std::string message) {
    items.push_back({Severity::Error, std::move(file), std::move(message), {}});
  }
  void warning(std::string file, std::string message) {
    items.push_back({Severity::Warning, std::move(file), std::move(message), {}});
  }
  void info(std::string file, std::string message) {
    items.push_back({Severity::Info, std::move(file), std::move(message), {}});
  }
  /// A warning that a producer quirk of `kind` was tolerated.
  void tolerated(std::string file, std::string kind, std::string message) {
    items.push_back({Severity::Warning, std::move(file), std::move(message), std::move(kind)});
  }
  /// Tolerated quirks per kind (the number of such warnings).
  std::map<std::string, std::size_t> toleratedCounts() const {
    std::map<std::string, std::size_t> out;
    for (const auto& d : items)
      if (!d.kind.empty()) ++out[d.kind];
    return out;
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
