// Helpers shared by the store's binary records and content hashes: 64-bit FNV-1a, hex
// spellings, and little-endian record writer / reader with bounds-checked reads.
//
// The record layouts themselves are documented beside their users (storage/README.md,
// stages/stitch/README.md). Records are written in the host's byte order; every platform we
// build for (x86-64, aarch64) is little-endian, which is what the layouts state.
#pragma once

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>
#include <string_view>
#include <vector>

#include "engine/core/tile_key.h"

namespace citylod::record {

inline constexpr std::uint64_t kFnvBasis = 1469598103934665603ull;
inline constexpr std::uint64_t kFnvPrime = 1099511628211ull;

/// 64-bit FNV-1a over n bytes, continuing from h.
inline std::uint64_t fnv(const void* data, std::size_t n, std::uint64_t h = kFnvBasis) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < n; ++i) h = (h ^ p[i]) * kFnvPrime;
  return h;
}
inline std::uint64_t fnv(std::string_view s, std::uint64_t h = kFnvBasis) { return fnv(s.data(), s.size(), h); }
/// FNV-1a over the 8 bytes of v.
inline std::uint64_t fnvU64(std::uint64_t v, std::uint64_t h) { return fnv(&v, sizeof v, h); }
/// FNV-1a over a vector's length (u64) and then its elements' bytes.
template <class T>
std::uint64_t fnvVec(const std::vector<T>& v, std::uint64_t h) {
  h = fnvU64(v.size(), h);
  return v.empty() ? h : fnv(v.data(), v.size() * sizeof(T), h);
}

/// 16 lower-case hex digits.
inline std::string hex(std::uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(v));
  return buf;
}
/// hex(fnv(text)): the spelling of config, plan and node hashes.
inline std::string fnvHex(std::string_view text) { return hex(fnv(text)); }
/// The tile's 9-byte store key as 18 hex digits (keeps depth-first order in record keys).
inline std::string keyHex(const TileKey& k) {
  static constexpr char d[] = "0123456789abcdef";
  std::string s;
  for (std::uint8_t b : k.encode()) s += d[b >> 4], s += d[b & 15];
  return s;
}

/// Appends values to a byte string.
struct Writer {
  std::string s;
  void raw(const void* p, std::size_t n) { s.append(static_cast<const char*>(p), n); }
  template <class T>
  void put(T v) {
    raw(&v, sizeof v);
  }
  /// u64 count, then the elements' bytes.
  template <class T>
  void vec(const std::vector<T>& v) {
    put(std::uint64_t(v.size()));
    if (!v.empty()) raw(v.data(), v.size() * sizeof(T));
  }
  /// u64 length, then the bytes.
  void str(std::string_view v) {
    put(std::uint64_t(v.size()));
    s += v;
  }
};

/// Reads what Writer wrote. A read past the end (or a count the rest cannot hold) clears `ok`
/// and returns a zero value; callers check `ok` once after a group of reads.
struct Reader {
  const std::string& s;
  std::size_t at = 0;
  bool ok = true;
  template <class T>
  T get() {
    T v{};
    if (at + sizeof v > s.size()) {
      ok = false;
      return v;
    }
    std::memcpy(&v, s.data() + at, sizeof v);
    at += sizeof v;
    return v;
  }
  /// The next 4 bytes are `m`.
  bool magic(const char* m) {
    if (s.size() < at + 4 || std::memcmp(s.data() + at, m, 4) != 0) return ok = false;
    at += 4;
    return true;
  }
  template <class T>
  std::vector<T> vec() {
    const auto n = get<std::uint64_t>();
    std::vector<T> v;
    if (!ok || n > (s.size() - at) / sizeof(T)) {
      ok = false;
      return v;
    }
    v.resize(std::size_t(n));
    if (n) std::memcpy(v.data(), s.data() + at, std::size_t(n) * sizeof(T));
    at += std::size_t(n) * sizeof(T);
    return v;
  }
  std::string str() {
    const auto n = get<std::uint64_t>();
    if (!ok || n > s.size() - at) {
      ok = false;
      return {};
    }
    std::string v = s.substr(at, std::size_t(n));
    at += std::size_t(n);
    return v;
  }
  /// A u32 count that the rest of the buffer can hold at `each` bytes per item.
  bool count(std::uint32_t& n, std::size_t each) {
    n = get<std::uint32_t>();
    if (!ok || std::size_t(n) * each > s.size() - at) ok = false;
    return ok;
  }
};

}  // namespace citylod::record
