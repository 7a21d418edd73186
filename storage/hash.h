// A fast 64-bit content hash for identities (issue 22): which input files, which children's
// records a finished node was made from. Not cryptographic; meant to notice any change of the
// bytes (a one-bit flip, bytes moved between fields), at several GB/s, so hashing every record
// of a rerun or every source file of an ingest costs little next to reading them.
//
// The XXH64 round and avalanche (Yann Collet's xxHash, BSD-2) on one lane of 8-byte words, a
// length-prefixed tail: a different length always goes through the mixing. The value is part of
// the store's records (DoneRecord inputHash / outputHash): changing this function invalidates
// the finished work of every existing store (it is redone, nothing breaks).
#pragma once

#include <bit>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string_view>

namespace citylod {

class Hash64 {
 public:
  explicit Hash64(std::uint64_t seed = 0) : h_(seed + kP5) {}

  Hash64& bytes(const void* data, std::size_t n) {
    if (n == 0) return *this;  // an empty span may carry a null pointer (memcpy's is nonnull)
    const auto* p = static_cast<const unsigned char*>(data);
    total_ += n;
    if (fill_) {  // complete a pending word
      const std::size_t take = n < 8 - fill_ ? n : 8 - fill_;
      std::memcpy(buf_ + fill_, p, take);
      fill_ += take;
      p += take;
      n -= take;
      if (fill_ < 8) return *this;
      word(load(buf_));
      fill_ = 0;
    }
    for (; n >= 8; n -= 8, p += 8) word(load(p));
    if (n) std::memcpy(buf_, p, n), fill_ = n;
    return *this;
  }
  Hash64& u64(std::uint64_t v) {
    unsigned char b[8];
    for (int i = 0; i < 8; ++i) b[i] = static_cast<unsigned char>(v >> (8 * i));
    return bytes(b, 8);
  }
  /// Length-prefixed, so ("ab", "c") and ("a", "bc") differ.
  Hash64& str(std::string_view s) {
    u64(s.size());
    return bytes(s.data(), s.size());
  }

  std::uint64_t digest() const {
    std::uint64_t h = h_ ^ (total_ * kP1);
    for (std::size_t i = 0; i < fill_; ++i) h = rotl(h ^ (buf_[i] * kP5), 11) * kP1;
    h ^= h >> 33;
    h *= kP2;
    h ^= h >> 29;
    h *= kP3;
    h ^= h >> 32;
    return h;
  }

  static std::uint64_t of(const void* data, std::size_t n, std::uint64_t seed = 0) {
    return Hash64(seed).bytes(data, n).digest();
  }

 private:
  static constexpr std::uint64_t kP1 = 0x9E3779B185EBCA87ull, kP2 = 0xC2B2AE3D27D4EB4Full,
                                 kP3 = 0x165667B19E3779F9ull, kP4 = 0x85EBCA77C2B2AE63ull,
                                 kP5 = 0x27D4EB2F165667C5ull;
  static std::uint64_t rotl(std::uint64_t x, int r) { return (x << r) | (x >> (64 - r)); }
  static std::uint64_t load(const unsigned char* p) {
    std::uint64_t v;
    std::memcpy(&v, p, 8);
    if constexpr (std::endian::native == std::endian::big) v = __builtin_bswap64(v);  // little-endian words everywhere
    return v;
  }
  void word(std::uint64_t w) {
    const std::uint64_t k = rotl(w * kP2, 31) * kP1;
    h_ = rotl(h_ ^ k, 27) * kP1 + kP4;
  }
  std::uint64_t h_;
  std::uint64_t total_ = 0;
  unsigned char buf_[8] = {};
  std::size_t fill_ = 0;
};

}  // namespace citylod
