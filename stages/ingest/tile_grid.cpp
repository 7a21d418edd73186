#include "stages/ingest/tile_grid.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <cctype>

namespace citylod {

namespace {
// Reads a signed decimal ("+012", "-3") at name[pos]; advances pos.
bool readSigned(const std::string& s, std::size_t& pos, int& out) {
  if (pos >= s.size() || (s[pos] != '+' && s[pos] != '-')) return false;
  const bool neg = s[pos] == '-';
  std::size_t i = pos + 1;
  long v = 0;
  while (i < s.size() && std::isdigit(static_cast<unsigned char>(s[i])) && i - pos <= 9) v = v * 10 + (s[i++] - '0');
  if (i == pos + 1) return false;
  out = int(neg ? -v : v);
  pos = i;
  return true;
}
}  // namespace

bool parseTileGridName(const std::string& name, int& ix, int& iy) {
  if (name.rfind("Tile_", 0) != 0) return false;
  std::size_t pos = 5;
  if (!readSigned(name, pos, ix)) return false;
  if (pos >= name.size() || name[pos] != '_') return false;
  ++pos;
  return readSigned(name, pos, iy);
}

namespace {
double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}
double snapRound(double s) {
  if (!(s > 0)) return 1;
  const double p = std::pow(10.0, std::floor(std::log10(s)));
  for (double m : {1.0, 2.0, 2.5, 5.0, 10.0}) {
    const double c = m * p;
    if (std::abs(c - s) <= 0.05 * c) return c;
  }
  return s;
}
int levelFor(std::int64_t n) {
  int l = 0;
  while ((std::int64_t(1) << l) < n) ++l;
  return l;
}
}  // namespace

QuadtreeFrame placeGridTiles(const std::vector<GridTile>& tiles, std::vector<TileKey>& keys) {
  QuadtreeFrame f;
  keys.clear();
  if (tiles.empty()) return f;
  std::vector<double> ext;
  int minX = tiles[0].ix, maxX = minX, minY = tiles[0].iy, maxY = minY;
  for (const auto& t : tiles) {
    minX = std::min(minX, t.ix); maxX = std::max(maxX, t.ix);
    minY = std::min(minY, t.iy); maxY = std::max(maxY, t.iy);
    if (!t.bounds.empty())
      ext.push_back(std::max(t.bounds.max[0] - t.bounds.min[0], t.bounds.max[1] - t.bounds.min[1]));
  }
  const double s = snapRound(median(ext));
  std::vector<double> ox, oy;
  for (const auto& t : tiles) {
    if (t.bounds.empty()) continue;
    ox.push_back(std::round((t.bounds.min[0] - t.ix * s) * 1000.0) / 1000.0);
    oy.push_back(std::round((t.bounds.min[1] - t.iy * s) * 1000.0) / 1000.0);
  }
  // Origin of grid index 0; the quadtree starts at the smallest index present.
  double o0x = median(ox), o0y = median(oy);
  // Tiles rarely reach their cell's lower sides exactly; snap the origin to the size grid
  // when it is within 5% of a cell of a multiple of s.
  auto snapOrigin = [&](double o) {
    const double k = std::round(o / s);
    return std::abs(o - k * s) < 0.05 * s ? k * s : o;
  };
  o0x = snapOrigin(o0x);
  o0y = snapOrigin(o0y);
  f.leafLevel = levelFor(std::max(maxX - minX + 1, maxY - minY + 1));
  f.rootSize = s * double(std::int64_t(1) << f.leafLevel);
  f.originX = o0x + minX * s;
  f.originY = o0y + minY * s;
  for (const auto& t : tiles)
    keys.push_back({std::uint8_t(f.leafLevel), std::uint32_t(t.ix - minX), std::uint32_t(t.iy - minY)});
  return f;
}

QuadtreeFrame placeBoundedTiles(const std::vector<Box3>& bounds, std::vector<TileKey>& keys) {
  QuadtreeFrame f;
  keys.assign(bounds.size(), TileKey{});
  Box3 all;
  std::vector<double> ext;
  for (const auto& b : bounds) {
    all.extend(b);
    if (!b.empty()) ext.push_back(std::max(b.max[0] - b.min[0], b.max[1] - b.min[1]));
  }
  if (all.empty()) return f;
  const double span = std::max({all.max[0] - all.min[0], all.max[1] - all.min[1], 1e-6});
  const double cell = std::max(median(ext), span / 1024.0);
  f.originX = all.min[0];
  f.originY = all.min[1];
  f.leafLevel = std::min(levelFor(std::int64_t(std::ceil(span / cell))), TileKey::kMaxLevel);
  f.rootSize = span * (1 + 1e-9);
  // Go deeper until every tile centre has its own cell.
  for (;;) {
    std::map<std::pair<std::uint32_t, std::uint32_t>, int> used;
    bool clash = false;
    const double s = f.nodeSize(f.leafLevel);
    for (std::size_t i = 0; i < bounds.size(); ++i) {
      const auto c = bounds[i].empty() ? all.center() : bounds[i].center();
      const auto cx = std::uint32_t(std::clamp((c[0] - f.originX) / s, 0.0, double((1u << f.leafLevel) - 1)));
      const auto cy = std::uint32_t(std::clamp((c[1] - f.originY) / s, 0.0, double((1u << f.leafLevel) - 1)));
      keys[i] = {std::uint8_t(f.leafLevel), cx, cy};
      if (++used[{cx, cy}] > 1) clash = true;
    }
    if (!clash || f.leafLevel >= 20) break;
    ++f.leafLevel;
  }
  return f;
}

}  // namespace citylod
