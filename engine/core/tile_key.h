// Quadtree node keys. Level 0 is the root; a node (level, x, y) has children
// (level+1, 2x+dx, 2y+dy). x grows east (+X), y grows north (+Y).
//
// Store keys are big-endian so that LMDB's byte order is numeric order. The key puts the
// node's Morton code aligned to the deepest level first and the level last, so cursor order
// is depth-first pre-order: a node comes right before its subtree, and a subtree is one
// contiguous key range (see TileKey::subtreeEnd).
#pragma once

#include <array>
#include <compare>
#include <cstdint>
#include <string>

namespace citylod {

struct TileKey {
  static constexpr int kMaxLevel = 30;  ///< deepest level representable

  std::uint8_t level = 0;
  std::uint32_t x = 0;
  std::uint32_t y = 0;

  TileKey parent() const { return {std::uint8_t(level - 1), x >> 1, y >> 1}; }
  TileKey child(int i) const {
    return {std::uint8_t(level + 1), (x << 1) | std::uint32_t(i & 1), (y << 1) | std::uint32_t((i >> 1) & 1)};
  }
  /// Index of this node among its parent's children (0..3).
  int childIndex() const { return int((x & 1) | ((y & 1) << 1)); }

  /// Interleaved x/y bits at this level (x in even bits).
  std::uint64_t morton() const;
  /// Morton code shifted to kMaxLevel: equal for a node and its first descendants.
  std::uint64_t alignedMorton() const { return morton() << (2 * (kMaxLevel - level)); }

  /// 9-byte big-endian store key: alignedMorton (8 bytes) then level (1 byte).
  std::array<std::uint8_t, 9> encode() const;
  static TileKey decode(const std::uint8_t* bytes);  ///< inverse of encode (9 bytes)

  /// Path-like name used for output files: "L<level>_<x>_<y>".
  std::string name() const;

  auto operator<=>(const TileKey&) const = default;
};

/// Depth-first pre-order comparison (the store's key order).
inline bool depthFirstLess(const TileKey& a, const TileKey& b) { return a.encode() < b.encode(); }

}  // namespace citylod
