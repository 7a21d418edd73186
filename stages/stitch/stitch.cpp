// Border stitching (see stitch.h and README.md).
#include "stages/stitch/stitch.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <map>
#include <unordered_map>

#include "engine/core/record_io.h"

namespace citylod::stitch {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
/// An inserted vertex stays at least this fraction of its edge away from the edge's ends.
constexpr double kMinSplitU = 1e-3;

struct PosKey {
  std::array<std::uint64_t, 3> bits{};
  bool operator==(const PosKey& o) const { return bits == o.bits; }
};
struct PosHash {
  std::size_t operator()(const PosKey& k) const {
    std::uint64_t h = 1469598103934665603ull;
    for (auto v : k.bits) h = (h ^ v) * 1099511628211ull;
    return std::size_t(h ^ (h >> 29));
  }
};
PosKey keyOf(const double* p) {
  PosKey k;
  for (std::size_t i = 0; i < 3; ++i) {
    const double v = p[i] + 0.0;  // -0 -> +0
    std::memcpy(&k.bits[i], &v, sizeof v);
  }
  return k;
}
PosKey keyOf(const Vec3& p) { return keyOf(p.data()); }

Vec3 posOf(const Mesh& m, std::size_t v) { return {m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]}; }

double dist3(const Vec3& a, const Vec3& b) {
  const double dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}
Vec3 midpoint(const Vec3& a, const Vec3& b) { return {0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), 0.5 * (a[2] + b[2])}; }

/// Welded (exact position) vertex ids and the border edges (used by one triangle).
struct Topology {
  std::vector<std::uint32_t> weld;                 ///< wedge -> welded id
  std::vector<std::uint32_t> first;                ///< welded id -> first wedge
  struct Edge {
    std::uint32_t count = 0, tri = 0, k = 0;
  };
  std::unordered_map<std::uint64_t, Edge> edges;   ///< (min, max) welded -> use
  std::unordered_map<PosKey, std::uint32_t, PosHash> byPos;

  static std::uint64_t edgeKey(std::uint32_t a, std::uint32_t b) {
    return (std::uint64_t(std::min(a, b)) << 32) | std::max(a, b);
  }
  explicit Topology(const Mesh& m) {
    weld.resize(m.vertexCount());
    for (std::size_t v = 0; v < m.vertexCount(); ++v) {
      auto [it, fresh] = byPos.emplace(keyOf(&m.positions[3 * v]), std::uint32_t(first.size()));
      if (fresh) first.push_back(std::uint32_t(v));
      weld[v] = it->second;
    }
    for (std::size_t t = 0; t < m.triangleCount(); ++t)
      for (std::uint32_t k = 0; k < 3; ++k) {
        const std::uint32_t a = weld[m.indices[3 * t + k]], b = weld[m.indices[3 * t + (k + 1) % 3]];
        if (a == b) continue;
        auto& e = edges[edgeKey(a, b)];
        if (e.count++ == 0) e.tri = std::uint32_t(t), e.k = k;
      }
  }
  bool isBorder(std::uint32_t a, std::uint32_t b) const {
    auto it = edges.find(edgeKey(a, b));
    return it != edges.end() && it->second.count == 1;
  }
  /// Welded ids on at least one border edge.
  std::vector<char> borderVertices() const {
    std::vector<char> on(first.size(), 0);
    for (const auto& [k, e] : edges)
      if (e.count == 1) on[k >> 32] = on[k & 0xFFFFFFFFu] = 1;
    return on;
  }
};

/// Plane p of a cell: axis, value, and whether the kept side is >= value (min planes).
struct Plane {
  std::size_t axis;
  double value;
  bool keepAbove;
};
Plane planeOf(const std::array<double, 4>& cell, int p) {
  switch (p) {
    case 0: return {0, cell[0], true};
    case 1: return {0, cell[2], false};
    case 2: return {1, cell[1], true};
    default: return {1, cell[3], false};
  }
}

/// -1 strictly inside, 0 on the plane, +1 strictly outside.
int stateOf(const Plane& pl, double c) {
  if (c == pl.value) return 0;
  return (pl.keepAbove ? c > pl.value : c < pl.value) ? -1 : 1;
}

void clipPlane(Mesh& m, const Plane& pl, std::size_t& clipped) {
  const std::size_t nv = m.vertexCount();
  std::vector<int> st(nv);
  for (std::size_t v = 0; v < nv; ++v) st[v] = stateOf(pl, m.positions[3 * v + pl.axis]);
  const bool uv = m.hasUvs(), chart = !m.faceChart.empty(), tex = !m.faceTexture.empty();
  std::vector<std::uint32_t> idx;
  std::vector<std::uint32_t> ft, fc;
  idx.reserve(m.indices.size());
  std::unordered_map<std::uint64_t, std::uint32_t> cut;  // (min, max) wedge -> new vertex
  auto intersect = [&](std::uint32_t i, std::uint32_t j) -> std::uint32_t {
    const std::uint64_t key = (std::uint64_t(std::min(i, j)) << 32) | std::max(i, j);
    auto it = cut.find(key);
    if (it != cut.end()) return it->second;
    // Lexicographically smaller position first, so that coincident edges of other wedges
    // (and of neighbouring triangles) give bit-identical points.
    std::uint32_t p = i, q = j;
    if (std::lexicographical_compare(&m.positions[3 * std::size_t(q)], &m.positions[3 * std::size_t(q)] + 3,
                                     &m.positions[3 * std::size_t(p)], &m.positions[3 * std::size_t(p)] + 3))
      std::swap(p, q);
    const double* P = &m.positions[3 * std::size_t(p)];
    const double* Q = &m.positions[3 * std::size_t(q)];
    const double t = (pl.value - P[pl.axis]) / (Q[pl.axis] - P[pl.axis]);
    double out[3];
    for (std::size_t c = 0; c < 3; ++c) out[c] = c == pl.axis ? pl.value : P[c] + t * (Q[c] - P[c]);
    const auto id = std::uint32_t(m.vertexCount());
    m.positions.insert(m.positions.end(), out, out + 3);
    if (uv) {
      const float u0 = m.uvs[2 * std::size_t(p)], v0 = m.uvs[2 * std::size_t(p) + 1];
      const float u1 = m.uvs[2 * std::size_t(q)], v1 = m.uvs[2 * std::size_t(q) + 1];
      m.uvs.push_back(float(double(u0) + t * (double(u1) - double(u0))));
      m.uvs.push_back(float(double(v0) + t * (double(v1) - double(v0))));
    }
    cut.emplace(key, id);
    return id;
  };
  const std::size_t nt = m.triangleCount();
  for (std::size_t t = 0; t < nt; ++t) {
    const std::uint32_t v[3] = {m.indices[3 * t], m.indices[3 * t + 1], m.indices[3 * t + 2]};
    const int s[3] = {st[v[0]], st[v[1]], st[v[2]]};
    auto keep = [&](std::uint32_t a, std::uint32_t b, std::uint32_t c) {
      idx.insert(idx.end(), {a, b, c});
      if (tex) ft.push_back(m.faceTexture[t]);
      if (chart) fc.push_back(m.faceChart[t]);
    };
    if (s[0] <= 0 && s[1] <= 0 && s[2] <= 0) {
      // Inside (or lying in the plane: kept by the min planes' cell only, so that two
      // neighbours never both keep it).
      if (s[0] == 0 && s[1] == 0 && s[2] == 0 && !pl.keepAbove) {
        ++clipped;
        continue;
      }
      keep(v[0], v[1], v[2]);
      continue;
    }
    ++clipped;
    if (s[0] >= 0 && s[1] >= 0 && s[2] >= 0) continue;  // nothing strictly inside
    std::uint32_t poly[6];
    int n = 0;
    for (int k = 0; k < 3; ++k) {
      const int c = k, d = (k + 1) % 3;
      if (s[c] <= 0) poly[n++] = v[c];
      if ((s[c] < 0 && s[d] > 0) || (s[c] > 0 && s[d] < 0)) poly[n++] = intersect(v[c], v[d]);
    }
    for (int k = 1; k + 1 < n; ++k) keep(poly[0], poly[k], poly[k + 1]);
  }
  m.indices = std::move(idx);
  if (tex) m.faceTexture = std::move(ft);
  if (chart) m.faceChart = std::move(fc);
}

/// Drops unused vertices, keeping the order of the others (a mesh that uses all is unchanged).
void compact(Mesh& m) {
  std::vector<char> used(m.vertexCount(), 0);
  for (auto i : m.indices) used[i] = 1;
  std::vector<std::uint32_t> remap(m.vertexCount(), 0);
  std::uint32_t n = 0;
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    if (!used[v]) continue;
    remap[v] = n;
    for (std::size_t c = 0; c < 3; ++c) m.positions[3 * std::size_t(n) + c] = m.positions[3 * v + c];
    if (m.hasUvs())
      for (std::size_t c = 0; c < 2; ++c) m.uvs[2 * std::size_t(n) + c] = m.uvs[2 * v + c];
    ++n;
  }
  m.positions.resize(3 * std::size_t(n));
  if (m.hasUvs()) m.uvs.resize(2 * std::size_t(n));
  for (auto& i : m.indices) i = remap[i];
}

int opposite(int side) { return side ^ 1; }

// ---- little-endian records (engine/core/record_io.h; layouts in README.md) ----
using Writer = record::Writer;
using Reader = record::Reader;
void putVec3(Writer& w, const Vec3& p) {
  for (double c : p) w.put(c);
}
Vec3 getVec3(Reader& r) { return {r.get<double>(), r.get<double>(), r.get<double>()}; }

}  // namespace

std::array<double, 4> cellOf(const TileKey& key, const QuadtreeFrame& frame) {
  const int L = std::max(frame.leafLevel, int(key.level));
  const double leaf = frame.nodeSize(L);
  const int shift = L - int(key.level);
  const auto lo = [&](std::uint32_t i) { return double(std::uint64_t(i) << shift) * leaf; };
  return {frame.originX + lo(key.x), frame.originY + lo(key.y), frame.originX + lo(key.x + 1),
          frame.originY + lo(key.y + 1)};
}

std::vector<std::uint8_t> neighbourSides(const std::vector<std::array<double, 4>>& cells) {
  std::vector<std::uint8_t> mask(cells.size(), 0);
  // axis 0: cells whose west side lies at x, keyed by x; axis 1: south sides by y.
  for (std::size_t axis = 0; axis < 2; ++axis) {
    const std::size_t other = 1 - axis;
    std::multimap<double, std::size_t> byMin;
    for (std::size_t i = 0; i < cells.size(); ++i) byMin.emplace(cells[i][axis], i);
    for (std::size_t a = 0; a < cells.size(); ++a) {
      const auto [first, last] = byMin.equal_range(cells[a][axis + 2]);
      for (auto it = first; it != last; ++it) {
        const std::size_t b = it->second;
        if (b == a || std::min(cells[a][other + 2], cells[b][other + 2]) <= std::max(cells[a][other], cells[b][other]))
          continue;
        mask[a] = std::uint8_t(mask[a] | (1u << (2 * axis + 1)));  // a's east / north side
        mask[b] = std::uint8_t(mask[b] | (1u << (2 * axis)));      // b's west / south side
      }
    }
  }
  return mask;
}

PrepareStats prepareTile(Mesh& mesh, const std::array<double, 4>& cell, const StitchOptions& options,
                         std::uint8_t sides) {
  PrepareStats st;
  for (int p = 0; p < 4; ++p)
    if ((sides >> p) & 1) clipPlane(mesh, planeOf(cell, p), st.clippedTriangles);
  compact(mesh);
  if (options.snap > 0 && mesh.triangleCount()) {
    const Topology topo(mesh);
    const auto border = topo.borderVertices();
    std::vector<char> snapped(topo.first.size(), 0);
    std::vector<std::array<double, 3>> target(topo.first.size());
    for (std::uint32_t w = 0; w < topo.first.size(); ++w) {
      if (!border[w]) continue;
      Vec3 p = posOf(mesh, topo.first[w]);
      for (int s = 0; s < 4; ++s) {
        if (!((sides >> s) & 1)) continue;
        const Plane pl = planeOf(cell, s);
        const double d = std::abs(p[pl.axis] - pl.value);
        if (d > 0 && d <= options.snap) p[pl.axis] = pl.value, snapped[w] = 1;
      }
      target[w] = p;
    }
    for (std::size_t v = 0; v < mesh.vertexCount(); ++v) {
      const std::uint32_t w = topo.weld[v];
      if (!snapped[w]) continue;
      for (std::size_t c = 0; c < 3; ++c) mesh.positions[3 * v + c] = target[w][c];
    }
    for (auto s : snapped) st.snappedVertices += std::size_t(s);
  }
  return st;
}

TileSides extractSides(const Mesh& m, const TileKey& key, const std::array<double, 4>& cell, std::uint8_t clipped) {
  TileSides out;
  out.key = key;
  out.cell = cell;
  out.clipped = clipped;
  if (!m.triangleCount()) return out;
  const Topology topo(m);
  std::vector<std::pair<std::uint32_t, std::uint32_t>> borderEdges;
  for (const auto& [k, e] : topo.edges)
    if (e.count == 1) borderEdges.emplace_back(std::uint32_t(k >> 32), std::uint32_t(k & 0xFFFFFFFFu));
  std::sort(borderEdges.begin(), borderEdges.end());
  const auto border = topo.borderVertices();
  for (int s = 0; s < 4; ++s) {
    if (!((clipped >> s) & 1)) continue;
    const Plane pl = planeOf(cell, s);
    SideChain& ch = out.side[std::size_t(s)];
    std::vector<std::pair<Vec3, std::uint32_t>> pts;
    for (std::uint32_t w = 0; w < topo.first.size(); ++w) {
      if (!border[w]) continue;
      const Vec3 p = posOf(m, topo.first[w]);
      if (p[pl.axis] == pl.value) pts.emplace_back(p, w);
    }
    std::sort(pts.begin(), pts.end());
    std::unordered_map<std::uint32_t, std::uint32_t> local;
    for (const auto& [p, w] : pts) {
      local.emplace(w, std::uint32_t(ch.points.size()));
      ch.points.push_back(p);
    }
    for (const auto& [a, b] : borderEdges) {
      auto ia = local.find(a), ib = local.find(b);
      if (ia != local.end() && ib != local.end()) ch.segments.push_back({ia->second, ib->second});
    }
    std::sort(ch.segments.begin(), ch.segments.end());
  }
  return out;
}

std::optional<int> sharedSide(const TileSides& a, const TileSides& b) {
  const auto& A = a.cell;
  const auto& B = b.cell;
  // Overlap along y for x-sides, along x for y-sides, of positive length.
  const bool yOverlap = std::min(A[3], B[3]) > std::max(A[1], B[1]);
  const bool xOverlap = std::min(A[2], B[2]) > std::max(A[0], B[0]);
  if (yOverlap && A[2] == B[0]) return 1;
  if (yOverlap && A[0] == B[2]) return 0;
  if (xOverlap && A[3] == B[1]) return 3;
  if (xOverlap && A[1] == B[3]) return 2;
  return std::nullopt;
}

std::array<std::array<double, 2>, 4> cornersOf(const TileSides& t) {
  const auto& c = t.cell;
  return {{{c[0], c[1]}, {c[2], c[1]}, {c[0], c[3]}, {c[2], c[3]}}};
}

JoinStats joinPair(const TileSides& a, const TileSides& b, const StitchOptions& options, TileEdits& editsA,
                   TileEdits& editsB) {
  JoinStats st;
  const auto sideA = sharedSide(a, b);
  if (!sideA) return st;
  const int sA = *sideA, sB = opposite(sA);
  const std::size_t axis = sA < 2 ? 0 : 1, along = 1 - axis;
  const double lo = std::max(a.cell[along], b.cell[along]), hi = std::min(a.cell[along + 2], b.cell[along + 2]);
  auto boundOfBoth = [&](double t) {
    return (t == a.cell[along] || t == a.cell[along + 2]) && (t == b.cell[along] || t == b.cell[along + 2]);
  };
  bool cornerLo = boundOfBoth(lo), cornerHi = boundOfBoth(hi);
  // An end where both cells end and neither was clipped on its side there (an outer corner):
  // the shared part goes on beyond it, over both tiles' overruns.
  const int loSide = int(2 * along), hiSide = loSide + 1;
  const auto open = [](const TileSides& t, int side) { return !((t.clipped >> side) & 1); };
  double from = lo, to = hi;
  if (cornerLo && open(a, loSide) && open(b, loSide)) from = -kInf, cornerLo = false;
  if (cornerHi && open(a, hiSide) && open(b, hiSide)) to = kInf, cornerHi = false;
  const SideChain* ch[2] = {&a.side[std::size_t(sA)], &b.side[std::size_t(sB)]};
  TileEdits* ed[2] = {&editsA, &editsB};
  // 0: not on the shared part; 1: a vertex to join; 2: a corner-line vertex (joinCorner's).
  std::vector<int> role[2];
  for (int s = 0; s < 2; ++s) {
    role[s].resize(ch[s]->points.size());
    for (std::size_t i = 0; i < ch[s]->points.size(); ++i) {
      const double t = ch[s]->points[i][along];
      role[s][i] = (t < from || t > to) ? 0 : ((t == lo && cornerLo) || (t == hi && cornerHi)) ? 2 : 1;
    }
  }
  auto d2 = [&](const Vec3& p, const Vec3& q) {
    const double dt = p[along] - q[along], dz = p[2] - q[2];
    return std::sqrt(dt * dt + dz * dz);
  };
  // Nearest joinable vertex of the other side.
  std::vector<std::pair<std::size_t, double>> nearest[2];
  for (int s = 0; s < 2; ++s) {
    const int o = 1 - s;
    nearest[s].assign(ch[s]->points.size(), {std::size_t(-1), kInf});
    for (std::size_t i = 0; i < ch[s]->points.size(); ++i) {
      if (role[s][i] != 1) continue;
      for (std::size_t j = 0; j < ch[o]->points.size(); ++j) {
        if (role[o][j] != 1) continue;
        const double d = d2(ch[s]->points[i], ch[o]->points[j]);
        if (d < nearest[s][i].second) nearest[s][i] = {j, d};
      }
    }
  }
  std::vector<char> matched[2] = {std::vector<char>(ch[0]->points.size(), 0), std::vector<char>(ch[1]->points.size(), 0)};
  for (std::size_t i = 0; i < ch[0]->points.size(); ++i) {
    const auto [j, d] = nearest[0][i];
    if (j == std::size_t(-1) || d > options.tolerance || nearest[1][j].first != i) continue;
    const Vec3& pa = ch[0]->points[i];
    const Vec3& pb = ch[1]->points[j];
    const Vec3 t = midpoint(pa, pb);
    editsA.moves.push_back({pa, t});
    editsB.moves.push_back({pb, t});
    matched[0][i] = matched[1][j] = 1;
    ++st.matched;
    st.maxMove = std::max({st.maxMove, dist3(pa, t), dist3(pb, t)});
  }
  // The others: inserted into the nearest border edge of the other side.
  for (int s = 0; s < 2; ++s) {
    const int o = 1 - s;
    for (std::size_t i = 0; i < ch[s]->points.size(); ++i) {
      if (role[s][i] != 1 || matched[s][i]) continue;
      const Vec3& p = ch[s]->points[i];
      double best = kInf, bestU = 0;
      std::size_t bestSeg = std::size_t(-1);
      for (std::size_t g = 0; g < ch[o]->segments.size(); ++g) {
        const Vec3& e0 = ch[o]->points[ch[o]->segments[g][0]];
        const Vec3& e1 = ch[o]->points[ch[o]->segments[g][1]];
        const double et = e1[along] - e0[along], ez = e1[2] - e0[2];
        const double len2 = et * et + ez * ez;
        if (len2 <= 1e-18) continue;
        double u = ((p[along] - e0[along]) * et + (p[2] - e0[2]) * ez) / len2;
        u = std::clamp(u, 0.0, 1.0);
        const double qt = e0[along] + u * et - p[along], qz = e0[2] + u * ez - p[2];
        const double d = std::sqrt(qt * qt + qz * qz);
        if (d < best) best = d, bestU = u, bestSeg = g;
      }
      if (bestSeg == std::size_t(-1) || best > options.tolerance) {
        ++st.unmatched;
        continue;
      }
      const Vec3& e0 = ch[o]->points[ch[o]->segments[bestSeg][0]];
      const Vec3& e1 = ch[o]->points[ch[o]->segments[bestSeg][1]];
      const double u = std::clamp(bestU, kMinSplitU, 1 - kMinSplitU);
      Vec3 q;
      for (std::size_t c = 0; c < 3; ++c) q[c] = e0[c] + u * (e1[c] - e0[c]);
      q[axis] = p[axis];  // on the plane exactly
      const Vec3 t = s == 0 ? midpoint(p, q) : midpoint(q, p);
      ed[s]->moves.push_back({p, t});
      ed[o]->splits.push_back({e0, e1, u, t});
      ++st.inserted;
      st.maxMove = std::max({st.maxMove, dist3(p, t), dist3(q, t)});
    }
  }
  return st;
}

JoinStats joinCorner(const std::vector<const TileSides*>& tiles, double x, double y, const StitchOptions& options,
                     std::vector<TileEdits*>& edits) {
  JoinStats st;
  struct Entry {
    double z;
    std::size_t tile;
    bool operator<(const Entry& o) const { return z != o.z ? z < o.z : tile < o.tile; }
  };
  std::vector<Entry> all;
  for (std::size_t i = 0; i < tiles.size(); ++i) {
    const auto& c = tiles[i]->cell;
    const int sx = x == c[0] ? 0 : x == c[2] ? 1 : -1, sy = y == c[1] ? 2 : y == c[3] ? 3 : -1;
    if (sx < 0 || sy < 0 || !((tiles[i]->clipped >> sx) & 1) || !((tiles[i]->clipped >> sy) & 1)) continue;
    std::vector<double> zs;
    for (const auto& side : tiles[i]->side)
      for (const auto& p : side.points)
        if (p[0] == x && p[1] == y) zs.push_back(p[2]);
    std::sort(zs.begin(), zs.end());
    zs.erase(std::unique(zs.begin(), zs.end()), zs.end());
    for (double z : zs) all.push_back({z, i});
  }
  std::sort(all.begin(), all.end());
  std::size_t start = 0;
  while (start < all.size()) {
    std::size_t end = start + 1;
    std::vector<char> seen(tiles.size(), 0);
    seen[all[start].tile] = 1;
    std::size_t distinct = 1;
    while (end < all.size() && all[end].z - all[start].z <= options.tolerance) {
      if (!seen[all[end].tile]) seen[all[end].tile] = 1, ++distinct;
      ++end;
    }
    if (distinct >= 2) {
      double sum = 0;
      for (std::size_t k = start; k < end; ++k) sum += all[k].z;
      const double mean = sum / double(end - start);
      for (std::size_t k = start; k < end; ++k) {
        edits[all[k].tile]->moves.push_back({{x, y, all[k].z}, {x, y, mean}});
        st.maxMove = std::max(st.maxMove, std::abs(all[k].z - mean));
      }
      st.matched += end - start;
    } else {
      ++st.unmatched;
    }
    start = end;
  }
  return st;
}

ApplyStats applyEdits(Mesh& m, const TileEdits& edits) {
  ApplyStats st;
  if (!m.triangleCount()) {
    st.missing = edits.moves.size() + edits.splits.size();
    return st;
  }
  const Topology topo(m);
  const std::size_t origVertices = m.vertexCount();
  // Splits per (triangle, edge k), u measured from the triangle's vertex k.
  std::map<std::pair<std::uint32_t, std::uint32_t>, std::vector<std::pair<double, Vec3>>> perEdge;
  for (const auto& s : edits.splits) {
    auto ia = topo.byPos.find(keyOf(s.a)), ib = topo.byPos.find(keyOf(s.b));
    if (ia == topo.byPos.end() || ib == topo.byPos.end()) {
      ++st.missing;
      continue;
    }
    auto ie = topo.edges.find(Topology::edgeKey(ia->second, ib->second));
    if (ie == topo.edges.end() || ie->second.count != 1) {
      ++st.missing;
      continue;
    }
    const auto& e = ie->second;
    const bool forward = topo.weld[m.indices[3 * std::size_t(e.tri) + e.k]] == ia->second;
    perEdge[{e.tri, e.k}].emplace_back(forward ? s.u : 1 - s.u, s.to);
  }
  if (!perEdge.empty()) {
    std::vector<std::uint32_t> idx;
    std::vector<std::uint32_t> ft, fc;
    const bool tex = !m.faceTexture.empty(), chart = !m.faceChart.empty(), uv = m.hasUvs();
    const std::size_t nt = m.triangleCount();
    for (std::size_t t = 0; t < nt; ++t) {
      const std::uint32_t v[3] = {m.indices[3 * t], m.indices[3 * t + 1], m.indices[3 * t + 2]};
      std::vector<std::array<std::uint32_t, 3>> tris{{v[0], v[1], v[2]}};
      for (std::uint32_t k = 0; k < 3; ++k) {
        auto it = perEdge.find({std::uint32_t(t), k});
        if (it == perEdge.end()) continue;
        auto list = it->second;
        std::sort(list.begin(), list.end(), [](const auto& l, const auto& r) { return l.first < r.first; });
        const std::uint32_t a = v[k], b = v[(k + 1) % 3];
        std::uint32_t prev = a;
        for (const auto& [u, to] : list) {
          const auto nv = std::uint32_t(m.vertexCount());
          m.positions.insert(m.positions.end(), to.begin(), to.end());
          if (uv) {
            for (std::size_t c = 0; c < 2; ++c)
              m.uvs.push_back(float(double(m.uvs[2 * std::size_t(a) + c]) +
                                    u * (double(m.uvs[2 * std::size_t(b) + c]) - double(m.uvs[2 * std::size_t(a) + c]))));
          }
          ++st.inserted;
          // The sub-triangle holding the directed edge (prev, b): split it at nv.
          for (std::size_t q = 0; q < tris.size(); ++q) {
            auto& tr = tris[q];
            int r = -1;
            for (int j = 0; j < 3; ++j)
              if (tr[std::size_t(j)] == prev && tr[std::size_t((j + 1) % 3)] == b) r = j;
            if (r < 0) continue;
            const std::uint32_t c = tr[std::size_t((r + 2) % 3)];
            tr = {prev, nv, c};
            tris.push_back({nv, b, c});
            break;
          }
          prev = nv;
        }
      }
      for (const auto& tr : tris) {
        idx.insert(idx.end(), tr.begin(), tr.end());
        if (tex) ft.push_back(m.faceTexture[t]);
        if (chart) fc.push_back(m.faceChart[t]);
      }
    }
    m.indices = std::move(idx);
    if (tex) m.faceTexture = std::move(ft);
    if (chart) m.faceChart = std::move(fc);
  }
  // Moves, of the vertices that were there before the splits. The first edit of a position wins.
  std::unordered_map<PosKey, Vec3, PosHash> moveTo;
  for (const auto& mv : edits.moves)
    if (!moveTo.emplace(keyOf(mv.from), mv.to).second) continue;
  std::unordered_map<PosKey, char, PosHash> used;
  for (std::size_t v = 0; v < origVertices; ++v) {
    const PosKey k = keyOf(&m.positions[3 * v]);
    auto it = moveTo.find(k);
    if (it == moveTo.end()) continue;
    used[k] = 1;
    const Vec3 from = posOf(m, v);
    st.maxMove = std::max(st.maxMove, dist3(from, it->second));
    for (std::size_t c = 0; c < 3; ++c) m.positions[3 * v + c] = it->second[c];
    ++st.moved;
  }
  st.missing += moveTo.size() - used.size();
  // Corner clusters may put two vertices of a tile on one point: the triangles between them
  // are dropped (an edge collapse along the corner line).
  if (st.moved) {
    std::vector<std::uint32_t> idx;
    std::vector<std::uint32_t> ft, fc;
    const bool tex = !m.faceTexture.empty(), chart = !m.faceChart.empty();
    for (std::size_t t = 0; t < m.triangleCount(); ++t) {
      const PosKey a = keyOf(&m.positions[3 * std::size_t(m.indices[3 * t])]);
      const PosKey b = keyOf(&m.positions[3 * std::size_t(m.indices[3 * t + 1])]);
      const PosKey c = keyOf(&m.positions[3 * std::size_t(m.indices[3 * t + 2])]);
      if (a == b || b == c || a == c) {
        ++st.dropped;
        continue;
      }
      idx.insert(idx.end(), m.indices.begin() + std::ptrdiff_t(3 * t), m.indices.begin() + std::ptrdiff_t(3 * t + 3));
      if (tex) ft.push_back(m.faceTexture[t]);
      if (chart) fc.push_back(m.faceChart[t]);
    }
    if (st.dropped) {
      m.indices = std::move(idx);
      if (tex) m.faceTexture = std::move(ft);
      if (chart) m.faceChart = std::move(fc);
      compact(m);
    }
  }
  return st;
}

std::string encodeSides(const TileSides& s) {
  Writer w;
  w.s = "STS2";
  w.put(s.key.level), w.put(s.key.x), w.put(s.key.y);
  for (double c : s.cell) w.put(c);
  w.put(s.clipped);
  for (const auto& ch : s.side) {
    w.put(std::uint32_t(ch.points.size()));
    for (const auto& p : ch.points) putVec3(w, p);
    w.put(std::uint32_t(ch.segments.size()));
    for (const auto& g : ch.segments) w.put(g[0]), w.put(g[1]);
  }
  return w.s;
}

std::optional<TileSides> decodeSides(const std::string& bytes) {
  if (bytes.size() < 4 || bytes.compare(0, 4, "STS2") != 0) return std::nullopt;
  Reader r{bytes, 4};
  TileSides s;
  s.key.level = r.get<std::uint8_t>();
  s.key.x = r.get<std::uint32_t>();
  s.key.y = r.get<std::uint32_t>();
  for (double& c : s.cell) c = r.get<double>();
  s.clipped = r.get<std::uint8_t>();
  if (s.clipped > 0xF) return std::nullopt;
  for (auto& ch : s.side) {
    std::uint32_t n = 0;
    if (!r.count(n, 24)) return std::nullopt;
    for (std::uint32_t i = 0; i < n; ++i) ch.points.push_back(getVec3(r));
    if (!r.count(n, 8)) return std::nullopt;
    for (std::uint32_t i = 0; i < n; ++i) {
      const std::uint32_t a = r.get<std::uint32_t>(), b = r.get<std::uint32_t>();
      if (a >= ch.points.size() || b >= ch.points.size()) return std::nullopt;
      ch.segments.push_back({a, b});
    }
  }
  if (!r.ok || r.at != bytes.size()) return std::nullopt;
  return s;
}

std::string encodeEdits(const TileEdits& e) {
  Writer w;
  w.s = "STE1";
  w.put(std::uint32_t(e.moves.size()));
  for (const auto& m : e.moves) putVec3(w, m.from), putVec3(w, m.to);
  w.put(std::uint32_t(e.splits.size()));
  for (const auto& s : e.splits) putVec3(w, s.a), putVec3(w, s.b), w.put(s.u), putVec3(w, s.to);
  return w.s;
}

std::optional<TileEdits> decodeEdits(const std::string& bytes) {
  if (bytes.size() < 4 || bytes.compare(0, 4, "STE1") != 0) return std::nullopt;
  Reader r{bytes, 4};
  TileEdits e;
  std::uint32_t n = 0;
  if (!r.count(n, 48)) return std::nullopt;
  for (std::uint32_t i = 0; i < n; ++i) {
    Move m;
    m.from = getVec3(r);
    m.to = getVec3(r);
    e.moves.push_back(m);
  }
  if (!r.count(n, 80)) return std::nullopt;
  for (std::uint32_t i = 0; i < n; ++i) {
    Split s;
    s.a = getVec3(r);
    s.b = getVec3(r);
    s.u = r.get<double>();
    s.to = getVec3(r);
    e.splits.push_back(s);
  }
  if (!r.ok || r.at != bytes.size()) return std::nullopt;
  return e;
}

StitchStats stitchTiles(std::vector<std::pair<TileKey, Mesh>>& tiles, const QuadtreeFrame& frame,
                        const StitchOptions& options) {
  StitchStats st;
  std::sort(tiles.begin(), tiles.end(), [](const auto& l, const auto& r) { return depthFirstLess(l.first, r.first); });
  std::vector<TileSides> sides;
  std::vector<std::array<double, 4>> cells;
  for (const auto& [key, mesh] : tiles) cells.push_back(cellOf(key, frame));
  const auto clip = neighbourSides(cells);
  for (std::size_t i = 0; i < tiles.size(); ++i) {
    auto& [key, mesh] = tiles[i];
    const auto p = prepareTile(mesh, cells[i], options, clip[i]);
    st.prepare.clippedTriangles += p.clippedTriangles;
    st.prepare.snappedVertices += p.snappedVertices;
    sides.push_back(extractSides(mesh, key, cells[i], clip[i]));
  }
  std::vector<TileEdits> edits(tiles.size());
  auto add = [&](const JoinStats& j) {
    st.join.matched += j.matched, st.join.inserted += j.inserted, st.join.unmatched += j.unmatched;
    st.join.maxMove = std::max(st.join.maxMove, j.maxMove);
  };
  for (std::size_t i = 0; i < tiles.size(); ++i)
    for (std::size_t j = i + 1; j < tiles.size(); ++j)
      if (sharedSide(sides[i], sides[j])) {
        ++st.pairs;
        add(joinPair(sides[i], sides[j], options, edits[i], edits[j]));
      }
  std::map<std::array<double, 2>, std::vector<std::size_t>> corners;
  for (std::size_t i = 0; i < tiles.size(); ++i)
    for (const auto& c : cornersOf(sides[i])) corners[c].push_back(i);
  for (const auto& [c, members] : corners) {
    if (members.size() < 2) continue;
    ++st.corners;
    std::vector<const TileSides*> ts;
    std::vector<TileEdits*> es;
    for (auto i : members) ts.push_back(&sides[i]), es.push_back(&edits[i]);
    add(joinCorner(ts, c[0], c[1], options, es));
  }
  for (std::size_t i = 0; i < tiles.size(); ++i) {
    const auto a = applyEdits(tiles[i].second, edits[i]);
    st.apply.moved += a.moved, st.apply.inserted += a.inserted, st.apply.missing += a.missing, st.apply.dropped += a.dropped;
    st.apply.maxMove = std::max(st.apply.maxMove, a.maxMove);
  }
  return st;
}

}  // namespace citylod::stitch
