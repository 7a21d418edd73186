#include "stages/retexture/segment.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <queue>
#include <tuple>

namespace citylod::retex {

namespace {

using V3 = std::array<double, 3>;
constexpr std::uint32_t kNone = kNoTexture;

V3 add(const V3& a, const V3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
V3 mul(const V3& a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
double len(const V3& a) { return std::sqrt(dot(a, a)); }
V3 unit(const V3& a) {
  const double l = len(a);
  return l > 0 ? mul(a, 1 / l) : V3{0, 0, 0};
}

struct Geometry {
  std::vector<V3> normal, smooth, centroid;  ///< unit raw normal, unit smoothed normal, centroid
  std::vector<double> area, flatness;        ///< flatness: |sum a n| / sum a over the face's vertex ring
  std::vector<std::array<double, 3>> edge;   ///< length of edge (c, c+1)
  std::vector<std::array<double, 3>> angle;  ///< angle at corner c
  std::uint32_t welded = 0;
  std::vector<double> deficit;               ///< per welded vertex, 2 pi - its faces' angles there
  std::vector<std::uint8_t> border;          ///< per welded vertex, on an open or non-manifold edge
  std::vector<std::uint32_t> vfStart, vf;    ///< per welded vertex, its faces (CSR)
};

V3 corner(const Mesh& m, std::size_t f, int k) {
  const double* p = &m.positions[3 * std::size_t(m.indices[3 * f + std::size_t(k)])];
  return {p[0], p[1], p[2]};
}

Geometry geometry(const Mesh& m, const std::vector<std::uint32_t>& weld, const std::vector<std::uint32_t>& adj,
                  int rings) {
  const std::size_t nf = m.triangleCount();
  Geometry g;
  g.normal.resize(nf);
  g.centroid.resize(nf);
  g.area.resize(nf);
  g.edge.resize(nf);
  for (std::uint32_t w : weld) g.welded = std::max(g.welded, w + 1);
  std::vector<V3> weighted(nf);  // area x normal
  for (std::size_t f = 0; f < nf; ++f) {
    const V3 a = corner(m, f, 0), b = corner(m, f, 1), c = corner(m, f, 2);
    const V3 u{b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v{c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    const V3 n{u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    g.area[f] = 0.5 * len(n);
    g.normal[f] = unit(n);
    weighted[f] = mul(n, 0.5);
    g.centroid[f] = mul(add(add(a, b), c), 1.0 / 3);
    const V3 p[3] = {a, b, c};
    for (int k = 0; k < 3; ++k) {
      const V3& q = p[(k + 1) % 3];
      g.edge[f][std::size_t(k)] = len({q[0] - p[k][0], q[1] - p[k][1], q[2] - p[k][2]});
    }
  }
  g.deficit.assign(g.welded, 2 * M_PI);
  g.angle.resize(nf);
  g.vfStart.assign(std::size_t(g.welded) + 1, 0);
  for (std::size_t f = 0; f < nf; ++f) {
    const V3 p[3] = {corner(m, f, 0), corner(m, f, 1), corner(m, f, 2)};
    for (int k = 0; k < 3; ++k) {
      const V3 &o = p[k], &a = p[(k + 1) % 3], &b = p[(k + 2) % 3];
      const V3 u{a[0] - o[0], a[1] - o[1], a[2] - o[2]}, v{b[0] - o[0], b[1] - o[1], b[2] - o[2]};
      const double lu = len(u), lv = len(v);
      const double angle = lu > 0 && lv > 0 ? std::acos(std::clamp(dot(u, v) / (lu * lv), -1.0, 1.0)) : 0;
      const std::uint32_t w = weld[m.indices[3 * f + std::size_t(k)]];
      g.deficit[w] -= angle;
      g.angle[f][std::size_t(k)] = angle;
      ++g.vfStart[std::size_t(w) + 1];
    }
  }
  for (std::size_t w = 0; w < g.welded; ++w) g.vfStart[w + 1] += g.vfStart[w];
  g.vf.resize(g.vfStart.back());
  {
    std::vector<std::uint32_t> fill(g.vfStart.begin(), g.vfStart.end() - 1);
    for (std::size_t f = 0; f < nf; ++f)
      for (int k = 0; k < 3; ++k) g.vf[fill[weld[m.indices[3 * f + std::size_t(k)]]]++] = std::uint32_t(f);
  }
  g.border.assign(g.welded, 0);
  g.flatness.assign(nf, 0);
  g.smooth = g.normal;
  std::vector<V3> vsum(g.welded);
  std::vector<double> varea(g.welded);
  for (int r = 0; r < rings; ++r) {
    std::fill(vsum.begin(), vsum.end(), V3{0, 0, 0});
    std::fill(varea.begin(), varea.end(), 0.0);
    for (std::size_t f = 0; f < nf; ++f)
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t w = weld[m.indices[3 * f + std::size_t(k)]];
        vsum[w] = add(vsum[w], weighted[f]);
        varea[w] += g.area[f];
      }
    for (std::size_t f = 0; f < nf; ++f) {
      V3 s{0, 0, 0};
      double a = 0;
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t w = weld[m.indices[3 * f + std::size_t(k)]];
        s = add(s, vsum[w]);
        a += varea[w];
      }
      if (r == 0) g.flatness[f] = a > 0 ? len(s) / a : 0;
      g.smooth[f] = unit(s);
    }
    for (std::size_t f = 0; f < nf; ++f) weighted[f] = mul(g.smooth[f], g.area[f]);
  }
  if (rings <= 0)
    for (std::size_t f = 0; f < nf; ++f) g.flatness[f] = 1;
  for (std::size_t f = 0; f < nf; ++f)
    for (int c = 0; c < 3; ++c)
      if (adj.empty() || adj[3 * f + std::size_t(c)] == kNone) {
        g.border[weld[m.indices[3 * f + std::size_t(c)]]] = 1;
        g.border[weld[m.indices[3 * f + std::size_t((c + 1) % 3)]]] = 1;
      }
  return g;
}

/// A chart while the segmentation builds it.
struct Region {
  std::vector<std::uint32_t> faces;
  std::vector<std::uint32_t> verts;  ///< welded vertex ids, sorted
  V3 nsum{0, 0, 0}, csum{0, 0, 0};   ///< area-weighted smoothed normals, centroids
  double area = 0;
  double curvature = 0;  ///< sum of the angle deficits of its interior vertices
  long edges = 0;  ///< distinct edges (faces' edges, interior ones once)
  bool alive = true;
};

}  // namespace

namespace {

/// What the steps of one segmentation share: the mesh, its welded vertices, the options and the
/// per-face geometry, with the angle bounds in radians.
struct SegmentContext {
  const Mesh& m;
  const std::vector<std::uint32_t>& weld;
  const std::vector<std::uint32_t>& adj;
  const SegmentOptions& o;
  const Geometry& G;
  double maxCone, maxCurv, maxBorder, cosCone, cosRaw, devScale;

  SegmentContext(const Mesh& mesh, const std::vector<std::uint32_t>& w, const std::vector<std::uint32_t>& a,
                 const SegmentOptions& options, const Geometry& g)
      : m(mesh), weld(w), adj(a), o(options), G(g),
        maxCone(options.maxConeDegrees * M_PI / 180.0), maxCurv(options.maxCurvatureDegrees * M_PI / 180.0),
        maxBorder(options.maxBorderAngleDegrees * M_PI / 180.0), cosCone(std::cos(options.coneDegrees * M_PI / 180.0)),
        cosRaw(std::cos(options.rawConeDegrees * M_PI / 180.0)), devScale(1.0 / std::max(1e-9, 1 - cosCone)) {}

  std::uint32_t vertOf(std::size_t f, int k) const { return weld[m.indices[3 * f + std::size_t(k % 3)]]; }
  /// Angle at welded vertex w of the faces of charts a and b.
  double fanAngle(std::uint32_t w, const std::vector<std::uint32_t>& chartOf, std::uint32_t a, std::uint32_t b) const {
    double sum = 0;
    for (std::uint32_t i = G.vfStart[w]; i < G.vfStart[std::size_t(w) + 1]; ++i) {
      const std::uint32_t f = G.vf[i];
      if (chartOf[f] != a && chartOf[f] != b) continue;
      for (int k = 0; k < 3; ++k)
        if (weld[m.indices[3 * std::size_t(f) + std::size_t(k)]] == w) sum += G.angle[f][std::size_t(k)];
    }
    return sum;
  }
  /// Whether welded vertex w is interior to the faces of charts a and b (all its faces in them).
  bool closes(std::uint32_t w, const std::vector<std::uint32_t>& chartOf, std::uint32_t a, std::uint32_t b) const {
    if (G.border[w]) return false;
    for (std::uint32_t i = G.vfStart[w]; i < G.vfStart[std::size_t(w) + 1]; ++i)
      if (chartOf[G.vf[i]] != a && chartOf[G.vf[i]] != b) return false;
    return true;
  }
};

/// Best-first region growing from the flattest seeds: every face gets a chart (chartOf).
void growRegions(const SegmentContext& sc, std::vector<std::uint32_t>& chartOf, std::vector<Region>& regions) {
  const Mesh& m = sc.m;
  const std::vector<std::uint32_t>& adj = sc.adj;
  const SegmentOptions& o = sc.o;
  const Geometry& G = sc.G;
  const double maxCone = sc.maxCone, maxCurv = sc.maxCurv, maxBorder = sc.maxBorder;
  const double cosCone = sc.cosCone, cosRaw = sc.cosRaw, devScale = sc.devScale;
  const std::size_t nf = m.triangleCount();
  auto vertOf = [&](std::size_t f, int k) { return sc.vertOf(f, k); };
  auto closes = [&](std::uint32_t w, const std::vector<std::uint32_t>& c, std::uint32_t a, std::uint32_t b) {
    return sc.closes(w, c, a, b);
  };
  // Seeds: flattest neighbourhood first (flatness in steps of 1/256), then larger, then lower id.
  std::vector<std::uint32_t> order(nf);
  std::iota(order.begin(), order.end(), 0u);
  auto flatKey = [&](std::uint32_t f) { return int(std::floor(G.flatness[f] * 256)); };
  std::stable_sort(order.begin(), order.end(), [&](std::uint32_t x, std::uint32_t y) {
    const int a = flatKey(x), b = flatKey(y);
    return a != b ? a > b : G.area[x] > G.area[y];
  });

  std::vector<std::uint32_t> vertStamp(G.welded, kNone);  // == chart id while the vertex is in it
  std::vector<double> vertAngle(G.welded, 0.0);            // with vertStamp: the chart's angle there
  struct Cand {
    double cost;
    std::uint32_t face;
    bool operator>(const Cand& b) const { return std::tie(cost, face) > std::tie(b.cost, b.face); }
  };
  for (std::uint32_t seed : order) {
    if (chartOf[seed] != kNone) continue;
    const auto id = std::uint32_t(regions.size());
    regions.emplace_back();
    Region& R = regions.back();
    auto addFace = [&](std::uint32_t f) {
      chartOf[f] = id;
      R.faces.push_back(f);
      R.nsum = add(R.nsum, mul(G.smooth[f], G.area[f]));
      R.csum = add(R.csum, mul(G.centroid[f], G.area[f]));
      R.area += G.area[f];
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t w = vertOf(f, k);
        vertAngle[w] = (vertStamp[w] == id ? vertAngle[w] : 0.0) + G.angle[f][std::size_t(k)];
        vertStamp[w] = id;
      }
    };
    addFace(seed);
    if (!(G.area[seed] > 0)) continue;  // a degenerate face: a chart of its own
    std::priority_queue<Cand, std::vector<Cand>, std::greater<Cand>> heap;
    // Cost of face f joining (lower first); sets `ok` when it is within both cones.
    auto cost = [&](std::uint32_t f, bool& ok) {
      const V3 N = unit(R.nsum);
      const double cs = dot(G.smooth[f], N), cr = dot(G.normal[f], N);
      ok = (cs >= cosCone || cr >= cosCone) && cr >= cosRaw;
      const V3 c = mul(R.csum, 1 / R.area);
      const double d = len({c[0] - G.centroid[f][0], c[1] - G.centroid[f][1], c[2] - G.centroid[f][2]}) /
                       std::sqrt(R.area / M_PI);
      double shared = 0, perim = 0;
      for (int e = 0; e < 3; ++e) {
        perim += G.edge[f][std::size_t(e)];
        const std::uint32_t g = adj[3 * std::size_t(f) + std::size_t(e)];
        if (g != kNone && chartOf[g] == id) shared += G.edge[f][std::size_t(e)];
      }
      const double s = perim > 0 ? shared / perim : 0;
      return (1 - cs) * devScale + o.compactness * d + o.seamWeight * (1 - 2 * s);
    };
    auto pushNeighbours = [&](std::uint32_t f) {
      for (int e = 0; e < 3; ++e) {
        const std::uint32_t g = adj[3 * std::size_t(f) + std::size_t(e)];
        if (g == kNone || chartOf[g] != kNone || !(G.area[g] > 0)) continue;
        bool ok = false;
        const double c = cost(g, ok);
        if (ok) heap.push({c, g});
      }
    };
    pushNeighbours(seed);
    while (!heap.empty() && (o.maxFaces == 0 || R.faces.size() < o.maxFaces)) {
      const Cand top = heap.top();
      heap.pop();
      const std::uint32_t f = top.face;
      if (chartOf[f] != kNone) continue;
      bool ok = false;
      const double now = cost(f, ok);
      if (!ok) continue;  // pushed again if another neighbour joins
      if (now > top.cost + 1e-9) {  // stale: the chart moved since it was queued
        heap.push({now, f});
        continue;
      }
      // Disc test over welded vertices: two shared edges fill a notch (their common vertex
      // leaves the boundary); one shared edge keeps a disc when the corner opposite it
      // (edge (c, c+1) -> corner c+2) is new.
      int shared = 0, sharedEdge = -1;
      for (int e = 0; e < 3; ++e) {
        const std::uint32_t g = adj[3 * std::size_t(f) + std::size_t(e)];
        if (g != kNone && chartOf[g] == id) {
          ++shared;
          sharedEdge = e;
        }
      }
      if (!(shared == 2 || (shared == 1 && vertStamp[vertOf(f, sharedEdge + 2)] != id))) continue;
      std::uint32_t inner = kNone;  // the vertex the face makes interior, if any
      if (shared == 2) {
        // The common vertex of the two shared edges becomes interior: its angle deficit (a cone
        // point of the flattening) must stay small, and the chart's total curvature too.
        int open = 0;
        for (int e = 0; e < 3; ++e) {
          const std::uint32_t g = adj[3 * std::size_t(f) + std::size_t(e)];
          if (!(g != kNone && chartOf[g] == id)) open = e;
        }
        const std::uint32_t v = vertOf(f, open + 2);
        chartOf[f] = id;  // tentatively, for the fan test
        const bool interior = closes(v, chartOf, id, id);
        chartOf[f] = kNone;
        if (interior) {
          const double d = G.deficit[v];
          if (std::abs(d) > maxCone || std::abs(R.curvature + d) > maxCurv) continue;
          inner = v;
        }
      }
      // A vertex left on the chart's border keeps its angles in the chart under maxBorder (a
      // conformal flattening keeps them: over 2 pi the chart would cover itself there).
      bool border = true;
      for (int k = 0; k < 3 && border; ++k) {
        const std::uint32_t w = vertOf(f, k);
        if (w == inner) continue;
        border = (vertStamp[w] == id ? vertAngle[w] : 0.0) + G.angle[f][std::size_t(k)] <= maxBorder;
      }
      if (!border) continue;
      if (inner != kNone) R.curvature += G.deficit[inner];
      addFace(f);
      pushNeighbours(f);
    }
  }
}

/// Per region: its sorted welded vertices and its number of distinct edges.
void regionTopology(const SegmentContext& sc, const std::vector<std::uint32_t>& chartOf, std::vector<Region>& regions) {
  const std::vector<std::uint32_t>& adj = sc.adj;
  auto vertOf = [&](std::size_t f, int k) { return sc.vertOf(f, k); };
  // Per region: sorted vertices, distinct edges.
  for (std::size_t r = 0; r < regions.size(); ++r) {
    Region& R = regions[r];
    long edges2 = 0;
    for (std::uint32_t f : R.faces)
      for (int e = 0; e < 3; ++e) {
        R.verts.push_back(vertOf(f, e));
        const std::uint32_t g = adj[3 * std::size_t(f) + std::size_t(e)];
        edges2 += (g != kNone && chartOf[g] == r) ? 1 : 2;
      }
    std::sort(R.verts.begin(), R.verts.end());
    R.verts.erase(std::unique(R.verts.begin(), R.verts.end()), R.verts.end());
    R.edges = edges2 / 2;
  }
}

/// Small regions merged into the neighbour they share the longest border with, where the union
/// stays a disc within the cones and the curvature budget.
void mergeSmallRegions(const SegmentContext& sc, std::vector<std::uint32_t>& chartOf, std::vector<Region>& regions) {
  const std::vector<std::uint32_t>& adj = sc.adj;
  const SegmentOptions& o = sc.o;
  const Geometry& G = sc.G;
  const double maxCone = sc.maxCone, maxCurv = sc.maxCurv, maxBorder = sc.maxBorder;
  const double cosCone = sc.cosCone, cosRaw = sc.cosRaw;
  auto closes = [&](std::uint32_t w, const std::vector<std::uint32_t>& c, std::uint32_t a, std::uint32_t b) {
    return sc.closes(w, c, a, b);
  };
  auto fanAngle = [&](std::uint32_t w, const std::vector<std::uint32_t>& c, std::uint32_t a, std::uint32_t b) {
    return sc.fanAngle(w, c, a, b);
  };
  // Merge small regions into the neighbour they share the longest border with.
  if (o.mergeBelowFaces > 0) {
    std::vector<std::uint32_t> byOrder(regions.size());
    std::iota(byOrder.begin(), byOrder.end(), 0u);
    for (int pass = 0; pass < 4; ++pass) {
      std::stable_sort(byOrder.begin(), byOrder.end(), [&](std::uint32_t a, std::uint32_t b) {
        return regions[a].faces.size() < regions[b].faces.size();
      });
      bool any = false;
      for (std::uint32_t gi : byOrder) {
        Region& Gr = regions[gi];
        if (!Gr.alive || Gr.faces.size() >= o.mergeBelowFaces) continue;
        bool degenerate = false;
        for (std::uint32_t f : Gr.faces) degenerate = degenerate || !(G.area[f] > 0);
        if (degenerate) continue;
        struct Nb {
          std::uint32_t id;
          long edges;
          double length;
        };
        std::vector<Nb> nbrs;
        for (std::uint32_t f : Gr.faces)
          for (int e = 0; e < 3; ++e) {
            const std::uint32_t g = adj[3 * std::size_t(f) + std::size_t(e)];
            if (g == kNone || chartOf[g] == gi || !(G.area[g] > 0)) continue;
            const std::uint32_t h = chartOf[g];
            auto it = std::find_if(nbrs.begin(), nbrs.end(), [&](const Nb& n) { return n.id == h; });
            if (it == nbrs.end()) nbrs.push_back({h, 1, G.edge[f][std::size_t(e)]});
            else {
              ++it->edges;
              it->length += G.edge[f][std::size_t(e)];
            }
          }
        std::stable_sort(nbrs.begin(), nbrs.end(), [](const Nb& a, const Nb& b) {
          return a.length != b.length ? a.length > b.length : a.id < b.id;
        });
        for (const Nb& nb : nbrs) {
          Region& H = regions[nb.id];
          const V3 N = unit(add(H.nsum, Gr.nsum));
          if (dot(unit(H.nsum), N) < cosCone) continue;
          bool ok = true;
          for (std::uint32_t f : Gr.faces)
            if ((dot(G.smooth[f], N) < cosCone && dot(G.normal[f], N) < cosCone) || dot(G.normal[f], N) < cosRaw) {
              ok = false;
              break;
            }
          if (!ok) continue;
          std::vector<std::uint32_t> verts;
          verts.reserve(H.verts.size() + Gr.verts.size());
          std::set_union(H.verts.begin(), H.verts.end(), Gr.verts.begin(), Gr.verts.end(), std::back_inserter(verts));
          const long V = long(verts.size()), E = H.edges + Gr.edges - nb.edges;
          const long F = long(H.faces.size() + Gr.faces.size());
          if (V - E + F != 1) continue;
          // Vertices the union makes interior: small deficits, small total curvature.
          double curv = H.curvature + Gr.curvature;
          std::vector<std::uint32_t> common;
          std::set_intersection(H.verts.begin(), H.verts.end(), Gr.verts.begin(), Gr.verts.end(), std::back_inserter(common));
          for (std::uint32_t w : common) {
            if (!ok) break;
            if (closes(w, chartOf, nb.id, gi)) {
              if (std::abs(G.deficit[w]) > maxCone) ok = false;
              curv += G.deficit[w];
            } else if (fanAngle(w, chartOf, nb.id, gi) > maxBorder) {
              ok = false;
            }
          }
          if (!ok || std::abs(curv) > maxCurv) continue;
          H.curvature = curv;
          for (std::uint32_t f : Gr.faces) chartOf[f] = nb.id;
          H.faces.insert(H.faces.end(), Gr.faces.begin(), Gr.faces.end());
          H.verts = std::move(verts);
          H.edges = E;
          H.nsum = add(H.nsum, Gr.nsum);
          H.csum = add(H.csum, Gr.csum);
          H.area += Gr.area;
          Gr = Region{};
          Gr.alive = false;
          any = true;
          break;
        }
      }
      if (!any) break;
    }
  }
}

}  // namespace

std::vector<std::uint32_t> growCharts(const Mesh& m, const std::vector<std::uint32_t>& weld,
                                      const std::vector<std::uint32_t>& adj, const SegmentOptions& o,
                                      std::uint32_t& count) {
  const std::size_t nf = m.triangleCount();
  const Geometry G = geometry(m, weld, adj, std::max(0, o.smoothRings));
  const SegmentContext sc(m, weld, adj, o, G);
  std::vector<std::uint32_t> chartOf(nf, kNone);
  std::vector<Region> regions;
  growRegions(sc, chartOf, regions);
  regionTopology(sc, chartOf, regions);
  mergeSmallRegions(sc, chartOf, regions);

  // Ids 0..count-1 in order of each chart's first face.
  std::vector<std::uint32_t> id(regions.size(), kNone);
  count = 0;
  for (std::size_t f = 0; f < nf; ++f) {
    std::uint32_t& i = id[chartOf[f]];
    if (i == kNone) i = count++;
    chartOf[f] = i;
  }
  return chartOf;
}

}  // namespace citylod::retex
