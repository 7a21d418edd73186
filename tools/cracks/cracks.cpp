// `citylod cracks TILESET`: see cracks.h.
#include "tools/cracks/cracks.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <memory>
#include <random>
#include <sstream>
#include <unordered_map>

#include "engine/core/mesh.h"
#include "tools/check/check.h"

namespace citylod::cracks {
namespace {

using Vec3 = std::array<double, 3>;
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr std::size_t kNoFace = ~std::size_t(0);

Vec3 sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
double dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
/// The (area-weighted) normal of triangle f of a soup.
Vec3 triangleNormal(const std::vector<Vec3>& tri, std::size_t f) {
  return cross(sub(tri[3 * f + 1], tri[3 * f]), sub(tri[3 * f + 2], tri[3 * f]));
}
Vec3 lerp3(const Vec3& a, const Vec3& b, const Vec3& c, double u, double v) {
  const double w = 1 - u - v;
  return {w * a[0] + u * b[0] + v * c[0], w * a[1] + u * b[1] + v * c[1], w * a[2] + u * b[2] + v * c[2]};
}
double dist(const Vec3& a, const Vec3& b) { const Vec3 d = sub(a, b); return std::sqrt(dot(d, d)); }

// Closest point on triangle abc to p (Ericson, Real-Time Collision Detection 5.1.5).
Vec3 closestOnTriangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c) {
  const Vec3 ab = sub(b, a), ac = sub(c, a), ap = sub(p, a);
  const double d1 = dot(ab, ap), d2 = dot(ac, ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Vec3 bp = sub(p, b);
  const double d3 = dot(ab, bp), d4 = dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double v = d1 / (d1 - d3);
    return {a[0] + v * ab[0], a[1] + v * ab[1], a[2] + v * ab[2]};
  }
  const Vec3 cp = sub(p, c);
  const double d5 = dot(ab, cp), d6 = dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double w = d2 / (d2 - d6);
    return {a[0] + w * ac[0], a[1] + w * ac[1], a[2] + w * ac[2]};
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return {b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2])};
  }
  const double denom = 1 / (va + vb + vc);
  const double v = vb * denom, w = vc * denom;
  return {a[0] + ab[0] * v + ac[0] * w, a[1] + ab[1] * v + ac[1] * w, a[2] + ab[2] * v + ac[2] * w};
}

struct Aabb {
  Vec3 lo{kInf, kInf, kInf}, hi{-kInf, -kInf, -kInf};
  bool empty() const { return lo[0] > hi[0]; }
  void extend(const Vec3& p) {
    for (std::size_t i = 0; i < 3; ++i) lo[i] = std::min(lo[i], p[i]), hi[i] = std::max(hi[i], p[i]);
  }
  bool overlaps(const Aabb& o, double tol) const {
    for (std::size_t i = 0; i < 3; ++i)
      if (lo[i] > o.hi[i] + tol || o.lo[i] > hi[i] + tol) return false;
    return true;
  }
  bool contains(const Vec3& p, double tol) const {
    for (std::size_t i = 0; i < 3; ++i)
      if (p[i] < lo[i] - tol || p[i] > hi[i] + tol) return false;
    return true;
  }
};

/// Triangle soup with a dense uniform grid: closest surface point and nearest vertex queries.
class Grid {
 public:
  std::vector<Vec3> tri;  ///< 3 per triangle

  void build() {
    const std::size_t n = tri.size() / 3;
    box = Aabb{};
    for (const auto& p : tri) box.extend(p);
    if (n == 0) return;
    double area = 0;
    for (std::size_t t = 0; t < n; ++t) {
      const Vec3 c = cross(sub(tri[3 * t + 1], tri[3 * t]), sub(tri[3 * t + 2], tri[3 * t]));
      area += 0.5 * std::sqrt(dot(c, c));
    }
    // Cell side about twice a typical triangle's, but at most 256 cells a side.
    double maxExt = 0;
    for (std::size_t i = 0; i < 3; ++i) maxExt = std::max(maxExt, box.hi[i] - box.lo[i]);
    h = std::max({2 * std::sqrt(area / double(n)), maxExt / 256, 1e-4});
    for (std::size_t i = 0; i < 3; ++i) dims[i] = std::max<long>(1, long(std::ceil((box.hi[i] - box.lo[i]) / h)) + 0);
    start.assign(std::size_t(dims[0] * dims[1] * dims[2]) + 1, 0);
    // Two passes: count, then fill (CSR).
    for (int pass = 0; pass < 2; ++pass) {
      std::vector<std::uint32_t> fill;
      if (pass == 1) {
        for (std::size_t i = 1; i < start.size(); ++i) start[i] += start[i - 1];
        items.assign(start.back(), 0);
        fill.assign(start.begin(), start.end() - 1);
      }
      for (std::size_t t = 0; t < n; ++t) {
        Aabb tb;
        for (int k = 0; k < 3; ++k) tb.extend(tri[3 * t + std::size_t(k)]);
        const auto lo = cell(tb.lo), hi = cell(tb.hi);
        for (long z = lo[2]; z <= hi[2]; ++z)
          for (long y = lo[1]; y <= hi[1]; ++y)
            for (long x = lo[0]; x <= hi[0]; ++x) {
              const std::size_t c = index(x, y, z);
              if (pass == 0)
                ++start[c + 1];
              else
                items[fill[c]++] = std::uint32_t(t);
            }
      }
    }
  }

  bool empty() const { return tri.empty(); }

  /// Distance from p to the surface (kInf when empty), and the closest point.
  double closest(const Vec3& p, Vec3* where = nullptr, std::size_t* face = nullptr) const {
    return search(p, false, where, face);
  }
  /// Distance from p to the nearest triangle corner.
  double nearestVertex(const Vec3& p) const { return search(p, true, nullptr); }

 private:
  Aabb box;
  double h = 1;
  std::array<long, 3> dims{1, 1, 1};
  std::vector<std::uint32_t> start, items;

  std::array<long, 3> cell(const Vec3& p) const {
    std::array<long, 3> c{};
    for (std::size_t i = 0; i < 3; ++i) c[i] = std::clamp(long(std::floor((p[i] - box.lo[i]) / h)), 0L, dims[i] - 1);
    return c;
  }
  std::size_t index(long x, long y, long z) const { return std::size_t((z * dims[1] + y) * dims[0] + x); }

  double search(const Vec3& p, bool vertices, Vec3* where, std::size_t* face = nullptr) const {
    if (face) *face = kNoFace;
    if (tri.empty()) return kInf;
    const auto c = cell(p);
    // Cells of shell r (Chebyshev distance r from p's clamped cell) lie at least (r - 1) * h away.
    const long maxR = std::max({dims[0], dims[1], dims[2]});
    double best = kInf;
    Vec3 bestPt{};
    std::size_t bestFace = kNoFace;
    for (long r = 0; r <= maxR; ++r) {
      if (r > 0 && best <= double(r - 1) * h) break;
      for (long z = c[2] - r; z <= c[2] + r; ++z) {
        if (z < 0 || z >= dims[2]) continue;
        for (long y = c[1] - r; y <= c[1] + r; ++y) {
          if (y < 0 || y >= dims[1]) continue;
          const bool edge = std::abs(z - c[2]) == r || std::abs(y - c[1]) == r;
          for (long x = c[0] - r; x <= c[0] + r; x += (edge ? 1 : std::max(1L, 2 * r))) {
            if (x < 0 || x >= dims[0]) continue;
            const std::size_t ci = index(x, y, z);
            for (std::uint32_t k = start[ci]; k < start[ci + 1]; ++k) {
              const std::size_t t = items[k];
              if (vertices) {
                for (std::size_t j = 0; j < 3; ++j) {
                  const double d = dist(p, tri[3 * t + j]);
                  if (d < best) best = d;
                }
              } else {
                const Vec3 q = closestOnTriangle(p, tri[3 * t], tri[3 * t + 1], tri[3 * t + 2]);
                const double d = dist(p, q);
                if (d < best) best = d, bestPt = q, bestFace = t;
              }
            }
          }
        }
      }
    }
    if (where) *where = bestPt;
    if (face) *face = bestFace;
    return best;
  }
};

struct Tile {
  TileVisit visit;
  Mesh mesh;
  double step = 0;
  bool hasContent = false;
  bool leaf = true;
  Aabb box;
  std::vector<Vec3> border;  ///< open-border vertices (welded)
  std::unique_ptr<Grid> grid;
};

Vec3 vtx(const Mesh& m, std::uint32_t i) {
  return {m.positions[3 * std::size_t(i)], m.positions[3 * std::size_t(i) + 1], m.positions[3 * std::size_t(i) + 2]};
}

struct KeyHash {
  std::size_t operator()(const std::array<long long, 3>& k) const {
    std::uint64_t h = 1469598103934665603ull;
    for (auto v : k) h = (h ^ std::uint64_t(v)) * 1099511628211ull;
    return std::size_t(h);
  }
};

/// Vertices on edges used by exactly one triangle, positions welded (to 1 micrometre).
std::vector<Vec3> borderVertices(const Mesh& m) {
  std::unordered_map<std::array<long long, 3>, std::uint32_t, KeyHash> weld;
  std::vector<Vec3> pos;
  std::vector<std::uint32_t> id(m.vertexCount());
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    const Vec3 p = vtx(m, std::uint32_t(v));
    const std::array<long long, 3> k{std::llround(p[0] * 1e6), std::llround(p[1] * 1e6), std::llround(p[2] * 1e6)};
    auto [it, fresh] = weld.emplace(k, std::uint32_t(pos.size()));
    if (fresh) pos.push_back(p);
    id[v] = it->second;
  }
  std::unordered_map<std::uint64_t, std::uint32_t> edges;
  for (std::size_t t = 0; t < m.triangleCount(); ++t)
    for (std::size_t k = 0; k < 3; ++k) {
      const std::uint32_t a = id[m.indices[3 * t + k]], b = id[m.indices[3 * t + (k + 1) % 3]];
      if (a == b) continue;
      ++edges[(std::uint64_t(std::min(a, b)) << 32) | std::max(a, b)];
    }
  std::vector<char> on(pos.size(), 0);
  for (const auto& [e, n] : edges)
    if (n == 1) on[e >> 32] = on[e & 0xFFFFFFFFu] = 1;
  std::vector<Vec3> out;
  for (std::size_t i = 0; i < pos.size(); ++i)
    if (on[i]) out.push_back(pos[i]);
  return out;
}

std::unique_ptr<Grid> gridOf(const Mesh& m) {
  auto g = std::make_unique<Grid>();
  g->tri.reserve(m.indices.size());
  for (auto i : m.indices) g->tri.push_back(vtx(m, i));
  g->build();
  return g;
}

/// Area-weighted random points on a triangle soup (`keep` filters them).
template <class Keep>
std::vector<Vec3> samplePoints(const std::vector<Vec3>& tri, std::size_t count, std::mt19937_64& rng, Keep keep,
                               std::vector<std::size_t>* faces = nullptr) {
  std::vector<double> cum;
  double total = 0;
  for (std::size_t t = 0; t + 2 < tri.size(); t += 3) {
    const Vec3 c = cross(sub(tri[t + 1], tri[t]), sub(tri[t + 2], tri[t]));
    total += 0.5 * std::sqrt(dot(c, c));
    cum.push_back(total);
  }
  std::vector<Vec3> out;
  if (total <= 0) return out;
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  for (std::size_t i = 0; i < count; ++i) {
    const double r = uni(rng) * total;
    const std::size_t t = std::size_t(std::lower_bound(cum.begin(), cum.end(), r) - cum.begin());
    const std::size_t b = std::min(t, cum.size() - 1) * 3;
    double u = uni(rng), v = uni(rng);
    if (u + v > 1) u = 1 - u, v = 1 - v;
    const Vec3 p = lerp3(tri[b], tri[b + 1], tri[b + 2], u, v);
    if (!keep(p)) continue;
    out.push_back(p);
    if (faces) faces->push_back(b / 3);
  }
  return out;
}

void addPair(CrackTotals& t, const PairStat& p) {
  ++t.pairs;
  t.checked += p.checked;
  t.withoutTwin += p.withoutTwin;
  t.facingHole += p.facingHole;
  t.maxHoleGap = std::max(t.maxHoleGap, p.maxHoleGap);
  t.beyondMatchTolerance += p.beyondMatchTolerance;
  t.maxTwinDistance = std::max(t.maxTwinDistance, p.maxTwinDistance);
  t.maxGap = std::max(t.maxGap, p.maxGap);
}

nlohmann::json totalsJson(const CrackTotals& t) {
  return {{"pairs", t.pairs}, {"borderVerticesChecked", t.checked}, {"withoutTwin", t.withoutTwin},
          {"beyondMatchTolerance", t.beyondMatchTolerance}, {"maxTwinDistance", t.maxTwinDistance}, {"maxGap", t.maxGap},
          {"facingHole", t.facingHole}, {"maxHoleGap", t.maxHoleGap}};
}

std::string fmt(double v) {
  char b[64];
  std::snprintf(b, sizeof b, "%.4g", v);
  return b;
}

/// Loads the tileset's tiles and their decoded contents (one mesh per tile, contents appended);
/// sets report.diagnostics, report.tiles and report.contents.
std::vector<Tile> loadTiles(const std::string& tilesetPath, CracksReport& report) {
  std::vector<Tile> tiles;
  const auto check = loadTileMeshes(
      tilesetPath,
      [&](const TileVisit& v) {
        if (tiles.size() <= v.id) tiles.resize(v.id + 1);
        tiles[v.id].visit = v;
        if (v.parent >= 0) tiles[std::size_t(v.parent)].leaf = false;
      },
      [&](TileContentMesh&& c) {
        Tile& t = tiles[c.tile];
        t.hasContent = true;
        t.step = std::max(t.step, c.positionStep);
        t.mesh.positions.insert(t.mesh.positions.end(), c.mesh.positions.begin(), c.mesh.positions.end());
        const auto base = std::uint32_t(t.mesh.vertexCount() - c.mesh.vertexCount());
        for (auto i : c.mesh.indices) t.mesh.indices.push_back(base + i);
        ++report.contents;
      });
  report.diagnostics = check.diagnostics;
  report.tiles = tiles.size();
  return tiles;
}

/// Each tile's box (axis-aligned hull of the tile box; mesh bounds where the tile has no box) and,
/// for tiles with content, its border vertices and search grid.
void prepareTiles(std::vector<Tile>& tiles) {
  for (auto& t : tiles) {
    if (t.visit.hasBox) {
      for (std::size_t i = 0; i < 3; ++i) {
        double e = 0;
        for (std::size_t a = 0; a < 3; ++a) e += std::abs(t.visit.halfAxes[a][i]);
        t.box.lo[i] = t.visit.center[i] - e;
        t.box.hi[i] = t.visit.center[i] + e;
      }
    } else {
      for (std::size_t v = 0; v < t.mesh.vertexCount(); ++v) t.box.extend(vtx(t.mesh, std::uint32_t(v)));
    }
    if (!t.hasContent) continue;
    t.border = borderVertices(t.mesh);
    t.grid = gridOf(t.mesh);
  }
}

/// The border vertices of `a` inside `b`'s box and those of `b` inside `a`'s, each tested for a
/// twin in the other tile.
PairStat measurePair(const Tile& a, const Tile& b, const CracksOptions& options) {
  const double tol = options.boxTolerance;
  PairStat p;
  p.a = a.visit.where;
  p.b = b.visit.where;
  p.leafPair = a.leaf || b.leaf;
  const double quant = options.quantizationAllowance ? std::sqrt(3.0) / 2 * (a.step + b.step) : 0.0;
  const double allowed = options.matchTolerance + quant;
  auto test = [&](const Tile& from, const Tile& to) {
    for (const auto& v : from.border) {
      if (!to.box.contains(v, tol)) continue;
      ++p.checked;
      const double d = to.grid->nearestVertex(v);
      p.maxTwinDistance = std::max(p.maxTwinDistance, d);
      if (d > options.matchTolerance) ++p.beyondMatchTolerance;
      if (d > allowed) {
        const double gap = to.grid->closest(v);
        if (options.holeDistance > 0 && gap > options.holeDistance) {
          ++p.facingHole;
          p.maxHoleGap = std::max(p.maxHoleGap, gap);
        } else {
          ++p.withoutTwin;
          p.maxGap = std::max(p.maxGap, gap);
          if (p.withoutTwinAt.size() < kWhereWithoutTwin) p.withoutTwinAt.push_back({v[0], v[1], v[2]});
        }
      }
    }
  };
  test(a, b);
  test(b, a);
  return p;
}

/// The cracks of one depth: every pair of its tiles (`ids`) whose boxes touch, totals by kind
/// and the worst pairs.
DepthStat measureDepth(const std::vector<Tile>& tiles, int depth, const std::vector<std::size_t>& ids,
                       const CracksOptions& options) {
  DepthStat ds;
  ds.depth = depth;
  ds.tiles = ids.size();
  std::vector<PairStat> pairs;
  for (auto i : ids) {
    ds.leaves += tiles[i].leaf ? 1 : 0;
    ds.positionStep = std::max(ds.positionStep, tiles[i].step);
  }
  for (std::size_t x = 0; x < ids.size(); ++x)
    for (std::size_t y = x + 1; y < ids.size(); ++y) {
      const Tile& a = tiles[ids[x]];
      const Tile& b = tiles[ids[y]];
      if (!a.box.overlaps(b.box, options.boxTolerance)) continue;
      PairStat p = measurePair(a, b, options);
      if (!p.checked) continue;
      addPair(p.leafPair ? ds.leaf : ds.rebuilt, p);
      pairs.push_back(std::move(p));
    }
  std::sort(pairs.begin(), pairs.end(), [](const PairStat& l, const PairStat& r) {
    return l.withoutTwin != r.withoutTwin ? l.withoutTwin > r.withoutTwin : l.maxGap > r.maxGap;
  });
  if (pairs.size() > options.worstPairs) pairs.resize(options.worstPairs);
  ds.worst = std::move(pairs);
  return ds;
}

/// The crack check, depth by depth, into report.depths and report.cracksOk.
void measureCracks(const std::vector<Tile>& tiles, const CracksOptions& options, CracksReport& report) {
  std::map<int, std::vector<std::size_t>> byDepth;
  for (std::size_t i = 0; i < tiles.size(); ++i)
    if (tiles[i].hasContent && tiles[i].mesh.triangleCount()) byDepth[tiles[i].visit.depth].push_back(i);
  for (const auto& [depth, ids] : byDepth) {
    if (!options.checkCracks) break;
    DepthStat ds = measureDepth(tiles, depth, ids, options);
    if (ds.rebuilt.withoutTwin) report.cracksOk = false;
    report.depths.push_back(std::move(ds));
  }
}

/// Parent -> child geometricError increases, into report.errorIncreases and report.increases.
void findErrorIncreases(const std::vector<Tile>& tiles, const CracksOptions& options, CracksReport& report) {
  for (const auto& t : tiles) {
    if (t.visit.parent < 0) continue;
    const Tile& parent = tiles[std::size_t(t.visit.parent)];
    if (t.visit.geometricError > parent.visit.geometricError * (1 + 1e-12) + 1e-12) {
      ++report.errorIncreases;
      if (report.increases.size() < options.worstPairs)
        report.increases.push_back({parent.visit.where, t.visit.where, parent.visit.geometricError, t.visit.geometricError});
    }
  }
}

/// The geometric-error honesty check: for each non-leaf tile with content, the sampled Hausdorff
/// distances to the finest input over its footprint (the leaves below it, their overlaps and
/// skirts included, the neighbours' not), into report.errors, errorFlagged and worstErrorRatio.
void measureErrors(const std::vector<Tile>& tiles, const CracksOptions& options, CracksReport& report) {
  std::vector<std::vector<std::size_t>> below(tiles.size());
  for (std::size_t i = 0; i < tiles.size(); ++i) {
    if (!tiles[i].leaf || !tiles[i].hasContent || !tiles[i].mesh.triangleCount()) continue;
    for (std::ptrdiff_t a = tiles[i].visit.parent; a >= 0; a = tiles[std::size_t(a)].visit.parent) below[std::size_t(a)].push_back(i);
  }
  std::mt19937_64 rng(options.seed);
  std::mt19937_64 foldRng(options.seed ^ 0x9e3779b97f4a7c15ull);
  // A mesh's vertices (at most 2 x errorSamples, strided) and errorSamples area samples.
  auto pointsOf = [&](const std::vector<Vec3>& tri) {
    std::vector<Vec3> pts;
    const std::size_t cap = std::max<std::size_t>(1, 2 * options.errorSamples);
    const std::size_t stride = std::max<std::size_t>(1, (tri.size() + cap - 1) / cap);
    for (std::size_t v = 0; v < tri.size(); v += stride) pts.push_back(tri[v]);
    const auto more = samplePoints(tri, options.errorSamples, rng, [](const Vec3&) { return true; });
    pts.insert(pts.end(), more.begin(), more.end());
    return pts;
  };
  for (std::size_t i = 0; i < tiles.size(); ++i) {
    const Tile& t = tiles[i];
    if (t.leaf || !t.hasContent || !t.mesh.triangleCount()) continue;
    Grid fine;
    for (auto li : below[i]) {
      const Tile& l = tiles[li];
      for (auto vi : l.mesh.indices) fine.tri.push_back(vtx(l.mesh, vi));
    }
    fine.build();
    ErrorStat e;
    e.tile = t.visit.where;
    e.depth = t.visit.depth;
    e.declared = t.visit.geometricError;
    e.leaves = below[i].size();
    // Tile -> leaves.
    const auto pts = pointsOf(t.grid->tri);
    for (const auto& p : pts) e.tileToLeaves = std::max(e.tileToLeaves, fine.empty() ? 0.0 : fine.closest(p));
    e.samples = pts.size();
    // Leaves -> tile.
    const auto back = pointsOf(fine.tri);
    for (const auto& p : back) e.leavesToTile = std::max(e.leavesToTile, t.grid->closest(p));
    e.backSamples = back.size();
    // Folds: area samples of the tile whose triangle faces against the leaves' triangle closest to
    // it (own generator: the samples above stay as they were).
    std::vector<std::size_t> faces;
    const auto fold = samplePoints(t.grid->tri, options.errorSamples, foldRng, [](const Vec3&) { return true; }, &faces);
    for (std::size_t k = 0; k < fold.size() && !fine.empty(); ++k) {
      std::size_t lf = kNoFace;
      fine.closest(fold[k], nullptr, &lf);
      if (lf == kNoFace) continue;
      const Vec3 nt = triangleNormal(t.grid->tri, faces[k]), nl = triangleNormal(fine.tri, lf);
      if (dot(nt, nt) == 0 || dot(nl, nl) == 0) continue;
      ++e.foldSamples;
      if (dot(nt, nl) < 0) ++e.folded;
    }
    const double measured = e.measured();
    e.flagged = e.declared < measured;
    if (e.flagged) ++report.errorFlagged;
    if (e.declared > 0)
      report.worstErrorRatio = std::max(report.worstErrorRatio, measured / e.declared);
    else if (measured > 0)
      report.worstErrorRatio = kInf;
    report.errors.push_back(std::move(e));
  }
}

/// A position to the millimetre (fmt's four significant digits do not find a vertex in a dump).
std::string fmtPosition(const std::array<double, 3>& p) {
  char b[96];
  std::snprintf(b, sizeof b, "%.3f, %.3f, %.3f", p[0], p[1], p[2]);
  return b;
}

/// The crack part of the report: j["depths"] and its text lines.
void reportCracks(const CracksReport& report, const CracksOptions& options, nlohmann::json& j, std::ostringstream& text) {
  j["depths"] = nlohmann::json::array();
  if (options.checkCracks)
    text << "cracks (twin within " << fmt(options.matchTolerance) << " m"
         << (options.quantizationAllowance ? " + Draco quantization" : "") << "; boundary = neighbour box + "
         << fmt(options.boxTolerance) << " m):\n";
  for (const auto& d : report.depths) {
    nlohmann::json dj{{"depth", d.depth}, {"tiles", d.tiles}, {"leaves", d.leaves}, {"positionStep", d.positionStep},
                      {"rebuilt", totalsJson(d.rebuilt)}, {"leaf", totalsJson(d.leaf)}};
    dj["worstPairs"] = nlohmann::json::array();
    for (const auto& p : d.worst)
      dj["worstPairs"].push_back({{"a", p.a}, {"b", p.b}, {"leafPair", p.leafPair}, {"checked", p.checked},
                                  {"withoutTwin", p.withoutTwin}, {"beyondMatchTolerance", p.beyondMatchTolerance},
                                  {"maxTwinDistance", p.maxTwinDistance}, {"maxGap", p.maxGap},
                                  {"facingHole", p.facingHole}, {"maxHoleGap", p.maxHoleGap},
                                  {"withoutTwinAt", p.withoutTwinAt}});
    j["depths"].push_back(dj);
    auto line = [&](const char* what, const CrackTotals& t) {
      text << "    " << what << ": " << t.pairs << " pairs, " << t.checked << " border vertices checked, "
           << t.withoutTwin << " without twin (" << t.beyondMatchTolerance << " beyond " << fmt(options.matchTolerance)
           << " m), twin distance max " << fmt(t.maxTwinDistance) << " m, largest gap " << fmt(t.maxGap) << " m";
      if (t.facingHole) text << "; " << t.facingHole << " facing a hole of the neighbour (gap up to " << fmt(t.maxHoleGap) << " m)";
      text << "\n";
    };
    text << "  depth " << d.depth << ": " << d.tiles << " tiles (" << d.leaves << " leaves), Draco position step "
         << fmt(d.positionStep) << " m\n";
    if (d.rebuilt.pairs) line("rebuilt pairs", d.rebuilt);
    if (d.leaf.pairs) line("pairs with a leaf (input property, not failed)", d.leaf);
    for (const auto& p : d.worst)
      if (p.withoutTwin)
        text << "      " << p.withoutTwin << "/" << p.checked << " gap " << fmt(p.maxGap) << " m: " << p.a << " | " << p.b
             << " (first at " << fmtPosition(p.withoutTwinAt[0]) << ")\n";
  }
}

/// The geometric-error part of the report (with options.checkError): j["geometricError"],
/// j["perDepth"], the flagged tiles, per-depth summaries and increases as text.
void reportErrors(const CracksReport& report, nlohmann::json& j, std::ostringstream& text) {
  j["geometricError"] = nlohmann::json::array();
  text << "geometric error (declared vs sampled Hausdorff to the leaves below):\n";
  double worstAbove = 0;
  for (const auto& e : report.errors) {
    j["geometricError"].push_back({{"tile", e.tile}, {"depth", e.depth}, {"declared", e.declared},
                                   {"tileToLeaves", e.tileToLeaves}, {"leavesToTile", e.leavesToTile},
                                   {"measured", e.measured()}, {"samples", e.samples}, {"backSamples", e.backSamples},
                                   {"leaves", e.leaves}, {"flagged", e.flagged}, {"foldSamples", e.foldSamples},
                                   {"folded", e.folded}});
    if (e.flagged) {
      worstAbove = std::max(worstAbove, e.measured() - e.declared);
      text << "  FLAGGED depth " << e.depth << " declared " << fmt(e.declared) << " m < measured " << fmt(e.measured())
           << " m (tile->leaves " << fmt(e.tileToLeaves) << " m, leaves->tile " << fmt(e.leavesToTile) << " m): " << e.tile
           << "\n";
    }
  }
  // Per depth: min and max declared, max tile->leaves, max leaves->tile, count, flagged, min
  // declared/measured, folded samples, fold samples.
  std::map<int, std::array<double, 9>> perDepth;
  for (const auto& e : report.errors) {
    auto it = perDepth.find(e.depth);
    if (it == perDepth.end()) it = perDepth.emplace(e.depth, std::array<double, 9>{kInf, 0, 0, 0, 0, 0, kInf, 0, 0}).first;
    auto& a = it->second;
    a[0] = std::min(a[0], e.declared), a[1] = std::max(a[1], e.declared);
    a[2] = std::max(a[2], e.tileToLeaves), a[3] = std::max(a[3], e.leavesToTile);
    a[4] += 1, a[5] += e.flagged ? 1 : 0;
    if (e.measured() > 0) a[6] = std::min(a[6], e.declared / e.measured());
    a[7] += double(e.folded), a[8] += double(e.foldSamples);
  }
  j["perDepth"] = nlohmann::json::array();
  for (const auto& [d, a] : perDepth) {
    text << "  depth " << d << ": " << a[4] << " tiles, declared " << fmt(a[0]) << " .. " << fmt(a[1])
         << " m, tile->leaves max " << fmt(a[2]) << " m, leaves->tile max " << fmt(a[3]) << " m, " << a[5]
         << " flagged, smallest declared/measured " << (std::isfinite(a[6]) ? fmt(a[6]) : std::string("-"))
         << ", folded " << (a[8] > 0 ? fmt(100 * a[7] / a[8]) : std::string("-")) << "% of the area\n";
    j["perDepth"].push_back({{"depth", d}, {"tiles", a[4]}, {"declaredMin", a[0]}, {"declaredMax", a[1]},
                             {"tileToLeavesMax", a[2]}, {"leavesToTileMax", a[3]}, {"flagged", a[5]},
                             {"minDeclaredOverMeasured", std::isfinite(a[6]) ? nlohmann::json(a[6]) : nlohmann::json(nullptr)},
                             {"foldedFraction", a[8] > 0 ? nlohmann::json(a[7] / a[8]) : nlohmann::json(nullptr)}});
  }
  text << "  " << report.errors.size() << " tiles measured, " << report.errorFlagged
       << " flagged, worst measured/declared " << fmt(report.worstErrorRatio) << ", "
       << report.errorIncreases << " parent->child increases\n";
  for (const auto& inc : report.increases)
    text << "  INCREASE parent " << fmt(inc.parentError) << " m < child " << fmt(inc.childError) << " m: " << inc.child << "\n";
  j["errorFlagged"] = report.errorFlagged;
  j["worstErrorRatio"] = std::isfinite(report.worstErrorRatio) ? nlohmann::json(report.worstErrorRatio) : nlohmann::json(nullptr);
}

/// report.json, report.text and report.exitCode from the measurements.
void writeReport(const std::string& tilesetPath, const CracksOptions& options, CracksReport& report) {
  nlohmann::json j;
  j["tileset"] = tilesetPath;
  j["tiles"] = report.tiles;
  j["contents"] = report.contents;
  j["options"] = {{"matchTolerance", options.matchTolerance}, {"quantizationAllowance", options.quantizationAllowance},
                  {"boxTolerance", options.boxTolerance}, {"holeDistance", options.holeDistance}, {"errorSamples", options.errorSamples}};
  std::ostringstream text;
  text << tilesetPath << ": " << report.tiles << " tiles, " << report.contents << " contents\n";
  reportCracks(report, options, j, text);
  j["cracksOk"] = report.cracksOk;
  if (options.checkError) reportErrors(report, j, text);
  j["errorIncreases"] = report.errorIncreases;
  j["errorOk"] = report.errorOk;
  const bool ok = report.cracksOk && (report.errorOk || (!options.checkError && report.errorIncreases == 0));
  j["ok"] = ok;
  text << (!options.checkCracks ? "cracks: not measured" : report.cracksOk ? "cracks: ok" : "cracks: FAILED")
       << ", geometric error: "
       << (options.checkError ? (report.errorOk ? "ok" : "FAILED") : (report.errorIncreases ? "FAILED" : "not measured"))
       << "\n";
  report.json = std::move(j);
  report.text = report.diagnostics.summary() + text.str();
  report.exitCode = ok ? 0 : 1;
}

}  // namespace

CracksReport runCracks(const std::string& tilesetPath, const CracksOptions& options) {
  CracksReport report;
  std::vector<Tile> tiles = loadTiles(tilesetPath, report);
  if (report.diagnostics.hasErrors() && tiles.empty()) {
    report.exitCode = 2;
    report.text = report.diagnostics.summary() + tilesetPath + ": does not load\n";
    report.json = {{"tileset", tilesetPath}, {"ok", false}, {"error", "does not load"}};
    return report;
  }
  prepareTiles(tiles);
  measureCracks(tiles, options, report);
  findErrorIncreases(tiles, options, report);
  if (options.checkError) measureErrors(tiles, options, report);
  report.errorOk = report.errorFlagged == 0 && report.errorIncreases == 0;
  writeReport(tilesetPath, options, report);
  return report;
}

}  // namespace citylod::cracks
