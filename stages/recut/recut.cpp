// Re-cutting leaves into the quadtree's cells (see recut.h and README.md).
#include "stages/recut/recut.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <unordered_map>

#include "engine/core/record_io.h"

namespace citylod::recut {

namespace {

struct V {
  double p[3];
  float uv[2];
};

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

/// The value of grid line k at `level` on axis `axis` (0: x, 1: y): origin + k * cell side, the
/// same arithmetic as QuadtreeFrame::footprint and stitch::cellOf.
double lineAt(const QuadtreeFrame& f, int level, int axis, std::int64_t k) {
  return (axis == 0 ? f.originX : f.originY) + double(k) * f.nodeSize(level);
}

/// The column (row) of coordinate c: the largest k in [0, n) with line(k) <= c (0 below the root).
std::int64_t cellIndex(const QuadtreeFrame& f, int level, int axis, double c) {
  const std::int64_t n = std::int64_t(1) << level;
  const double o = axis == 0 ? f.originX : f.originY;
  double q = std::floor((c - o) / f.nodeSize(level));
  if (!(q >= 0)) q = 0;  // NaN too
  std::int64_t k = q >= double(n - 1) ? n - 1 : std::int64_t(q);
  while (k > 0 && lineAt(f, level, axis, k) > c) --k;
  while (k < n - 1 && lineAt(f, level, axis, k + 1) <= c) ++k;
  return k;
}

/// The point where edge (a, b) meets the plane coord[axis] = v, computed from the
/// lexicographically smaller endpoint so that the same edge gives the same point from any side.
V cutPoint(const V& a0, const V& b0, int axis, double v) {
  const V* a = &a0;
  const V* b = &b0;
  if (std::lexicographical_compare(b->p, b->p + 3, a->p, a->p + 3)) std::swap(a, b);
  const double t = (v - a->p[axis]) / (b->p[axis] - a->p[axis]);
  V out;
  for (int c = 0; c < 3; ++c) out.p[c] = c == axis ? v : a->p[c] + t * (b->p[c] - a->p[c]);
  for (int c = 0; c < 2; ++c) out.uv[c] = float(double(a->uv[c]) + t * (double(b->uv[c]) - double(a->uv[c])));
  return out;
}

using Poly = std::vector<V>;

/// Splits convex polygon `in` by coord[axis] = v into the part below (`lo`) and above (`hi`).
/// A polygon lying in the plane goes above. Returns which parts are non-empty (bit 0 lo, bit 1 hi).
int split(const Poly& in, int axis, double v, Poly& lo, Poly& hi) {
  lo.clear();
  hi.clear();
  bool below = false, above = false;
  for (const V& x : in) below |= x.p[axis] < v, above |= x.p[axis] > v;
  if (!below) {
    hi = in;
    return 2;
  }
  if (!above) {
    lo = in;
    return 1;
  }
  const std::size_t n = in.size();
  for (std::size_t i = 0; i < n; ++i) {
    const V& c = in[i];
    const V& d = in[(i + 1) % n];
    const int sc = c.p[axis] < v ? -1 : (c.p[axis] > v ? 1 : 0);
    const int sd = d.p[axis] < v ? -1 : (d.p[axis] > v ? 1 : 0);
    if (sc <= 0) lo.push_back(c);
    if (sc >= 0) hi.push_back(c);
    if ((sc < 0 && sd > 0) || (sc > 0 && sd < 0)) {
      const V x = cutPoint(c, d, axis, v);
      lo.push_back(x);
      hi.push_back(x);
    }
  }
  return 3;
}

struct VKey {
  std::uint64_t b[4];
  bool operator==(const VKey& o) const { return std::memcmp(b, o.b, sizeof b) == 0; }
};
struct VKeyHash {
  std::size_t operator()(const VKey& k) const { return std::size_t(record::fnv(k.b, sizeof k.b)); }
};

/// A piece being built: vertices welded by exact position and UV.
struct Builder {
  Mesh mesh;
  std::unordered_map<VKey, std::uint32_t, VKeyHash> ids;
  std::vector<std::uint32_t> srcTexture;  ///< per face: the leaf's texture id
  bool uv = false, chart = false;
  std::uint32_t vertex(const V& x) {
    VKey k{};
    for (int c = 0; c < 3; ++c) {
      const double d = x.p[c] + 0.0;  // -0 -> +0
      std::memcpy(&k.b[c], &d, 8);
    }
    std::uint32_t u0 = 0, u1 = 0;
    if (uv) std::memcpy(&u0, &x.uv[0], 4), std::memcpy(&u1, &x.uv[1], 4);
    k.b[3] = (std::uint64_t(u0) << 32) | u1;
    auto [it, fresh] = ids.emplace(k, std::uint32_t(mesh.vertexCount()));
    if (fresh) {
      mesh.positions.insert(mesh.positions.end(), x.p, x.p + 3);
      if (uv) mesh.uvs.insert(mesh.uvs.end(), x.uv, x.uv + 2);
    }
    return it->second;
  }
  void triangle(const V& a, const V& b, const V& c, std::uint32_t tex, std::uint32_t ch) {
    auto same = [](const V& x, const V& y) { return x.p[0] == y.p[0] && x.p[1] == y.p[1] && x.p[2] == y.p[2]; };
    if (same(a, b) || same(b, c) || same(a, c)) return;
    const std::uint32_t ia = vertex(a), ib = vertex(b), ic = vertex(c);
    mesh.indices.insert(mesh.indices.end(), {ia, ib, ic});
    srcTexture.push_back(tex);
    if (chart) mesh.faceChart.push_back(ch);
  }
};

}  // namespace

std::array<double, 4> cellBox(const TileKey& key, const QuadtreeFrame& frame) {
  return {lineAt(frame, key.level, 0, key.x), lineAt(frame, key.level, 1, key.y), lineAt(frame, key.level, 0, std::int64_t(key.x) + 1),
          lineAt(frame, key.level, 1, std::int64_t(key.y) + 1)};
}

Alignment checkAlignment(const std::vector<LeafExtent>& leaves, const QuadtreeFrame& frame, double tolerance) {
  Alignment a;
  a.leaves = leaves.size();
  std::vector<std::size_t> order;
  for (std::size_t i = 0; i < leaves.size(); ++i) {
    const auto& l = leaves[i];
    if (int(l.key.level) != frame.leafLevel) ++a.offLevel;
    if (l.bounds.empty()) continue;
    order.push_back(i);
    const auto c = cellBox(l.key, frame);
    const double over = std::max({c[0] - l.bounds.min[0], l.bounds.max[0] - c[2], c[1] - l.bounds.min[1],
                                  l.bounds.max[1] - c[3], 0.0});
    a.maxOverrun = std::max(a.maxOverrun, over);
    if (over > tolerance) ++a.overrunning;
  }
  std::sort(order.begin(), order.end(), [&](std::size_t x, std::size_t y) {
    return leaves[x].bounds.min[0] < leaves[y].bounds.min[0] || (leaves[x].bounds.min[0] == leaves[y].bounds.min[0] && x < y);
  });
  const double lim = 2 * tolerance;
  for (std::size_t i = 0; i < order.size(); ++i) {
    const Box3& p = leaves[order[i]].bounds;
    for (std::size_t j = i + 1; j < order.size(); ++j) {
      const Box3& q = leaves[order[j]].bounds;
      if (q.min[0] >= p.max[0] - lim) break;
      const double ox = std::min(p.max[0], q.max[0]) - q.min[0];
      const double oy = std::min(p.max[1], q.max[1]) - std::max(p.min[1], q.min[1]);
      if (ox > lim && oy > lim) ++a.overlapping;
    }
  }
  a.misaligned = a.offLevel || a.overrunning || a.overlapping;
  if (a.misaligned) {
    char buf[256];
    std::snprintf(buf, sizeof buf,
                  "%zu of %zu leaves off the leaf level, %zu cross their cell's sides by more than %.3g m (at most %.3f m), "
                  "%zu overlapping pairs",
                  a.offLevel, a.leaves, a.overrunning, tolerance, a.maxOverrun, a.overlapping);
    a.why = buf;
  }
  return a;
}

int recutLevel(const std::vector<LeafExtent>& leaves, const QuadtreeFrame& frame) {
  std::vector<double> ext;
  for (const auto& l : leaves)
    if (!l.bounds.empty()) ext.push_back(std::max(l.bounds.max[0] - l.bounds.min[0], l.bounds.max[1] - l.bounds.min[1]));
  const double m = median(ext);
  int level = std::clamp(frame.leafLevel, 0, TileKey::kMaxLevel);
  while (level > 0 && frame.nodeSize(level) < 0.7 * m) --level;
  return level;
}

std::vector<Piece> cutByGrid(const Mesh& leaf, const QuadtreeFrame& frame, int level) {
  std::map<std::pair<std::int64_t, std::int64_t>, Builder> cells;  // (column, row)
  const bool uv = leaf.hasUvs(), chart = !leaf.faceChart.empty(), tex = !leaf.faceTexture.empty();
  Poly tri(3), lo, hi, rest, colPiece;
  std::vector<std::pair<std::int64_t, Poly>> columns;
  auto emit = [&](std::int64_t cx, std::int64_t cy, const Poly& poly, std::uint32_t t, std::uint32_t ch) {
    auto [it, fresh] = cells.try_emplace({cx, cy});
    Builder& b = it->second;
    if (fresh) b.uv = uv, b.chart = chart;
    for (std::size_t k = 1; k + 1 < poly.size(); ++k) b.triangle(poly[0], poly[k], poly[k + 1], t, ch);
  };
  for (std::size_t f = 0; f < leaf.triangleCount(); ++f) {
    for (int k = 0; k < 3; ++k) {
      const std::size_t v = leaf.indices[3 * f + k];
      for (int c = 0; c < 3; ++c) tri[k].p[c] = leaf.positions[3 * v + c];
      tri[k].uv[0] = uv ? leaf.uvs[2 * v] : 0.f;
      tri[k].uv[1] = uv ? leaf.uvs[2 * v + 1] : 0.f;
    }
    const std::uint32_t t = tex ? leaf.faceTexture[f] : kNoTexture;
    const std::uint32_t ch = chart ? leaf.faceChart[f] : 0;
    double mn[2], mx[2];
    for (int a = 0; a < 2; ++a) {
      mn[a] = std::min({tri[0].p[a], tri[1].p[a], tri[2].p[a]});
      mx[a] = std::max({tri[0].p[a], tri[1].p[a], tri[2].p[a]});
    }
    const std::int64_t c0 = cellIndex(frame, level, 0, mn[0]), c1 = cellIndex(frame, level, 0, mx[0]);
    const std::int64_t r0 = cellIndex(frame, level, 1, mn[1]), r1 = cellIndex(frame, level, 1, mx[1]);
    if (c0 == c1 && r0 == r1) {
      emit(c0, r0, tri, t, ch);
      continue;
    }
    columns.clear();
    rest = tri;
    for (std::int64_t cx = c0; cx < c1 && !rest.empty(); ++cx) {
      const int parts = split(rest, 0, lineAt(frame, level, 0, cx + 1), lo, hi);
      if (parts & 1) columns.emplace_back(cx, lo);
      if (parts & 2) rest = hi;
      else rest.clear();
    }
    if (!rest.empty()) columns.emplace_back(c1, rest);
    for (auto& [cx, poly] : columns) {
      double pmn = poly[0].p[1], pmx = poly[0].p[1];
      for (const V& x : poly) pmn = std::min(pmn, x.p[1]), pmx = std::max(pmx, x.p[1]);
      const std::int64_t q0 = cellIndex(frame, level, 1, pmn), q1 = cellIndex(frame, level, 1, pmx);
      colPiece = poly;
      for (std::int64_t cy = q0; cy < q1 && !colPiece.empty(); ++cy) {
        const int parts = split(colPiece, 1, lineAt(frame, level, 1, cy + 1), lo, hi);
        if (parts & 1) emit(cx, cy, lo, t, ch);
        if (parts & 2) colPiece = hi;
        else colPiece.clear();
      }
      if (!colPiece.empty()) emit(cx, q1, colPiece, t, ch);
    }
  }
  std::vector<Piece> out;
  for (auto& [cr, b] : cells) {
    if (b.mesh.indices.empty()) continue;
    Piece p;
    p.cell = TileKey{std::uint8_t(level), std::uint32_t(cr.first), std::uint32_t(cr.second)};
    p.mesh = std::move(b.mesh);
    p.mesh.doubleSided = leaf.doubleSided;
    p.mesh.texturesFilled = leaf.texturesFilled;
    // The leaf's textures this piece uses, in the leaf's order.
    std::vector<std::uint32_t> used;
    for (auto id : b.srcTexture)
      if (id != kNoTexture && id < leaf.textures.size()) used.push_back(id);
    std::sort(used.begin(), used.end());
    used.erase(std::unique(used.begin(), used.end()), used.end());
    std::map<std::uint32_t, std::uint32_t> remap;
    for (auto id : used) {
      remap[id] = std::uint32_t(p.mesh.textures.size());
      p.mesh.textures.push_back(leaf.textures[id]);
    }
    if (tex) {
      p.mesh.faceTexture.reserve(b.srcTexture.size());
      for (auto id : b.srcTexture) {
        auto it = remap.find(id);
        p.mesh.faceTexture.push_back(it == remap.end() ? kNoTexture : it->second);
      }
    }
    p.bounds = p.mesh.bounds();
    out.push_back(std::move(p));
  }
  std::sort(out.begin(), out.end(), [](const Piece& a, const Piece& b) { return depthFirstLess(a.cell, b.cell); });
  return out;
}

std::vector<TileKey> foldStrips(const std::vector<CellContent>& cells, const QuadtreeFrame& frame, double tolerance) {
  std::map<TileKey, std::size_t> at;
  for (std::size_t i = 0; i < cells.size(); ++i) at[cells[i].cell] = i;
  // Per cell: which side its whole content hugs (dx, dy in -1..1), (0, 0) when none.
  std::vector<std::array<int, 2>> hug(cells.size(), {0, 0});
  for (std::size_t i = 0; i < cells.size(); ++i) {
    const Box3& b = cells[i].bounds;
    if (b.empty()) continue;
    const auto c = cellBox(cells[i].cell, frame);
    int dx = 0, dy = 0;
    if (b.max[0] - c[0] <= tolerance) dx = -1;
    else if (c[2] - b.min[0] <= tolerance) dx = 1;
    if (b.max[1] - c[1] <= tolerance) dy = -1;
    else if (c[3] - b.min[1] <= tolerance) dy = 1;
    hug[i] = {dx, dy};
  }
  std::vector<TileKey> target(cells.size());
  for (std::size_t i = 0; i < cells.size(); ++i) {
    target[i] = cells[i].cell;
    const auto [dx, dy] = hug[i];
    if (dx == 0 && dy == 0) continue;
    const TileKey k = cells[i].cell;
    const std::int64_t n = std::int64_t(1) << k.level;
    for (const auto& d : {std::array<int, 2>{dx, dy}, std::array<int, 2>{dx, 0}, std::array<int, 2>{0, dy}}) {
      if (d[0] == 0 && d[1] == 0) continue;
      const std::int64_t x = std::int64_t(k.x) + d[0], y = std::int64_t(k.y) + d[1];
      if (x < 0 || y < 0 || x >= n || y >= n) continue;
      auto it = at.find(TileKey{k.level, std::uint32_t(x), std::uint32_t(y)});
      if (it == at.end()) continue;
      const auto& h = hug[it->second];
      if (h[0] != 0 || h[1] != 0 || cells[it->second].bounds.empty()) continue;  // a strip itself
      target[i] = it->first;
      break;
    }
  }
  return target;
}

namespace {

/// Per vertex of `m`: whether it lies on an open edge (an edge of one triangle, vertices taken
/// by exact position, so UV seams are no borders).
std::vector<std::uint8_t> openVertices(const Mesh& m) {
  std::unordered_map<VKey, std::uint32_t, VKeyHash> posId;
  std::vector<std::uint32_t> id(m.vertexCount());
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    VKey k{};
    std::memcpy(k.b, &m.positions[3 * v], 3 * sizeof(double));
    id[v] = posId.emplace(k, std::uint32_t(posId.size())).first->second;
  }
  std::unordered_map<std::uint64_t, std::uint32_t> uses;
  auto edgeKey = [&](std::uint32_t a, std::uint32_t b) {
    const std::uint32_t x = std::min(id[a], id[b]), y = std::max(id[a], id[b]);
    return (std::uint64_t(x) << 32) | y;
  };
  for (std::size_t t = 0; t < m.triangleCount(); ++t)
    for (std::size_t e = 0; e < 3; ++e) ++uses[edgeKey(m.indices[3 * t + e], m.indices[3 * t + (e + 1) % 3])];
  std::vector<std::uint8_t> open(m.vertexCount(), 0);
  for (std::size_t t = 0; t < m.triangleCount(); ++t)
    for (std::size_t e = 0; e < 3; ++e) {
      const std::uint32_t a = m.indices[3 * t + e], b = m.indices[3 * t + (e + 1) % 3];
      if (uses[edgeKey(a, b)] == 1) open[a] = open[b] = 1;
    }
  return open;
}

std::uint32_t findRoot(std::vector<std::uint32_t>& parent, std::uint32_t v) {
  while (parent[v] != v) v = parent[v] = parent[parent[v]];
  return v;
}

}  // namespace

Mesh mergePieces(std::vector<Mesh>&& pieces) {
  Mesh out;
  for (auto& p : pieces) out.append(std::move(p));
  return out;
}

Mesh mergePieces(std::vector<Mesh>&& pieces, const std::array<double, 4>& cell, double weldTolerance) {
  std::vector<std::uint8_t> open;
  std::vector<std::uint32_t> pieceOf;
  for (std::size_t i = 0; i < pieces.size(); ++i) {
    const auto o = openVertices(pieces[i]);
    open.insert(open.end(), o.begin(), o.end());
    pieceOf.insert(pieceOf.end(), pieces[i].vertexCount(), std::uint32_t(i));
  }
  const std::size_t n = pieces.size();
  Mesh out = mergePieces(std::move(pieces));
  if (!(weldTolerance > 0) || n < 2 || open.size() != out.vertexCount()) return out;
  // Vertices on the cell's sides never move: the sides stay bit-identical to the neighbours'.
  auto onSide = [&](std::size_t v) {
    const double x = out.positions[3 * v], y = out.positions[3 * v + 1];
    return x == cell[0] || x == cell[2] || y == cell[1] || y == cell[3];
  };
  // Open vertices hashed on a grid of weldTolerance.
  const double e = weldTolerance;
  auto cellOf = [&](std::size_t v, int d0, int d1, int d2) {
    std::array<std::int64_t, 3> c{};
    const int d[3] = {d0, d1, d2};
    for (std::size_t k = 0; k < 3; ++k) c[k] = std::int64_t(std::floor(out.positions[3 * v + k] / e)) + d[k];
    return c;
  };
  std::map<std::array<std::int64_t, 3>, std::vector<std::uint32_t>> grid;
  for (std::size_t v = 0; v < out.vertexCount(); ++v)
    if (open[v]) grid[cellOf(v, 0, 0, 0)].push_back(std::uint32_t(v));
  auto lexLess = [&](std::uint32_t a, std::uint32_t b) {
    return std::lexicographical_compare(&out.positions[3 * a], &out.positions[3 * a] + 3, &out.positions[3 * b],
                                        &out.positions[3 * b] + 3);
  };
  // Clusters of open vertices of different pieces within the tolerance (vertices on a side are
  // anchors: the cluster moves onto the smallest of them, else onto its smallest member).
  std::vector<std::uint32_t> parent(out.vertexCount());
  for (std::size_t v = 0; v < parent.size(); ++v) parent[v] = std::uint32_t(v);
  std::vector<std::uint8_t> side(out.vertexCount(), 0);
  constexpr std::uint32_t kNone = ~std::uint32_t(0);
  std::vector<std::uint32_t> anchor(out.vertexCount(), kNone);  // per mover: its smallest side vertex in reach
  std::vector<std::uint32_t> movers;
  for (std::size_t v = 0; v < out.vertexCount(); ++v)
    if (open[v]) side[v] = onSide(v) ? 1 : 0;
  for (std::size_t v = 0; v < out.vertexCount(); ++v) {
    if (!open[v] || side[v]) continue;
    movers.push_back(std::uint32_t(v));
    for (int d0 = -1; d0 <= 1; ++d0)
      for (int d1 = -1; d1 <= 1; ++d1)
        for (int d2 = -1; d2 <= 1; ++d2) {
          const auto it = grid.find(cellOf(v, d0, d1, d2));
          if (it == grid.end()) continue;
          for (const std::uint32_t r : it->second) {
            if (r == v || pieceOf[r] == pieceOf[v]) continue;
            double d2sum = 0;
            for (std::size_t k = 0; k < 3; ++k) {
              const double dk = out.positions[3 * r + k] - out.positions[3 * v + k];
              d2sum += dk * dk;
            }
            if (d2sum > e * e) continue;
            if (side[r]) {
              if (anchor[v] == kNone || lexLess(r, anchor[v])) anchor[v] = r;
            } else {
              const std::uint32_t a = findRoot(parent, std::uint32_t(v)), b = findRoot(parent, r);
              if (a != b) parent[std::max(a, b)] = std::min(a, b);
            }
          }
        }
  }
  // Per cluster root: the target vertex (smallest anchor of any member, else smallest member).
  std::vector<std::uint32_t> target(out.vertexCount(), kNone);
  std::vector<std::uint8_t> hasAnchor(out.vertexCount(), 0);
  for (const std::uint32_t v : movers) {
    const std::uint32_t r = findRoot(parent, v);
    if (anchor[v] != kNone) {
      if (!hasAnchor[r] || lexLess(anchor[v], target[r])) target[r] = anchor[v];
      hasAnchor[r] = 1;
    } else if (!hasAnchor[r] && (target[r] == kNone || lexLess(v, target[r]))) {
      target[r] = v;
    }
  }
  std::vector<std::uint8_t> moved(out.vertexCount(), 0);
  std::vector<double> snapped(out.positions);
  for (const std::uint32_t v : movers) {
    const std::uint32_t r = findRoot(parent, v);
    const std::uint32_t t = target[r];
    if (t == kNone || t == v) continue;
    bool differs = false;
    for (std::size_t k = 0; k < 3; ++k) differs |= out.positions[3 * t + k] != out.positions[3 * v + k];
    if (!differs) continue;
    for (std::size_t k = 0; k < 3; ++k) snapped[3 * v + k] = out.positions[3 * t + k];
    moved[v] = 1;
  }
  out.positions = std::move(snapped);
  // Triangles that the snap collapsed (two corners at one position) go.
  const bool perFaceTex = out.faceTexture.size() == out.triangleCount();
  const bool perFaceChart = out.faceChart.size() == out.triangleCount();
  std::size_t w = 0;
  for (std::size_t t = 0; t < out.triangleCount(); ++t) {
    const std::uint32_t* c = &out.indices[3 * t];
    bool keep = true;
    if (moved[c[0]] || moved[c[1]] || moved[c[2]]) {
      auto same = [&](std::uint32_t a, std::uint32_t b) {
        return out.positions[3 * a] == out.positions[3 * b] && out.positions[3 * a + 1] == out.positions[3 * b + 1] &&
               out.positions[3 * a + 2] == out.positions[3 * b + 2];
      };
      keep = !same(c[0], c[1]) && !same(c[1], c[2]) && !same(c[0], c[2]);
    }
    if (!keep) continue;
    if (w != t) {
      for (std::size_t k = 0; k < 3; ++k) out.indices[3 * w + k] = out.indices[3 * t + k];
      if (perFaceTex) out.faceTexture[w] = out.faceTexture[t];
      if (perFaceChart) out.faceChart[w] = out.faceChart[t];
    }
    ++w;
  }
  out.indices.resize(3 * w);
  if (perFaceTex) out.faceTexture.resize(w);
  if (perFaceChart) out.faceChart.resize(w);
  return out;
}

std::vector<std::pair<TileKey, Mesh>> recutLeaves(const std::vector<std::pair<TileKey, Mesh>>& leaves,
                                                  const QuadtreeFrame& frame, const RecutOptions& options, int level) {
  std::vector<std::size_t> order(leaves.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return depthFirstLess(leaves[a].first, leaves[b].first); });
  // cell -> (source rank, piece)
  std::map<TileKey, std::vector<std::pair<std::size_t, Piece>>, decltype(&depthFirstLess)> byCell(&depthFirstLess);
  for (std::size_t r = 0; r < order.size(); ++r)
    for (auto& p : cutByGrid(leaves[order[r]].second, frame, level)) byCell[p.cell].emplace_back(r, std::move(p));
  std::vector<CellContent> content;
  for (const auto& [k, ps] : byCell) {
    CellContent c{k, {}};
    for (const auto& [r, p] : ps) c.bounds.extend(p.bounds);
    content.push_back(c);
  }
  const auto target = foldStrips(content, frame, options.tolerance);
  // target cell -> (source rank, original cell, piece)
  std::map<TileKey, std::vector<std::pair<std::pair<std::size_t, TileKey>, Mesh>>, decltype(&depthFirstLess)> into(&depthFirstLess);
  std::size_t i = 0;
  for (auto& [k, ps] : byCell) {
    for (auto& [r, p] : ps) into[target[i]].push_back({{r, k}, std::move(p.mesh)});
    ++i;
  }
  std::vector<std::pair<TileKey, Mesh>> out;
  for (auto& [k, ps] : into) {
    std::sort(ps.begin(), ps.end(), [](const auto& a, const auto& b) {
      if (a.first.first != b.first.first) return a.first.first < b.first.first;
      return depthFirstLess(a.first.second, b.first.second);
    });
    std::vector<Mesh> meshes;
    for (auto& [_, m] : ps) meshes.push_back(std::move(m));
    out.emplace_back(k, mergePieces(std::move(meshes), cellBox(k, frame)));
  }
  return out;
}

std::string encodeMeshBlob(const Mesh& m) {
  record::Writer w;
  w.s = "RMB1";
  w.put(std::uint8_t((m.doubleSided ? 1 : 0) | (m.texturesFilled ? 2 : 0)));
  w.vec(m.positions);
  w.vec(m.uvs);
  w.vec(m.indices);
  w.vec(m.faceTexture);
  w.vec(m.faceChart);
  w.put(std::uint32_t(m.textures.size()));
  for (const auto& t : m.textures) {
    w.put(std::uint8_t(t.format));
    w.put(t.width);
    w.put(t.height);
    w.put(t.channels);
    w.vec(t.bytes);
  }
  return std::move(w.s);
}

std::optional<Mesh> decodeMeshBlob(const std::string& s) {
  record::Reader r{s};
  if (!r.magic("RMB1")) return std::nullopt;
  Mesh m;
  const std::uint8_t flags = r.get<std::uint8_t>();
  m.doubleSided = (flags & 1) != 0;
  m.texturesFilled = (flags & 2) != 0;
  m.positions = r.vec<double>();
  m.uvs = r.vec<float>();
  m.indices = r.vec<std::uint32_t>();
  m.faceTexture = r.vec<std::uint32_t>();
  m.faceChart = r.vec<std::uint32_t>();
  const auto n = r.get<std::uint32_t>();
  for (std::uint32_t i = 0; i < n && r.ok; ++i) {
    Texture t;
    t.format = ImageFormat(r.get<std::uint8_t>());
    t.width = r.get<std::uint32_t>();
    t.height = r.get<std::uint32_t>();
    t.channels = r.get<std::uint8_t>();
    t.bytes = r.vec<std::uint8_t>();
    m.textures.push_back(std::move(t));
  }
  if (!r.ok || r.at != s.size() || !m.validate().empty()) return std::nullopt;
  return m;
}

std::uint64_t meshHash(const Mesh& m) { return record::fnv(encodeMeshBlob(m)); }

}  // namespace citylod::recut
