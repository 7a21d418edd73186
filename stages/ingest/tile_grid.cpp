#include "stages/ingest/tile_grid.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <cctype>
#include <limits>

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
// Reads an integer with an optional sign ("+012", "-3", "11") at s[pos]; advances pos.
bool readOptSigned(const std::string& s, std::size_t& pos, int& out) {
  std::size_t i = pos;
  bool neg = false;
  if (i < s.size() && (s[i] == '+' || s[i] == '-')) neg = s[i++] == '-';
  const std::size_t d0 = i;
  long v = 0;
  while (i < s.size() && std::isdigit(static_cast<unsigned char>(s[i])) && i - d0 < 9) v = v * 10 + (s[i++] - '0');
  if (i == d0 || (i < s.size() && std::isdigit(static_cast<unsigned char>(s[i])))) return false;
  out = int(neg ? -v : v);
  pos = i;
  return true;
}
}  // namespace

bool parseAnyTileGridName(const std::string& name, int& ix, int& iy) {
  if (name.size() < 5) return false;
  std::string head = name.substr(0, 4);
  for (auto& c : head) c = char(std::tolower(static_cast<unsigned char>(c)));
  if (head != "tile" || (name[4] != '_' && name[4] != '-')) return false;
  std::size_t pos = 5;
  int x = 0, y = 0;
  if (!readOptSigned(name, pos, x)) return false;
  if (pos >= name.size() || (name[pos] != '_' && name[pos] != '-')) return false;
  ++pos;
  if (!readOptSigned(name, pos, y)) return false;
  if (pos < name.size() && name[pos] != '_' && name[pos] != '-' && name[pos] != '.') return false;
  ix = x;
  iy = y;
  return true;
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

QuadtreeFrame placeTiles(std::vector<GridTile> tiles, const std::vector<bool>& named, std::vector<TileKey>& keys,
                         std::string& how) {
  keys.clear();
  how.clear();
  if (tiles.empty()) return QuadtreeFrame{};
  std::vector<Box3> boxes;
  for (const auto& t : tiles) boxes.push_back(t.bounds);
  std::size_t nNamed = 0;
  for (std::size_t i = 0; i < tiles.size(); ++i) nNamed += named[i] ? 1 : 0;
  auto distinct = [](const std::vector<GridTile>& t) {
    std::set<std::pair<int, int>> cells;
    for (const auto& g : t)
      if (!cells.emplace(g.ix, g.iy).second) return false;
    return true;
  };
  // Last resort for tiles that lie on top of each other (bounds cannot tell them apart): the
  // named ones by their names, the others in the cells after the last named column.
  auto overlapping = [&](const std::string& why) {
    int maxX = std::numeric_limits<int>::min(), minY = std::numeric_limits<int>::max();
    for (std::size_t i = 0; i < tiles.size(); ++i)
      if (named[i]) maxX = std::max(maxX, tiles[i].ix), minY = std::min(minY, tiles[i].iy);
    if (nNamed == 0) maxX = -1, minY = 0;
    int next = maxX + 1;
    for (std::size_t i = 0; i < tiles.size(); ++i)
      if (!named[i]) tiles[i].ix = next++, tiles[i].iy = minY;
    how = "names, the other tiles next to them (" + why + ")";
    return placeGridTiles(tiles, keys);
  };
  auto byBounds = [&](const std::string& why) {
    QuadtreeFrame f = placeBoundedTiles(boxes, keys);
    if (std::set<TileKey>(keys.begin(), keys.end()).size() == keys.size()) {
      how = "bounds (" + why + ")";
      return f;
    }
    return overlapping(why + "; tiles lie on top of each other");
  };
  if (nNamed == tiles.size() && std::all_of(tiles.begin(), tiles.end(), [](const GridTile& t) { return t.bounds.empty(); })) {
    how = "names";
    return placeGridTiles(tiles, keys);
  }
  std::vector<double> ext;
  for (const auto& t : tiles)
    if (!t.bounds.empty()) ext.push_back(std::max(t.bounds.max[0] - t.bounds.min[0], t.bounds.max[1] - t.bounds.min[1]));
  if (ext.empty()) return nNamed == tiles.size() ? (how = "names", placeGridTiles(tiles, keys)) : overlapping("no tile has bounds");
  const double s = snapRound(median(ext));
  auto snapOrigin = [&](double o) {
    const double k = std::round(o / s);
    return std::abs(o - k * s) < 0.05 * s ? k * s : o;
  };
  // Indices from the bounds' centres on a grid of origin (o0x, o0y) for the tiles that `use`.
  auto fromBounds = [&](std::vector<GridTile>& t, double o0x, double o0y, const std::vector<bool>& keepName) {
    for (std::size_t i = 0; i < t.size(); ++i) {
      if (keepName[i]) continue;
      if (t[i].bounds.empty()) return false;
      const auto c = t[i].bounds.center();
      t[i].ix = int(std::floor((c[0] - o0x) / s));
      t[i].iy = int(std::floor((c[1] - o0y) / s));
    }
    return distinct(t);
  };
  std::string why;
  // 1. The names, where they are the tiles' places; the tiles without one by their bounds.
  if (nNamed > 0) {
    std::vector<double> ox, oy;
    for (std::size_t i = 0; i < tiles.size(); ++i) {
      if (!named[i] || tiles[i].bounds.empty()) continue;
      ox.push_back(std::round((tiles[i].bounds.min[0] - tiles[i].ix * s) * 1000.0) / 1000.0);
      oy.push_back(std::round((tiles[i].bounds.min[1] - tiles[i].iy * s) * 1000.0) / 1000.0);
    }
    bool consistent = !ox.empty();
    const double o0x = consistent ? snapOrigin(median(ox)) : 0, o0y = consistent ? snapOrigin(median(oy)) : 0;
    for (std::size_t i = 0; i < tiles.size() && consistent; ++i) {
      if (!named[i] || tiles[i].bounds.empty()) continue;
      const auto c = tiles[i].bounds.center();
      const double fx = (c[0] - o0x) / s - tiles[i].ix, fy = (c[1] - o0y) / s - tiles[i].iy;
      if (fx < -0.1 || fx > 1.1 || fy < -0.1 || fy > 1.1) consistent = false;
    }
    if (consistent) {
      std::vector<GridTile> t = tiles;
      if (fromBounds(t, o0x, o0y, named)) {
        how = nNamed == tiles.size() ? "names" : "names and bounds";
        return placeGridTiles(t, keys);
      }
      why = "two tiles fall into one grid cell";
    } else {
      why = "names are not grid positions";
    }
  }
  // 2. Every tile by its bounds on the tile grid: the origin from every lower corner modulo the size.
  double rx = std::numeric_limits<double>::infinity(), ry = rx;
  for (const auto& t : tiles)
    if (!t.bounds.empty()) rx = std::min(rx, t.bounds.min[0]), ry = std::min(ry, t.bounds.min[1]);
  std::vector<double> ox, oy;
  for (const auto& t : tiles) {
    if (t.bounds.empty()) continue;
    ox.push_back(t.bounds.min[0] - s * std::round((t.bounds.min[0] - rx) / s));
    oy.push_back(t.bounds.min[1] - s * std::round((t.bounds.min[1] - ry) / s));
  }
  std::vector<GridTile> t = tiles;
  if (fromBounds(t, snapOrigin(median(ox)), snapOrigin(median(oy)), std::vector<bool>(tiles.size(), false))) {
    how = why.empty() ? "bounds on the tile grid" : "bounds on the tile grid (" + why + ")";
    return placeGridTiles(t, keys);
  }
  // 3. Irregular tiles: one cell each, as deep as needed (placeBoundedTiles).
  return byBounds(why.empty() ? "two tiles fall into one cell of the tile grid" : why);
}

}  // namespace citylod
