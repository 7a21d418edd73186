// Producer quirks the 3D Tiles reader tolerates: counted per kind, reported once per file.
//
// A quirk is something a producer writes that the specification does not allow (or advises
// against) but that viewers read and whose meaning is clear: integers written as floats,
// b3dm sections off the 8-byte grid, `url` for `uri`, an empty `children` array, ... The reader
// reads it as meant and notes it here; at the end of the file it leaves ONE warning per kind
// on the file, of the form
//
//     tolerated <kind>: <what, with the fields named> (<N> times in this file)
//
// so the log stays short on a city of thousands of tiles and the run report can count them:
// the warning carries the kind (Diagnostic::kind), and Diagnostics::toleratedCounts() gives,
// per kind, the number of such warnings (i.e. of files with that quirk). The kinds are listed in stages/ingest/README.md.
#pragma once

#include <cstddef>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "engine/core/diagnostics.h"

namespace citylod::tiles3d {

/// The prefix of every tolerated-quirk warning.
inline constexpr const char* kToleratedPrefix = "tolerated ";

class QuirkLog {
 public:
  /// Notes one occurrence of quirk `kind` (a snake_case word): `subject` is what it is about
  /// (a field name such as "texCoord"; distinct subjects are listed in the warning), `detail`
  /// a full description of the first occurrence.
  void note(const std::string& kind, const std::string& subject, const std::string& detail) {
    Entry& e = entries_[kind];
    if (e.count++ == 0) e.first = detail;
    if (!subject.empty() && !e.subjects.count(subject)) {
      if (e.subjects.size() < kMaxSubjects)
        e.subjects.insert(subject);
      else
        e.moreSubjects = true;
    }
  }

  bool empty() const { return entries_.empty(); }
  std::size_t count(const std::string& kind) const {
    const auto it = entries_.find(kind);
    return it == entries_.end() ? 0 : it->second.count;
  }

  /// One warning per kind on `file`, then forgets them.
  void flush(Diagnostics& diags, const std::string& file) {
    for (const auto& [kind, e] : entries_) {
      std::string msg = kToleratedPrefix + kind + ": " + e.first;
      if (e.count > 1) {
        msg += " (" + std::to_string(e.count) + " times in this file";
        if (e.subjects.size() > 1) {
          msg += "; fields:";
          for (const auto& s : e.subjects) msg += " " + s;
          if (e.moreSubjects) msg += " ...";
        }
        msg += ")";
      }
      diags.tolerated(file, kind, std::move(msg));
    }
    entries_.clear();
  }

 private:
  static constexpr std::size_t kMaxSubjects = 16;
  struct Entry {
    std::size_t count = 0;
    std::string first;
    std::set<std::string> subjects;
    bool moreSubjects = false;
  };
  std::map<std::string, Entry> entries_;
};

/// The kind of a tolerated-quirk warning ("" when `d` is not one).
inline std::string toleratedKind(const Diagnostic& d) { return d.kind; }

/// Per kind, the number of tolerated-quirk warnings in `d` (one per file and kind).
inline std::map<std::string, std::size_t> toleratedQuirks(const Diagnostics& d) { return d.toleratedCounts(); }

}  // namespace citylod::tiles3d
