// Synthetic textured city generator (see synth.h for the layout and the guarantees).
//
// Everything random comes from splitmix64 hashes of (seed, what, where), so a tile's content
// depends only on the options and its grid index, never on the order tiles are written in;
// the ground height and colour depend only on world coordinates, so neighbours agree at
// their shared border.
#include "tools/synth/synth.h"

#include <algorithm>
#include <atomic>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <thread>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

namespace fs = std::filesystem;

namespace citylod {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kGutter = 2;  ///< pixels of padding around each chart (filled with the chart's edge colours)

std::uint64_t mix64(std::uint64_t z) {
  z += 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}
std::uint64_t hash4(std::uint64_t a, std::uint64_t b, std::uint64_t c = 0, std::uint64_t d = 0) {
  return mix64(mix64(mix64(mix64(a) ^ b) ^ c) ^ d);
}
/// [0, 1) from a hash.
double unit(std::uint64_t h) { return double(h >> 11) * (1.0 / 9007199254740992.0); }

struct Rng {
  std::uint64_t state;
  std::uint64_t next() { return mix64(state++); }
  double uniform(double a, double b) { return a + (b - a) * unit(next()); }
  int below(int n) { return int(next() % std::uint64_t(n)); }
};

/// Smooth value noise in [0, 1] on a unit lattice.
double valueNoise(double x, double y, std::uint64_t salt) {
  const double fx = std::floor(x), fy = std::floor(y);
  const auto ix = std::uint64_t(std::int64_t(fx)), iy = std::uint64_t(std::int64_t(fy));
  double tx = x - fx, ty = y - fy;
  tx = tx * tx * (3 - 2 * tx);
  ty = ty * ty * (3 - 2 * ty);
  const double v00 = unit(hash4(salt, ix, iy)), v10 = unit(hash4(salt, ix + 1, iy));
  const double v01 = unit(hash4(salt, ix, iy + 1)), v11 = unit(hash4(salt, ix + 1, iy + 1));
  return (v00 * (1 - tx) + v10 * tx) * (1 - ty) + (v01 * (1 - tx) + v11 * tx) * ty;
}

using Rgb = std::array<double, 3>;

Rgb lerp(const Rgb& a, const Rgb& b, double t) {
  return {a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t};
}
Rgb shade(const Rgb& c, double f) { return {c[0] * f, c[1] * f, c[2] * f}; }

std::string tileName(int ix, int iy) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "Tile_%+04d_%+04d", ix, iy);
  return buf;
}

void appendNumber(std::string& s, double v) {
  char buf[40];
  auto [p, ec] = std::to_chars(buf, buf + sizeof buf, v);
  s.append(buf, p);
}
void appendNumber(std::string& s, float v) {
  char buf[40];
  auto [p, ec] = std::to_chars(buf, buf + sizeof buf, v);
  s.append(buf, p);
}
void appendNumber(std::string& s, std::size_t v) {
  char buf[24];
  auto [p, ec] = std::to_chars(buf, buf + sizeof buf, v);
  s.append(buf, p);
}

bool writeFile(const fs::path& path, const void* data, std::size_t size, Diagnostics& diag) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  if (!f || !f.write(static_cast<const char*>(data), std::streamsize(size)) || !f.flush()) {
    diag.error(path.string(), "cannot write file");
    return false;
  }
  return true;
}

std::string xmlEscape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '&') o += "&amp;";
    else if (c == '<') o += "&lt;";
    else if (c == '>') o += "&gt;";
    else o += c;
  }
  return o;
}

// ---- what a tile is made of ----------------------------------------------------------------

enum class ChartKind { Ground, Facade, RoofFlat, RoofTiles };

struct Building {
  Rgb wall, roof;
  double floorHeight = 3.2, bayWidth = 3.0;
  std::uint64_t salt = 0;
};

struct Chart {
  ChartKind kind = ChartKind::Ground;
  double wm = 1, hm = 1;         ///< chart extent in metres (s along wm, t along hm)
  double x0 = 0, y0 = 0, x1 = 1, y1 = 1;  ///< ground: world rectangle
  double patternTop = 1e30;      ///< façade: windows only below this height (metres in chart)
  int building = -1;
  int pw = 0, ph = 0;            ///< pixels (without gutter)
  int px = 0, py = 0;            ///< top-left pixel in the atlas (without gutter)
};

struct Corner {
  int chart;
  double s, t;  ///< chart coordinates in [0, 1], t up
};

struct TileGeometry {
  std::vector<std::array<double, 3>> positions;
  std::vector<Corner> corners;                    ///< one vt each (buildings; ground vt come first)
  std::vector<std::array<std::size_t, 6>> faces;  ///< v, vt, v, vt, v, vt (0-based)
  std::vector<Chart> charts;
  std::vector<Building> buildings;
};

/// Context of one tile's generation.
struct TileGen {
  const SynthOptions& o;
  int ix, iy;
  int lotsPerSide;
  double lotSize, streetHalfWidth, sidewalk;
  TileGeometry g;
  std::size_t groundVt = 0;  ///< vt written for the ground before the building corners
};

/// Grid coordinate of global ground grid line `k`; exactly i*tileSize on tile planes, and a
/// function of k only, so both tiles that share a line compute the same bits.
double gridCoord(std::int64_t k, const SynthOptions& o) {
  const std::int64_t n = o.groundCells;
  if (k % n == 0) return double(k / n) * o.tileSize;
  return double(k) * o.tileSize / double(n);
}

void addPolygon(TileGen& tg, const std::vector<std::array<double, 3>>& pts, const std::vector<std::array<double, 2>>& st,
                int chart) {
  auto& g = tg.g;
  const std::size_t v0 = g.positions.size();
  const std::size_t t0 = tg.groundVt + g.corners.size();
  for (std::size_t k = 0; k < pts.size(); ++k) {
    g.positions.push_back(pts[k]);
    g.corners.push_back({chart, st[k][0], st[k][1]});
  }
  for (std::size_t k = 1; k + 1 < pts.size(); ++k)
    g.faces.push_back({v0, t0, v0 + k, t0 + k, v0 + k + 1, t0 + k + 1});
}

int addChart(TileGen& tg, ChartKind kind, double wm, double hm, int building, double patternTop = 1e30) {
  Chart c;
  c.kind = kind;
  c.wm = std::max(wm, 1e-3);
  c.hm = std::max(hm, 1e-3);
  c.building = building;
  c.patternTop = patternTop;
  tg.g.charts.push_back(c);
  return int(tg.g.charts.size() - 1);
}

/// Walls from the footprint ring (CCW from above), bottom zb, top zt. Each wall its own chart.
void addWalls(TileGen& tg, const std::vector<std::array<double, 2>>& ring, double zb, double zt, int b) {
  for (std::size_t k = 0; k < ring.size(); ++k) {
    const auto& p = ring[k];
    const auto& q = ring[(k + 1) % ring.size()];
    const double len = std::hypot(q[0] - p[0], q[1] - p[1]);
    const int c = addChart(tg, ChartKind::Facade, len, zt - zb, b);
    addPolygon(tg, {{p[0], p[1], zb}, {q[0], q[1], zb}, {q[0], q[1], zt}, {p[0], p[1], zt}},
               {{0, 0}, {1, 0}, {1, 1}, {0, 1}}, c);
  }
}

double footprintBase(const std::vector<std::array<double, 2>>& ring, const SynthOptions& o) {
  double lo[2] = {1e300, 1e300}, hi[2] = {-1e300, -1e300};
  for (const auto& p : ring)
    for (int a = 0; a < 2; ++a) {
      lo[a] = std::min(lo[a], p[std::size_t(a)]);
      hi[a] = std::max(hi[a], p[std::size_t(a)]);
    }
  double z = 1e300;
  for (int i = 0; i <= 6; ++i)
    for (int j = 0; j <= 6; ++j)
      z = std::min(z, synthGroundHeight(lo[0] + (hi[0] - lo[0]) * i / 6.0, lo[1] + (hi[1] - lo[1]) * j / 6.0, o.seed));
  return z - 0.5;  // sunk a little so no gap shows between wall and terrain
}

void addBuilding(TileGen& tg, Rng& rng, double ax0, double ay0, double ax1, double ay1) {
  const double avail = std::min(ax1 - ax0, ay1 - ay0);
  Building bd;
  static const Rgb walls[] = {{205, 195, 175}, {180, 170, 160}, {220, 215, 205}, {170, 120, 95},
                              {150, 160, 170}, {200, 180, 140}, {120, 125, 130}};
  bd.wall = walls[rng.below(7)];
  bd.wall = shade(bd.wall, rng.uniform(0.85, 1.1));
  bd.floorHeight = rng.uniform(2.9, 3.6);
  bd.bayWidth = rng.uniform(2.4, 3.6);
  bd.salt = rng.next();
  const int type = rng.below(4);  // 0,1: box; 2: gable house; 3: tower

  bd.roof = type == 2 ? (rng.below(2) ? Rgb{150, 70, 50} : Rgb{80, 82, 88}) : Rgb{125, 122, 118};
  tg.g.buildings.push_back(bd);
  const int b = int(tg.g.buildings.size() - 1);
  const double cxMid = 0.5 * (ax0 + ax1), cyMid = 0.5 * (ay0 + ay1);

  if (type == 3) {  // hexagonal or octagonal tower, flat roof
    const int n = rng.below(2) ? 8 : 6;
    const double r = rng.uniform(0.3, 0.5) * avail;
    const double rot = rng.uniform(0, kPi);
    const double cx = cxMid + rng.uniform(-1, 1) * (0.5 * (ax1 - ax0) - r);
    const double cy = cyMid + rng.uniform(-1, 1) * (0.5 * (ay1 - ay0) - r);
    std::vector<std::array<double, 2>> ring, local;
    for (int k = 0; k < n; ++k) {
      const double a = rot + 2 * kPi * k / n;
      ring.push_back({cx + r * std::cos(a), cy + r * std::sin(a)});
      local.push_back({r * std::cos(a - rot), r * std::sin(a - rot)});
    }
    const double zb = footprintBase(ring, tg.o);
    const double zt = zb + 0.5 + rng.uniform(20, 55);
    addWalls(tg, ring, zb, zt, b);
    const int c = addChart(tg, ChartKind::RoofFlat, 2 * r, 2 * r, b);
    std::vector<std::array<double, 3>> pts;
    std::vector<std::array<double, 2>> st;
    for (int k = 0; k < n; ++k) {
      pts.push_back({ring[std::size_t(k)][0], ring[std::size_t(k)][1], zt});
      st.push_back({(local[std::size_t(k)][0] + r) / (2 * r), (local[std::size_t(k)][1] + r) / (2 * r)});
    }
    addPolygon(tg, pts, st, c);
    return;
  }

  // Rectangle with half extents a (along e1) and b2 (along e2 = e1 turned 90° CCW).
  double a = rng.uniform(0.3, 0.5) * avail, b2 = rng.uniform(0.3, 0.5) * avail;
  if (type == 2 && b2 > a) std::swap(a, b2);  // the ridge runs along the longer side
  const double rot = rng.below(2) ? rng.uniform(-0.45, 0.45) : 0.0;
  const double cr = std::cos(rot), sr = std::sin(rot);
  double ha = a * std::abs(cr) + b2 * std::abs(sr), hb = a * std::abs(sr) + b2 * std::abs(cr);
  const double scale = std::min({1.0, 0.5 * (ax1 - ax0) / ha, 0.5 * (ay1 - ay0) / hb}) * 0.999;
  a *= scale;
  b2 *= scale;
  ha *= scale;
  hb *= scale;
  const double cx = cxMid + rng.uniform(-1, 1) * std::max(0.0, 0.5 * (ax1 - ax0) - ha);
  const double cy = cyMid + rng.uniform(-1, 1) * std::max(0.0, 0.5 * (ay1 - ay0) - hb);
  auto at = [&](double u, double v) { return std::array<double, 2>{cx + u * cr - v * sr, cy + u * sr + v * cr}; };
  const std::vector<std::array<double, 2>> ring = {at(-a, -b2), at(a, -b2), at(a, b2), at(-a, b2)};
  const double zb = footprintBase(ring, tg.o);

  if (type != 2) {  // box, flat roof
    const double zt = zb + 0.5 + rng.uniform(8, 35);
    addWalls(tg, ring, zb, zt, b);
    const int c = addChart(tg, ChartKind::RoofFlat, 2 * a, 2 * b2, b);
    addPolygon(tg,
               {{ring[0][0], ring[0][1], zt}, {ring[1][0], ring[1][1], zt}, {ring[2][0], ring[2][1], zt},
                {ring[3][0], ring[3][1], zt}},
               {{0, 0}, {1, 0}, {1, 1}, {0, 1}}, c);
    return;
  }

  // Gable house: long walls to the eaves, gable ends as pentagons, two roof slopes.
  const double ze = zb + 0.5 + rng.uniform(5, 12);
  const double rise = rng.uniform(0.4, 0.9) * b2;
  const double zr = ze + rise;
  const auto r0 = at(-a, 0), r1 = at(a, 0);
  const double te = (ze - zb) / (zr - zb);
  for (int side = 0; side < 2; ++side) {
    const auto& p = ring[std::size_t(2 * side)];
    const auto& q = ring[std::size_t(2 * side + 1)];
    const int c = addChart(tg, ChartKind::Facade, 2 * a, ze - zb, b);
    addPolygon(tg, {{p[0], p[1], zb}, {q[0], q[1], zb}, {q[0], q[1], ze}, {p[0], p[1], ze}},
               {{0, 0}, {1, 0}, {1, 1}, {0, 1}}, c);
  }
  for (int end = 0; end < 2; ++end) {
    const auto& p = ring[end == 0 ? 1u : 3u];
    const auto& q = ring[end == 0 ? 2u : 0u];
    const auto& r = end == 0 ? r1 : r0;
    const int c = addChart(tg, ChartKind::Facade, 2 * b2, zr - zb, b, ze - zb);
    addPolygon(tg, {{p[0], p[1], zb}, {q[0], q[1], zb}, {q[0], q[1], ze}, {r[0], r[1], zr}, {p[0], p[1], ze}},
               {{0, 0}, {1, 0}, {1, te}, {0.5, 1}, {0, te}}, c);
  }
  const double slope = std::hypot(b2, rise);
  const int c0 = addChart(tg, ChartKind::RoofTiles, 2 * a, slope, b);
  addPolygon(tg, {{ring[0][0], ring[0][1], ze}, {ring[1][0], ring[1][1], ze}, {r1[0], r1[1], zr}, {r0[0], r0[1], zr}},
             {{0, 0}, {1, 0}, {1, 1}, {0, 1}}, c0);
  const int c1 = addChart(tg, ChartKind::RoofTiles, 2 * a, slope, b);
  addPolygon(tg, {{ring[2][0], ring[2][1], ze}, {ring[3][0], ring[3][1], ze}, {r0[0], r0[1], zr}, {r1[0], r1[1], zr}},
             {{0, 0}, {1, 0}, {1, 1}, {0, 1}}, c1);
}

// ---- texture painting ----------------------------------------------------------------------

Rgb groundColour(const TileGen& tg, double x, double y) {
  const std::uint64_t seed = tg.o.seed;
  const double lot = tg.lotSize, w = tg.streetHalfWidth;
  const double fx = std::abs(x - lot * std::round(x / lot)), fy = std::abs(y - lot * std::round(y / lot));
  const double d = std::min(fx, fy);
  const double grain = unit(hash4(seed, 0x6A1Full, std::uint64_t(std::int64_t(std::floor(x * 12))),
                                  std::uint64_t(std::int64_t(std::floor(y * 12))))) - 0.5;
  if (d < w) {
    const double n = valueNoise(x * 0.4, y * 0.4, seed * 7 + 3);
    Rgb c = shade({72, 72, 75}, 0.85 + 0.3 * n + 0.12 * grain);
    const bool crossing = fx < w && fy < w;
    const double along = fx < fy ? y : x;
    if (!crossing && d < 0.12 * w && std::fmod(std::abs(along), 6.0) < 3.0) c = {225, 220, 200};
    return c;
  }
  if (d < w + tg.sidewalk) return shade({158, 155, 148}, 0.92 + 0.16 * grain);
  const double n = valueNoise(x / 9, y / 9, seed * 7 + 5);
  const Rgb grass{68, 112, 52}, paving{132, 124, 112};
  Rgb c = lerp(paving, grass, std::clamp((n - 0.45) * 5, 0.0, 1.0));
  return shade(c, 0.85 + 0.25 * valueNoise(x * 0.8, y * 0.8, seed * 7 + 9) + 0.15 * grain);
}

Rgb facadeColour(const Building& b, const Chart& c, double xm, double ym, double grain) {
  Rgb wall = shade(b.wall, 0.95 + 0.08 * grain);
  if (ym > c.patternTop) return wall;  // gable triangle above the eaves
  const double top = std::min(c.hm, c.patternTop);
  if (ym > top - 0.45) return shade(wall, 0.8);  // parapet / eave band
  const double fl = std::fmod(ym, b.floorHeight), bay = std::fmod(xm, b.bayWidth);
  const double ww = 0.5 * b.bayWidth, x0 = 0.5 * (b.bayWidth - ww);
  const bool ground = ym < b.floorHeight;
  const double sill = ground ? 0.4 : 0.9, wh = ground ? 2.2 : 1.5;
  if (xm > 0.6 && xm < c.wm - 0.6 && bay > x0 && bay < x0 + ww && fl > sill && fl < sill + wh) {
    const double g = (fl - sill) / wh;
    return shade(Rgb{40, 52, 68}, 0.8 + 0.5 * g + 0.1 * grain);
  }
  if (std::abs(fl) < 0.12) return shade(wall, 0.88);  // floor line
  return wall;
}

Rgb roofColour(const Building& b, const Chart& c, double xm, double ym, double grain) {
  if (c.kind == ChartKind::RoofTiles) {
    const double row = std::fmod(ym, 0.35);
    const double f = row < 0.05 ? 0.7 : 0.95 + 0.1 * unit(hash4(b.salt, std::uint64_t(ym / 0.35), std::uint64_t(xm / 0.25)));
    return shade(b.roof, f + 0.06 * grain);
  }
  if (xm < 0.4 || ym < 0.4 || xm > c.wm - 0.4 || ym > c.hm - 0.4) return shade(b.roof, 0.75);  // parapet
  // A rooftop plant box in the middle third.
  const double bx = c.wm * (0.3 + 0.2 * unit(b.salt)), by = c.hm * (0.3 + 0.2 * unit(b.salt >> 7));
  if (xm > bx && xm < bx + c.wm * 0.2 && ym > by && ym < by + c.hm * 0.2) return shade({170, 172, 175}, 0.95 + 0.05 * grain);
  return shade(b.roof, 0.9 + 0.2 * valueNoise(xm * 0.7, ym * 0.7, b.salt) + 0.1 * grain);
}

void paintChart(const TileGen& tg, const Chart& c, cv::Mat& atlas) {
  const int t = atlas.rows;
  const std::uint64_t tileSalt = hash4(tg.o.seed, 0x7113ull, std::uint64_t(tg.ix), std::uint64_t(tg.iy));
  for (int py = std::max(0, c.py - kGutter); py < std::min(t, c.py + c.ph + kGutter); ++py) {
    const double tt = std::clamp(1.0 - double(py - c.py) / double(c.ph - 1), 0.0, 1.0);
    auto* row = atlas.ptr<cv::Vec3b>(py);
    for (int px = std::max(0, c.px - kGutter); px < std::min(t, c.px + c.pw + kGutter); ++px) {
      const double s = std::clamp(double(px - c.px) / double(c.pw - 1), 0.0, 1.0);
      Rgb col;
      if (c.kind == ChartKind::Ground) {
        col = groundColour(tg, c.x0 + s * (c.x1 - c.x0), c.y0 + tt * (c.y1 - c.y0));
      } else {
        const Building& b = tg.g.buildings[std::size_t(c.building)];
        const double grain = unit(hash4(tileSalt, std::uint64_t(px), std::uint64_t(py))) - 0.5;
        col = c.kind == ChartKind::Facade ? facadeColour(b, c, s * c.wm, tt * c.hm, grain)
                                          : roofColour(b, c, s * c.wm, tt * c.hm, grain);
      }
      row[px] = cv::Vec3b(cv::saturate_cast<std::uint8_t>(col[2]), cv::saturate_cast<std::uint8_t>(col[1]),
                          cv::saturate_cast<std::uint8_t>(col[0]));
    }
  }
}

/// Shelf packing of the charts (tallest first) into a size x size atlas at `density` pixels per
/// metre for building charts (ground charts keep their size). False when they do not fit.
bool packCharts(std::vector<Chart>& charts, int size, double density) {
  for (auto& c : charts) {
    if (c.kind == ChartKind::Ground) continue;
    c.pw = std::max(2, int(std::ceil(c.wm * density)));
    c.ph = std::max(2, int(std::ceil(c.hm * density)));
  }
  std::vector<std::size_t> order(charts.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    if (charts[a].ph != charts[b].ph) return charts[a].ph > charts[b].ph;
    if (charts[a].pw != charts[b].pw) return charts[a].pw > charts[b].pw;
    return a < b;
  });
  int x = 0, y = 0, shelf = 0;
  for (std::size_t i : order) {
    Chart& c = charts[i];
    const int w = c.pw + 2 * kGutter, h = c.ph + 2 * kGutter;
    if (w > size) return false;
    if (x + w > size) {
      y += shelf;
      x = 0;
      shelf = 0;
    }
    if (y + h > size) return false;
    c.px = x + kGutter;
    c.py = y + kGutter;
    x += w;
    shelf = std::max(shelf, h);
  }
  return true;
}

/// Builds one tile: ground grid (2x2 charts), buildings, chart layout.
bool buildTile(TileGen& tg, Diagnostics& diag, const std::string& where) {
  const SynthOptions& o = tg.o;
  const int n = o.groundCells;
  const std::int64_t gx0 = std::int64_t(tg.ix) * n, gy0 = std::int64_t(tg.iy) * n;
  auto& g = tg.g;
  // Ground vertices, row-major (b outer), (n+1)^2.
  for (int b = 0; b <= n; ++b)
    for (int a = 0; a <= n; ++a) {
      const double x = gridCoord(gx0 + a, o), y = gridCoord(gy0 + b, o);
      g.positions.push_back({x, y, synthGroundHeight(x, y, o.seed)});
    }
  const int cs = n >= 2 ? 2 : 1;  // charts per side
  const int T = o.textureSize;
  const double groundDensity = double(T / 4 - 2 * kGutter) / (o.tileSize / 2);
  struct GroundChart { int a0, a1, b0, b1, chart; std::size_t vt0; };
  std::vector<GroundChart> gcs;
  for (int cb = 0; cb < cs; ++cb)
    for (int ca = 0; ca < cs; ++ca) {
      GroundChart gc{n * ca / cs, n * (ca + 1) / cs, n * cb / cs, n * (cb + 1) / cs, 0, tg.groundVt};
      Chart c;
      c.kind = ChartKind::Ground;
      c.x0 = gridCoord(gx0 + gc.a0, o);
      c.x1 = gridCoord(gx0 + gc.a1, o);
      c.y0 = gridCoord(gy0 + gc.b0, o);
      c.y1 = gridCoord(gy0 + gc.b1, o);
      c.wm = c.x1 - c.x0;
      c.hm = c.y1 - c.y0;
      c.pw = std::max(2, int(std::lround(c.wm * groundDensity)));
      c.ph = std::max(2, int(std::lround(c.hm * groundDensity)));
      g.charts.push_back(c);
      gc.chart = int(g.charts.size() - 1);
      tg.groundVt += std::size_t(gc.a1 - gc.a0 + 1) * std::size_t(gc.b1 - gc.b0 + 1);
      gcs.push_back(gc);
    }
  for (const auto& gc : gcs) {
    const std::size_t w = std::size_t(gc.a1 - gc.a0 + 1);
    for (int b = gc.b0; b < gc.b1; ++b)
      for (int a = gc.a0; a < gc.a1; ++a) {
        auto v = [&](int aa, int bb) { return std::size_t(bb) * std::size_t(n + 1) + std::size_t(aa); };
        auto t = [&](int aa, int bb) { return gc.vt0 + std::size_t(bb - gc.b0) * w + std::size_t(aa - gc.a0); };
        g.faces.push_back({v(a, b), t(a, b), v(a + 1, b), t(a + 1, b), v(a + 1, b + 1), t(a + 1, b + 1)});
        g.faces.push_back({v(a, b), t(a, b), v(a + 1, b + 1), t(a + 1, b + 1), v(a, b + 1), t(a, b + 1)});
      }
  }

  // Buildings, one per lot, lots chosen by a deterministic shuffle.
  Rng rng{hash4(o.seed, 0xB17D1ull, std::uint64_t(tg.ix), std::uint64_t(tg.iy))};
  const int k = tg.lotsPerSide;
  std::vector<int> lots(std::size_t(k * k));
  for (int i = 0; i < k * k; ++i) lots[std::size_t(i)] = i;
  for (int i = k * k - 1; i > 0; --i) std::swap(lots[std::size_t(i)], lots[std::size_t(rng.below(i + 1))]);
  const double inset = tg.streetHalfWidth + tg.sidewalk + 0.05 * tg.lotSize;
  for (int i = 0; i < o.buildingsPerTile; ++i) {
    const int lot = lots[std::size_t(i)];
    const double lx = tg.ix * o.tileSize + (lot % k) * tg.lotSize, ly = tg.iy * o.tileSize + (lot / k) * tg.lotSize;
    addBuilding(tg, rng, lx + inset, ly + inset, lx + tg.lotSize - inset, ly + tg.lotSize - inset);
  }

  // Chart layout: façades get up to twice the ground's texel density (they are seen up
  // close); shrink it until everything fits.
  double density = 2 * groundDensity;
  while (!packCharts(g.charts, T, density)) {
    density *= 0.9;
    if (density < 1e-3) {
      diag.error(where, "the atlas (" + std::to_string(T) + " px) cannot hold " + std::to_string(g.charts.size()) +
                            " charts; raise textureSize or lower buildingsPerTile");
      return false;
    }
  }
  return true;
}

std::array<float, 2> chartUv(const Chart& c, double s, double t, int size) {
  // Texel centres of the chart's first and last pixels map to s (t) = 0 and 1; OBJ v is up.
  const double u = (c.px + 0.5 + s * (c.pw - 1)) / size;
  const double vImg = (c.py + 0.5 + (1 - t) * (c.ph - 1)) / size;
  return {float(u), float(1.0 - vImg)};
}

bool writeTile(const fs::path& dir, TileGen& tg, SynthTileInfo& info, Diagnostics& diag) {
  const SynthOptions& o = tg.o;
  const std::string name = tileName(tg.ix, tg.iy);
  const int T = o.textureSize;
  auto& g = tg.g;

  // Atlas.
  cv::Mat atlas(T, T, CV_8UC3, cv::Scalar(0, 0, 0));
  for (const auto& c : g.charts) paintChart(tg, c, atlas);
  if (o.colourDrift > 0) {
    Rng drift{hash4(o.seed, 0xD21F7ull, std::uint64_t(tg.ix), std::uint64_t(tg.iy))};
    for (auto& gc : info.gain) gc = 1.0 + o.colourDrift * drift.uniform(-0.5, 0.5);
    std::vector<cv::Mat> ch;
    cv::split(atlas, ch);
    for (int c = 0; c < 3; ++c) ch[std::size_t(c)].convertTo(ch[std::size_t(c)], CV_8U, info.gain[std::size_t(2 - c)]);
    cv::merge(ch, atlas);
  }
  std::vector<std::uint8_t> jpg;
  try {
    if (!cv::imencode(".jpg", atlas, jpg, {cv::IMWRITE_JPEG_QUALITY, std::clamp(o.jpegQuality, 1, 100)})) {
      diag.error((dir / (name + "_0.jpg")).string(), "JPEG encoding failed");
      return false;
    }
  } catch (const cv::Exception& e) {
    diag.error((dir / (name + "_0.jpg")).string(), std::string("JPEG encoding failed: ") + e.what());
    return false;
  }
  atlas.release();
  if (!writeFile(dir / (name + "_0.jpg"), jpg.data(), jpg.size(), diag)) return false;

  const std::string mtl = "# citylod synthetic city\nnewmtl " + name + "\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd " +
                          name + "_0.jpg\n";
  if (!writeFile(dir / (name + ".mtl"), mtl.data(), mtl.size(), diag)) return false;

  std::string s;
  s.reserve(g.positions.size() * 40 + g.faces.size() * 40);
  s += "# citylod synthetic city, seed " + std::to_string(o.seed) + ", " + name + "\nmtllib " + name + ".mtl\n";
  for (const auto& p : g.positions) {
    s += "v ";
    appendNumber(s, p[0]);
    s += ' ';
    appendNumber(s, p[1]);
    s += ' ';
    appendNumber(s, p[2]);
    s += '\n';
  }
  auto vt = [&](const std::array<float, 2>& uv) {
    s += "vt ";
    appendNumber(s, uv[0]);
    s += ' ';
    appendNumber(s, uv[1]);
    s += '\n';
  };
  // Ground vt: per chart, the chart's grid vertices row by row (as buildTile indexed them).
  const int n = o.groundCells;
  const int cs = n >= 2 ? 2 : 1;
  for (int cb = 0; cb < cs; ++cb)
    for (int ca = 0; ca < cs; ++ca) {
      const Chart& c = g.charts[std::size_t(cb * cs + ca)];
      const int a0 = n * ca / cs, a1 = n * (ca + 1) / cs, b0 = n * cb / cs, b1 = n * (cb + 1) / cs;
      for (int b = b0; b <= b1; ++b)
        for (int a = a0; a <= a1; ++a) vt(chartUv(c, double(a - a0) / (a1 - a0), double(b - b0) / (b1 - b0), T));
    }
  for (const auto& cr : g.corners) vt(chartUv(g.charts[std::size_t(cr.chart)], cr.s, cr.t, T));
  s += "usemtl " + name + "\n";
  for (const auto& f : g.faces) {
    s += 'f';
    for (int k = 0; k < 3; ++k) {
      s += ' ';
      appendNumber(s, f[std::size_t(2 * k)] + 1);
      s += '/';
      appendNumber(s, f[std::size_t(2 * k + 1)] + 1);
    }
    s += '\n';
  }
  if (!writeFile(dir / (name + ".obj"), s.data(), s.size(), diag)) return false;
  info.groundTriangles = 2ull * std::uint64_t(n) * std::uint64_t(n);
  info.buildingTriangles = g.faces.size() - info.groundTriangles;
  info.buildings = int(g.buildings.size());
  return true;
}

}  // namespace

std::string synthTileName(int ix, int iy) { return tileName(ix, iy); }

double synthGroundHeight(double x, double y, std::uint32_t seed) {
  const std::uint64_t s = std::uint64_t(seed) * 0x100000001B3ull;
  return 5.0 * (valueNoise(x / 70.0, y / 70.0, s + 11) - 0.5) + 1.2 * (valueNoise(x / 17.0, y / 17.0, s + 13) - 0.5);
}

Diagnostics synthesizeCity(const std::string& outDir, const SynthOptions& o, SynthStats* stats) {
  Diagnostics diag;
  auto bad = [&](const std::string& what) { diag.error(outDir, "synth option " + what); };
  if (o.tilesX < 1 || o.tilesX > 999 || o.tilesY < 1 || o.tilesY > 999) bad("tilesX/tilesY must be 1..999");
  if (!(o.tileSize > 0) || !std::isfinite(o.tileSize)) bad("tileSize must be > 0 metres");
  if (o.groundCells < 1 || o.groundCells > 2048) bad("groundCells must be 1..2048");
  if (o.textureSize < 64 || o.textureSize > 16384) bad("textureSize must be 64..16384 pixels");
  if (o.buildingsPerTile < 0 || o.buildingsPerTile > 256) bad("buildingsPerTile must be 0..256");
  if (!(o.colourDrift >= 0 && o.colourDrift <= 1)) bad("colourDrift must be 0..1");
  if (o.jpegQuality < 1 || o.jpegQuality > 100) bad("jpegQuality must be 1..100");
  if (o.srs.empty()) bad("srs must not be empty");
  if (o.threads < 0 || o.threads > 256) bad("threads must be 0..256");
  if (diag.hasErrors()) return diag;
  if (stats) *stats = SynthStats{};

  std::error_code ec;
  const fs::path root(outDir);
  fs::create_directories(root / "Data", ec);
  if (ec) {
    diag.error((root / "Data").string(), "cannot create folder: " + ec.message());
    return diag;
  }
  const std::string meta = "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<ModelMetadata version=\"1\">\n"
                           "\t<!--Spatial Reference System-->\n\t<SRS>" + xmlEscape(o.srs) + "</SRS>\n"
                           "\t<!--Origin in Spatial Reference System-->\n\t<SRSOrigin>0,0,0</SRSOrigin>\n"
                           "\t<Texture>\n\t\t<ColorSource>Visible</ColorSource>\n\t</Texture>\n</ModelMetadata>\n";
  if (!writeFile(root / "metadata.xml", meta.data(), meta.size(), diag)) return diag;

  const int lotsPerSide = std::max(1, int(std::ceil(std::sqrt(double(o.buildingsPerTile)) - 1e-9)));
  const double lot = o.tileSize / lotsPerSide;
  // One tile per task: each tile's content depends only on the options and its index, so
  // the files are the same whatever the thread count; memory is `threads` tiles at a time.
  // Tiles are claimed in row-major order; on the first error no new tile starts.
  const std::size_t count = std::size_t(o.tilesX) * std::size_t(o.tilesY);
  std::vector<SynthTileInfo> infos(count);
  std::vector<Diagnostics> diags(count);
  std::atomic<std::size_t> nextTile{0};
  std::atomic<bool> failed{false};
  auto worker = [&] {
    for (std::size_t t = nextTile++; t < count && !failed; t = nextTile++) {
      const int ix = int(t % std::size_t(o.tilesX)), iy = int(t / std::size_t(o.tilesX));
      const std::string name = tileName(ix, iy);
      const fs::path dir = root / "Data" / name;
      std::error_code dec;
      fs::create_directories(dir, dec);
      Diagnostics& d = diags[t];
      if (dec) {
        d.error(dir.string(), "cannot create folder: " + dec.message());
        failed = true;
        return;
      }
      TileGen tg{o, ix, iy, lotsPerSide, lot, std::min(4.0, 0.1 * lot), std::min(1.5, 0.05 * lot), {}, 0};
      SynthTileInfo& info = infos[t];
      info.name = name;
      info.ix = ix;
      info.iy = iy;
      try {
        if (!buildTile(tg, d, dir.string()) || !writeTile(dir, tg, info, d)) failed = true;
      } catch (const std::exception& e) {  // cv::Exception, std::bad_alloc
        d.error(dir.string(), std::string("tile generation failed: ") + e.what());
        failed = true;
      }
    }
  };
  unsigned threads = o.threads > 0 ? unsigned(o.threads) : std::max(1u, std::thread::hardware_concurrency());
  threads = unsigned(std::min<std::size_t>(threads, count));
  if (threads <= 1) {
    worker();
  } else {
    std::vector<std::thread> pool;
    for (unsigned i = 0; i < threads; ++i) pool.emplace_back(worker);
    for (auto& th : pool) th.join();
  }
  for (std::size_t t = 0; t < count; ++t) {
    if (diags[t].hasErrors()) {
      diag.merge(diags[t]);
      return diag;
    }
  }
  if (stats)
    for (auto& info : infos) {
      stats->triangles += info.groundTriangles + info.buildingTriangles;
      stats->tiles.push_back(std::move(info));
    }
  return diag;
}

}  // namespace citylod
