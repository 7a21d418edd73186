#include "engine/core/tile_key.h"

#include <cstdio>

namespace citylod {

namespace {
std::uint64_t spread(std::uint32_t v) {
  std::uint64_t x = v;
  x = (x | (x << 16)) & 0x0000FFFF0000FFFFull;
  x = (x | (x << 8)) & 0x00FF00FF00FF00FFull;
  x = (x | (x << 4)) & 0x0F0F0F0F0F0F0F0Full;
  x = (x | (x << 2)) & 0x3333333333333333ull;
  x = (x | (x << 1)) & 0x5555555555555555ull;
  return x;
}
std::uint32_t compact(std::uint64_t x) {
  x &= 0x5555555555555555ull;
  x = (x | (x >> 1)) & 0x3333333333333333ull;
  x = (x | (x >> 2)) & 0x0F0F0F0F0F0F0F0Full;
  x = (x | (x >> 4)) & 0x00FF00FF00FF00FFull;
  x = (x | (x >> 8)) & 0x0000FFFF0000FFFFull;
  x = (x | (x >> 16)) & 0x00000000FFFFFFFFull;
  return std::uint32_t(x);
}
}  // namespace

std::uint64_t TileKey::morton() const { return spread(x) | (spread(y) << 1); }

std::array<std::uint8_t, 9> TileKey::encode() const {
  std::array<std::uint8_t, 9> k{};
  const std::uint64_t m = alignedMorton();
  for (int i = 0; i < 8; ++i) k[i] = std::uint8_t(m >> (56 - 8 * i));
  k[8] = level;
  return k;
}

TileKey TileKey::decode(const std::uint8_t* b) {
  std::uint64_t m = 0;
  for (int i = 0; i < 8; ++i) m = (m << 8) | b[i];
  TileKey k;
  k.level = b[8];
  m >>= 2 * (kMaxLevel - k.level);
  k.x = compact(m);
  k.y = compact(m >> 1);
  return k;
}

std::string TileKey::name() const {
  char buf[48];
  std::snprintf(buf, sizeof buf, "L%u_%u_%u", unsigned(level), x, y);
  return buf;
}

}  // namespace citylod
