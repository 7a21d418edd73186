// Options described once (issue 22 item 2). Each options struct of a stage lists its fields in
// one table (stages/<stage>/options.cpp): key, type, unit, range, default (the struct's own
// initializer), doc, and the phase whose output depends on it. The config reader, its
// validation, the resolved YAML, the README's config table (`citylod options`) and the phase
// hashes are all derived from those tables (engine/config.cpp); nothing spells a key twice.
//
// This header knows no YAML: a value arrives as text (one scalar, or a list of scalars), and
// a table's setters parse and check it, throwing OptionValueError("must be ...").
#pragma once

#include <charconv>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <stdexcept>
#include <string>
#include <system_error>
#include <type_traits>
#include <utility>
#include <vector>

namespace citylod {

/// The phases of a build, in the order they run. A phase's output depends on its own options
/// and on those of every phase before it that runs (engine/config.cpp stageConfigHash).
/// `Run`: the option changes how the run goes (threads, memory, paths), never an output byte.
enum class Phase : std::uint8_t { Run = 0, Ingest, Stitch, Colour, Lod, Merge, Export };

inline const char* phaseName(Phase p) {
  switch (p) {
    case Phase::Ingest: return "ingest";
    case Phase::Stitch: return "stitch";
    case Phase::Colour: return "colour";
    case Phase::Lod: return "lod";
    case Phase::Merge: return "merge";
    case Phase::Export: return "export";
    default: return "run";
  }
}

/// A config value as written: one scalar, or (list = true) a list of scalars.
struct OptionValue {
  std::vector<std::string> items;
  bool list = false;
  static OptionValue scalar(std::string s) { return OptionValue{{std::move(s)}, false}; }
};

/// A value that cannot be used. what() = the problem ("must be 1 .. 100 (got 0)"); the config
/// reader adds the file, line, column and key.
class OptionValueError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct OptionInfo {
  std::string key;      ///< the key inside its section ("jpeg_quality")
  std::string type;     ///< "integer", "number", "true or false", "one of a, b", "byte size", ...
  std::string range;    ///< the values accepted, for the docs ("1 .. 100"); may be empty
  std::string unit;     ///< "metres", "texels", "pixels"; may be empty
  std::string doc;      ///< what it does (markdown, one paragraph)
  Phase phase = Phase::Run;  ///< the first phase whose output depends on it
  std::string example;  ///< a valid value other than the default (tests/options set it)
};

/// One field of an options struct S: its description, a setter that parses and checks a value,
/// and a getter that gives the value's canonical text (the resolved YAML and the hashes use it).
template <class S>
struct Option {
  OptionInfo info;
  std::function<void(S&, const OptionValue&)> set;
  std::function<OptionValue(const S&)> get;
};

namespace options_detail {

inline std::string one(const OptionValue& v) {
  if (v.list || v.items.size() != 1) throw OptionValueError("expected a single value, got a list");
  return v.items[0];
}

/// Shortest text that reads back to the same double ("0.8", not "0.80000000000000004").
inline std::string numberText(double d) {
  if (d == 0) return "0";
  char buf[64];
  auto r = std::to_chars(buf, buf + sizeof buf, d);
  return std::string(buf, r.ptr);
}

template <class T>
std::string text(const T& v) {
  if constexpr (std::is_same_v<T, bool>) return v ? "true" : "false";
  else if constexpr (std::is_same_v<T, std::string>) return v;
  else if constexpr (std::is_floating_point_v<T>) return numberText(double(v));
  else return std::to_string(v);
}

template <class T>
const char* typeName() {
  if constexpr (std::is_same_v<T, bool>) return "true or false";
  else if constexpr (std::is_integral_v<T>) return "an integer";
  else if constexpr (std::is_floating_point_v<T>) return "a number";
  else return "a string";
}

template <class T>
T parse(const std::string& s) {
  if constexpr (std::is_same_v<T, bool>) {
    static const char* const yes[] = {"true", "True", "TRUE", "yes", "Yes", "YES", "on", "On", "ON", "y", "Y"};
    static const char* const no[] = {"false", "False", "FALSE", "no", "No", "NO", "off", "Off", "OFF", "n", "N"};
    for (const char* t : yes)
      if (s == t) return true;
    for (const char* t : no)
      if (s == t) return false;
  } else if constexpr (std::is_same_v<T, std::string>) {
    return s;
  } else if constexpr (std::is_integral_v<T>) {
    T v{};
    const char* b = s.data();
    const char* e = b + s.size();
    if (b != e && *b == '+') ++b;
    auto r = std::from_chars(b, e, v);
    if (r.ec == std::errc() && r.ptr == e && b != e) return v;
  } else {
    double v = 0;
    const char* b = s.data();
    const char* e = b + s.size();
    if (b != e && *b == '+') ++b;
    auto r = std::from_chars(b, e, v);
    if (r.ec == std::errc() && r.ptr == e && b != e && std::isfinite(v)) return T(v);
  }
  throw OptionValueError(std::string("expected ") + typeName<T>() + ", got '" + s + "'");
}

}  // namespace options_detail

/// The fields of an options struct S, in the order the config file and the docs show them.
/// Accessors are lambdas `[](S& s) -> T& { return s.field; }` (nested fields allowed).
template <class S>
class OptionTable {
 public:
  explicit OptionTable(Phase phase) : phase_(phase) {}

  const std::vector<Option<S>>& options() const { return options_; }

  /// A scalar field of type T (bool, an integer, a floating point number or std::string).
  /// `ok` checks a parsed value; `must` says what it must be ("must be 1 .. 100").
  template <class T, class Acc>
  OptionTable& scalar(std::string key, Acc acc, std::function<bool(const T&)> ok, std::string must, std::string unit,
                      std::string example, std::string doc) {
    Option<S> o;
    o.info = info(std::move(key), options_detail::typeName<T>(), rangeOf(must), std::move(unit), std::move(example),
                  std::move(doc));
    o.set = [acc, ok, must](S& s, const OptionValue& v) {
      const T x = options_detail::parse<T>(options_detail::one(v));
      if (ok && !ok(x)) throw OptionValueError(must + " (got " + options_detail::text(x) + ")");
      acc(s) = x;
    };
    o.get = [acc](const S& s) { return OptionValue::scalar(options_detail::text(acc(const_cast<S&>(s)))); };
    options_.push_back(std::move(o));
    return *this;
  }

  template <class Acc>
  OptionTable& flag(std::string key, Acc acc, std::string doc) {
    S d{};
    const bool def = acc(d);
    return scalar<bool>(std::move(key), acc, nullptr, "", "", def ? "false" : "true", std::move(doc));
  }

  /// A number in [lo, hi] (integers and floating point alike).
  template <class T, class Acc>
  OptionTable& range(std::string key, Acc acc, T lo, T hi, std::string unit, std::string example, std::string doc) {
    const std::string must = "must be " + options_detail::text(lo) + " .. " + options_detail::text(hi);
    return scalar<T>(std::move(key), acc, [lo, hi](const T& v) { return v >= lo && v <= hi; }, must, std::move(unit),
                     std::move(example), std::move(doc));
  }

  /// A string that is one of `choices`.
  template <class Acc>
  OptionTable& choice(std::string key, Acc acc, std::vector<std::string> choices, std::string example, std::string doc) {
    std::string list;
    for (const auto& c : choices) list += (list.empty() ? "" : ", ") + c;
    const std::string must = "must be one of " + list;
    scalar<std::string>(std::move(key), acc,
                        [choices](const std::string& v) {
                          for (const auto& c : choices)
                            if (v == c) return true;
                          return false;
                        },
                        must, "", std::move(example), std::move(doc));
    options_.back().info.type = "one of " + list;
    options_.back().info.range.clear();
    return *this;
  }

  /// Any other shape (lists, enums kept as enum classes, byte sizes): the caller's own setter
  /// and getter. `type` and `range` are for the docs.
  OptionTable& custom(std::string key, std::string type, std::string range, std::string unit, std::string example,
                      std::string doc, std::function<void(S&, const OptionValue&)> set,
                      std::function<OptionValue(const S&)> get) {
    Option<S> o;
    o.info = info(std::move(key), std::move(type), std::move(range), std::move(unit), std::move(example), std::move(doc));
    o.set = std::move(set);
    o.get = std::move(get);
    options_.push_back(std::move(o));
    return *this;
  }

  /// The last option added enters the hash of `phase` (and the later phases') instead of the
  /// table's; Phase::Run: it never changes an output byte.
  OptionTable& enters(Phase phase) {
    options_.back().info.phase = phase;
    return *this;
  }

 private:
  static std::string rangeOf(const std::string& must) {
    return must.rfind("must be ", 0) == 0 ? must.substr(8) : must;
  }
  OptionInfo info(std::string key, std::string type, std::string range, std::string unit, std::string example,
                  std::string doc) const {
    OptionInfo i;
    i.key = std::move(key);
    i.type = std::move(type);
    i.range = std::move(range);
    i.unit = std::move(unit);
    i.doc = std::move(doc);
    i.phase = phase_;
    i.example = std::move(example);
    return i;
  }
  Phase phase_;
  std::vector<Option<S>> options_;
};

/// Parses "2GiB", "512MiB", "1.5G", "1000000" into bytes. Throws OptionValueError.
std::size_t parseBytes(const std::string& text);

/// "2GiB", "64KiB", "1000000": the largest binary unit that divides the size exactly.
inline std::string bytesText(std::uint64_t b) {
  static const char* const units[] = {"KiB", "MiB", "GiB", "TiB"};
  if (b == 0) return "0";
  int u = -1;
  while (u < 3 && b % 1024 == 0) {
    b /= 1024;
    ++u;
  }
  return std::to_string(b) + (u < 0 ? "" : units[u]);
}

/// A byte-size field of type T ("2GiB", "512MiB", bytes; `zeroOk`: "0" = none). Canonical
/// text: the number of bytes.
template <class T, class S, class Acc>
OptionTable<S>& addBytes(OptionTable<S>& t, std::string key, Acc acc, std::uint64_t minBytes, bool zeroOk,
                         std::string example, std::string doc) {
  std::string range = zeroOk ? "0 (none) or a size" : "at least " + std::to_string(minBytes >> 20) + "MiB";
  return t.custom(
      std::move(key), "a byte size (2GiB, 512MiB, 64KiB, bytes)", range, "bytes", std::move(example), std::move(doc),
      [acc, minBytes, zeroOk](S& s, const OptionValue& v) {
        const std::string text = options_detail::one(v);
        if (zeroOk && text == "0") {
          acc(s) = T(0);
          return;
        }
        const std::size_t b = parseBytes(text);
        if (b < minBytes)
          throw OptionValueError("must be at least " + std::to_string(minBytes >> 20) + "MiB (got " + text + ")");
        acc(s) = T(b);
      },
      [acc](const S& s) { return OptionValue::scalar(bytesText(std::uint64_t(acc(const_cast<S&>(s))))); });
}

}  // namespace citylod
