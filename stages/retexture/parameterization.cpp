// Step 2 of retexture(): parameterization of the charts, split on failure (steps.h).
//
//   for each chart   with reuseSourceUv and of one source chart: its source UVs (vertices
//                    projected onto that chart, UVs interpolated, uniform scale to the
//                    density) when clean; else LSCM;
//                    an LSCM map that fails the checks is retried with reweighted ARAP
//                    (lscm.h arap) from it;
//                    flipped / self-overlapping / over-stretched -> split (source charts,
//                    then halves along the longest axis, down to single triangles)
#include <algorithm>
#include <cmath>
#include <deque>
#include <map>
#include <numeric>
#include <unordered_map>

#include <tbb/parallel_for.h>

#include "stages/retexture/lscm.h"
#include "stages/retexture/steps.h"

namespace citylod::retex::steps {

namespace {

void buildLocal(const Mesh& m, const std::vector<std::uint32_t>& weld, Chart& c, std::vector<V3>& positions) {
  std::map<std::uint32_t, std::uint32_t> local;
  c.verts.clear();
  c.tris.clear();
  positions.clear();
  for (std::uint32_t f : c.faces) {
    std::array<std::uint32_t, 3> t{};
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t v = m.indices[3 * std::size_t(f) + std::size_t(k)];
      auto [it, inserted] = local.emplace(weld[v], std::uint32_t(c.verts.size()));
      if (inserted) {
        c.verts.push_back(weld[v]);
        positions.push_back(pos(m, v));
      }
      t[std::size_t(k)] = it->second;
    }
    c.tris.push_back(t);
  }
}

/// Whether a texel centre lies strictly inside two triangles of the chart, its UV (metres) times
/// `density` in texels; stops at the first such centre.
bool overlapsItself(const Chart& c, double density) {
  std::vector<V2> uv(c.uv.size());
  double lo[2] = {1e300, 1e300}, hi[2] = {-1e300, -1e300};
  for (std::size_t i = 0; i < uv.size(); ++i) {
    uv[i] = {c.uv[i][0] * density, c.uv[i][1] * density};
    for (int k = 0; k < 2; ++k) {
      lo[k] = std::min(lo[k], uv[i][std::size_t(k)]);
      hi[k] = std::max(hi[k], uv[i][std::size_t(k)]);
    }
  }
  const int x0 = int(std::floor(lo[0])), y0 = int(std::floor(lo[1]));
  const int W = int(std::ceil(hi[0])) - x0 + 1, H = int(std::ceil(hi[1])) - y0 + 1;
  if (double(W) * H > 64e6) return false;  // too large to check cheaply; stretch check still applies
  std::vector<std::uint8_t> cov(std::size_t(W) * std::size_t(H), 0);
  for (const auto& t : c.tris) {
    const V2 &a = uv[t[0]], &b = uv[t[1]], &d = uv[t[2]];
    const double area = (b[0] - a[0]) * (d[1] - a[1]) - (d[0] - a[0]) * (b[1] - a[1]);
    if (!(std::abs(area) > 0)) continue;
    const double s = area > 0 ? 1 : -1;
    const int bx0 = std::max(0, int(std::floor(std::min({a[0], b[0], d[0]}))) - x0);
    const int bx1 = std::min(W - 1, int(std::ceil(std::max({a[0], b[0], d[0]}))) - x0);
    const int by0 = std::max(0, int(std::floor(std::min({a[1], b[1], d[1]}))) - y0);
    const int by1 = std::min(H - 1, int(std::ceil(std::max({a[1], b[1], d[1]}))) - y0);
    for (int y = by0; y <= by1; ++y) {
      const double py = y0 + y + 0.5;
      // Each edge function's row term, then its column term per texel.
      const double r0 = (b[0] - a[0]) * (py - a[1]), r1 = (d[0] - b[0]) * (py - b[1]), r2 = (a[0] - d[0]) * (py - d[1]);
      std::uint8_t* row = &cov[std::size_t(y) * std::size_t(W)];
      for (int x = bx0; x <= bx1; ++x) {
        const double px = x0 + x + 0.5;
        const double e0 = s * (r0 - (b[1] - a[1]) * (px - a[0]));
        const double e1 = s * (r1 - (d[1] - b[1]) * (px - b[0]));
        const double e2 = s * (r2 - (a[1] - d[1]) * (px - d[0]));
        if (e0 > 0 && e1 > 0 && e2 > 0) {
          if (row[x]) return true;
          row[x] = 1;
        }
      }
    }
  }
  return false;
}

// Source-UV reuse for a chart of one source chart `src` (P: its chart-local positions).
// Each vertex: the closest point of the finer mesh among the faces of `src` within its bound
// (its distance to the whole finer surface plus its longest chart edge: a border vertex may
// lie up to one face beyond the source chart), then the source UV of that face's affine map
// at the vertex projected onto the face's plane (the interpolated UV on the face; a planar
// extension past the source chart's border). UVs in source-page texels, then one uniform
// scale per chart so that UV area = surface area (metres, as lscm() leaves them), mirrored
// when the source winds the other way. False when a vertex has no source point in bound or
// the chart spans no UV area; the caller checks flips, stretch and self-overlap.
bool reuseUv(const Finer& fi, Chart& c, const std::vector<V3>& P, std::uint32_t src) {
  const Mesh& finer = fi.mesh;
  const TextureSampler& sampler = fi.sampler;
  const std::size_t n = P.size();
  std::vector<double> reach(n, 0.0);
  for (const auto& t : c.tris)
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t a = t[std::size_t(k)], b = t[std::size_t((k + 1) % 3)];
      const double l = norm(sub(P[b], P[a]));
      reach[a] = std::max(reach[a], l);
      reach[b] = std::max(reach[b], l);
    }
  c.uv.assign(n, V2{0, 0});
  std::uint32_t page = kNoTexture;
  for (std::size_t v = 0; v < n; ++v) {
    const SurfaceHit all = fi.closest(P[v]);
    if (!all.found()) return false;
    const SurfaceHit h = fi.index.closestTagged(P[v], all.distance + reach[v], fi.sourceChart.data(), src);
    if (!h.found()) return false;
    const std::uint32_t t = finer.faceTexture.empty() ? kNoTexture : finer.faceTexture[h.face];
    if (t == kNoTexture || t >= sampler.images().size() || sampler.images()[t].empty()) return false;
    if (page == kNoTexture) page = t;
    if (page != t) return false;  // a source chart lies in one texture; guard anyway
    const auto* I = &finer.indices[3 * std::size_t(h.face)];
    const V3 a = pos(finer, I[0]), e1 = sub(pos(finer, I[1]), a), e2 = sub(pos(finer, I[2]), a), d = sub(P[v], a);
    const double m11 = dot(e1, e1), m12 = dot(e1, e2), m22 = dot(e2, e2), det = m11 * m22 - m12 * m12;
    double l1 = h.b1, l2 = h.b2;  // degenerate face: the closest point itself
    if (det > 1e-12 * m11 * m22) {
      const double r1 = dot(d, e1), r2 = dot(d, e2);
      l1 = (m22 * r1 - m12 * r2) / det;
      l2 = (m11 * r2 - m12 * r1) / det;
    }
    const float* ua = &finer.uvs[2 * std::size_t(I[0])];
    const float* ub = &finer.uvs[2 * std::size_t(I[1])];
    const float* uc = &finer.uvs[2 * std::size_t(I[2])];
    const double W = sampler.images()[t].cols, H = sampler.images()[t].rows, l0 = 1 - l1 - l2;
    c.uv[v] = {W * (l0 * ua[0] + l1 * ub[0] + l2 * uc[0]), H * (l0 * ua[1] + l1 * ub[1] + l2 * uc[1])};
  }
  double a3 = 0, au = 0;  // surface area, signed UV area (source texels)
  for (const auto& t : c.tris) {
    a3 += 0.5 * norm(cross(sub(P[t[1]], P[t[0]]), sub(P[t[2]], P[t[0]])));
    const V2 &p = c.uv[t[0]], &q = c.uv[t[1]], &w = c.uv[t[2]];
    au += 0.5 * ((q[0] - p[0]) * (w[1] - p[1]) - (w[0] - p[0]) * (q[1] - p[1]));
  }
  if (!(a3 > 0) || !(std::abs(au) > 0) || !std::isfinite(au)) return false;
  c.sourceUv = c.uv;
  c.sourceChart = src;
  c.sourceTexture = page;
  const double s = std::sqrt(a3 / std::abs(au)), sy = au < 0 ? -s : s;  // metres per source texel
  for (auto& p : c.uv) p = {p[0] * s, p[1] * sy};
  return true;
}

/// The checks every parameterization must pass (c.uv in metres, area-normalized; P: the chart's
/// local positions): no flip, stretch within the bound, no texel centre covered twice at
/// `density`. On a flip or stretch, Chart::failedFaces lists where.
bool passesChecks(const std::vector<V3>& P, Chart& c, double density, double maxStretch) {
  const auto q = retex::paramQuality(P, c.tris, c.uv, maxStretch);
  if (q.flipped != 0 || !(q.maxStretch <= maxStretch)) {
    c.failedFaces.clear();
    for (std::uint32_t t : q.bad) c.failedFaces.push_back(c.faces[t]);
    return false;
  }
  return c.faces.size() == 1 || !overlapsItself(c, density);
}

/// One chart's parameterization attempt: reuse (when asked and the chart is of one source
/// chart), else LSCM, each kept only when it passes the checks; a degenerate single triangle
/// is kept with zero area. Returns whether it was accepted; `rejected`: a reuse attempt failed.
bool parameterizeChart(const Mesh& S, const Finer& finer, const ChartsResult& cr, Chart& c, double density,
                       double maxStretch, const RetextureOptions& options, bool& rejected) {
  const auto& vote = cr.vote;
  std::vector<V3> P;
  buildLocal(S, cr.weld, c, P);
  auto clean = [&] { return passesChecks(P, c, density, maxStretch); };

  bool ok = false;
  c.reused = false;
  c.failedFaces.clear();
  if (options.reuseSourceUv) {
    const std::uint32_t src = vote[c.faces[0]];
    bool single = src != kNoTexture;
    for (std::uint32_t f : c.faces) single = single && vote[f] == src;
    if (single) {
      ok = c.reused = reuseUv(finer, c, P, src) && clean();
      rejected = !ok;
    }
  }
  if (!ok) {
    c.sourceUv.clear();
    c.failedFaces.clear();  // the reuse attempt's, if any
    const bool solved = retex::lscm(P, c.tris, c.uv);
    ok = solved && clean();
    // LSCM keeps angles, not areas: on a bumpy chart its scale drifts past the stretch bound
    // (or folds a triangle). ARAP from the LSCM start spreads that; kept when it passes.
    const int arapIt = options.segment.arapIterations;
    if (!ok && solved && c.tris.size() > 1 && arapIt > 0) {
      std::vector<V2> conformal = c.uv;
      const std::vector<std::uint32_t> failed = c.failedFaces;
      if (retex::arap(P, c.tris, c.uv, arapIt, maxStretch < 1e300 ? maxStretch : 0, options.segment.arapPasses) && clean()) {
        ok = true;
      } else {
        c.uv = std::move(conformal);
        if (c.failedFaces.empty()) c.failedFaces = failed;
      }
    }
  }
  if (!ok && c.faces.size() == 1) {  // a degenerate single triangle: keep it, zero area
    c.uv.assign(3, V2{0, 0});
    const auto& t = c.tris[0];
    const double l = norm(sub(P[t[1]], P[t[0]]));
    c.uv[t[1]] = {l, 0};
    c.uv[t[2]] = {0, 1e-6};
    ok = true;
  }
  return ok;
}

/// Splits a chart that failed: by initial (source) chart if merged, else in two halves along
/// the longest axis; each part may fall apart into several edge-connected pieces, which are
/// appended to `queue`.
void splitChart(const Mesh& S, const ChartsResult& cr, const Chart& c, std::deque<Chart>& queue) {
  const auto& initialId = cr.initialId;
  const auto& adj = cr.adjacency;
  std::map<std::uint32_t, std::vector<std::uint32_t>> parts;
  if (c.merged) {
    for (std::uint32_t f : c.faces) parts[initialId[f]].push_back(f);
  }
  if (parts.size() < 2) {
    parts.clear();
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    std::vector<V3> cen(c.faces.size());
    for (std::size_t k = 0; k < c.faces.size(); ++k) {
      const auto* I = &S.indices[3 * std::size_t(c.faces[k])];
      const V3 a = pos(S, I[0]), b = pos(S, I[1]), d = pos(S, I[2]);
      for (int j = 0; j < 3; ++j) {
        cen[k][std::size_t(j)] = (a[std::size_t(j)] + b[std::size_t(j)] + d[std::size_t(j)]) / 3;
        lo[j] = std::min(lo[j], cen[k][std::size_t(j)]);
        hi[j] = std::max(hi[j], cen[k][std::size_t(j)]);
      }
    }
    int axis = 0;
    for (int j = 1; j < 3; ++j)
      if (hi[j] - lo[j] > hi[axis] - lo[axis]) axis = j;
    std::vector<double> vals;
    for (const auto& p : cen) vals.push_back(p[std::size_t(axis)]);
    std::nth_element(vals.begin(), vals.begin() + std::ptrdiff_t(vals.size() / 2), vals.end());
    const double mid = vals[vals.size() / 2];
    for (std::size_t k = 0; k < c.faces.size(); ++k)
      parts[cen[k][std::size_t(axis)] < mid ? 0u : 1u].push_back(c.faces[k]);
    if (parts.size() < 2) {  // all centroids equal: split by index
      parts.clear();
      for (std::size_t k = 0; k < c.faces.size(); ++k) parts[k < c.faces.size() / 2 ? 0u : 1u].push_back(c.faces[k]);
    }
  }
  // Each part may fall apart into several edge-connected pieces.
  for (auto& [key, faces] : parts) {
    std::unordered_map<std::uint32_t, std::uint32_t> in;
    for (std::size_t k = 0; k < faces.size(); ++k) in[faces[k]] = std::uint32_t(k);
    DSU d(faces.size());
    for (std::size_t k = 0; k < faces.size(); ++k)
      for (int e = 0; e < 3; ++e) {
        const std::uint32_t o = adj[3 * std::size_t(faces[k]) + std::size_t(e)];
        auto it = o == kNoTexture ? in.end() : in.find(o);
        if (it != in.end()) d.unite(std::uint32_t(k), it->second);
      }
    std::map<std::uint32_t, Chart> pieces;
    for (std::size_t k = 0; k < faces.size(); ++k) pieces[d.find(std::uint32_t(k))].faces.push_back(faces[k]);
    for (auto& [root, piece] : pieces) queue.push_back(std::move(piece));
  }
}

/// Splits a grown chart that failed (lod.charts: grow) where its map failed: a chart that is not
/// edge-connected falls apart into its pieces; one or two failed faces (flipped or stretched
/// over the bound, Chart::failedFaces) are peeled off as charts of their own when the rest stays
/// one edge-connected disc; otherwise the chart is cut in the two graph Voronoi cells
/// (breadth-first over face adjacency) of its first failed face (or, when it failed on overlap,
/// an end of its diameter) and the face farthest from it, both edge-connected. Both parts keep
/// most of the chart's faces together, where halves along an axis cut a folded chart into crumbs.
void bisectChart(const Mesh& S, const ChartsResult& cr, const Chart& c, std::deque<Chart>& queue) {
  const auto& adj = cr.adjacency;
  const std::size_t n = c.faces.size();
  std::unordered_map<std::uint32_t, std::uint32_t> in;
  for (std::size_t k = 0; k < n; ++k) in[c.faces[k]] = std::uint32_t(k);
  auto neighbours = [&](std::uint32_t k, auto&& fn) {
    for (int e = 0; e < 3; ++e) {
      const std::uint32_t o = adj[3 * std::size_t(c.faces[k]) + std::size_t(e)];
      auto it = o == kNoTexture ? in.end() : in.find(o);
      if (it != in.end()) fn(it->second);
    }
  };
  // Breadth-first labels from `seeds` (label = index in seeds); returns the last face reached.
  auto bfs = [&](const std::vector<std::uint32_t>& seeds, std::vector<std::uint32_t>& label) {
    label.assign(n, kNoTexture);
    std::deque<std::uint32_t> q;
    for (std::size_t i = 0; i < seeds.size(); ++i) {
      label[seeds[i]] = std::uint32_t(i);
      q.push_back(seeds[i]);
    }
    std::uint32_t last = seeds.back();
    while (!q.empty()) {
      const std::uint32_t k = q.front();
      q.pop_front();
      last = k;
      neighbours(k, [&](std::uint32_t j) {
        if (label[j] == kNoTexture) {
          label[j] = label[k];
          q.push_back(j);
        }
      });
    }
    return last;
  };
  std::vector<std::uint32_t> label;
  const std::uint32_t a0 = bfs({0}, label);
  bool connected = true;
  for (std::uint32_t l : label) connected = connected && l != kNoTexture;
  if (!connected) {  // pieces: components in order of their first face
    std::vector<std::uint32_t> comp(n, kNoTexture);
    std::uint32_t count = 0;
    for (std::uint32_t k = 0; k < n; ++k) {
      if (comp[k] != kNoTexture) continue;
      std::vector<std::uint32_t> l;
      bfs({k}, l);
      for (std::uint32_t j = 0; j < n; ++j)
        if (l[j] != kNoTexture) comp[j] = count;
      ++count;
    }
    std::vector<Chart> parts(count);
    for (std::uint32_t k = 0; k < n; ++k) parts[comp[k]].faces.push_back(c.faces[k]);
    for (auto& p : parts) queue.push_back(std::move(p));
    return;
  }
  // A few faces where the map failed: peel them off when the rest stays one disc (V - E + F =
  // 1, edge-connected), they become charts of their own.
  if (!c.failedFaces.empty() && c.failedFaces.size() <= 2 && n > 4 * c.failedFaces.size()) {
    std::unordered_map<std::uint32_t, std::uint32_t> rest;
    std::vector<std::uint32_t> keep;
    for (std::uint32_t f : c.faces)
      if (std::find(c.failedFaces.begin(), c.failedFaces.end(), f) == c.failedFaces.end()) {
        rest[f] = std::uint32_t(keep.size());
        keep.push_back(f);
      }
    std::vector<std::uint32_t> vs;
    long edges2 = 0;
    DSU d(keep.size());
    for (std::size_t k = 0; k < keep.size(); ++k)
      for (int e = 0; e < 3; ++e) {
        vs.push_back(cr.weld[S.indices[3 * std::size_t(keep[k]) + std::size_t(e)]]);
        const std::uint32_t o = adj[3 * std::size_t(keep[k]) + std::size_t(e)];
        auto it = o == kNoTexture ? rest.end() : rest.find(o);
        edges2 += it != rest.end() ? 1 : 2;
        if (it != rest.end()) d.unite(std::uint32_t(k), it->second);
      }
    std::sort(vs.begin(), vs.end());
    const long V = long(std::unique(vs.begin(), vs.end()) - vs.begin());
    bool one = true;
    for (std::size_t k = 0; k < keep.size(); ++k) one = one && d.find(std::uint32_t(k)) == 0;
    if (one && V - edges2 / 2 + long(keep.size()) == 1) {
      Chart r;
      r.faces = std::move(keep);
      queue.push_back(std::move(r));
      for (std::uint32_t f : c.failedFaces) {
        Chart p;
        p.faces = {f};
        queue.push_back(std::move(p));
      }
      return;
    }
  }
  // Otherwise in two: around the first failed face (else an end of the diameter) and the face
  // farthest from it.
  std::uint32_t a = a0;
  if (!c.failedFaces.empty()) a = in[c.failedFaces[0]];
  const std::uint32_t b = bfs({a}, label);
  bfs({a, b}, label);
  Chart parts[2];
  for (std::uint32_t k = 0; k < n; ++k) parts[label[k]].faces.push_back(c.faces[k]);
  if (parts[0].faces.empty() || parts[1].faces.empty()) {  // a single face cannot fail twice; guard anyway
    parts[0].faces.assign(c.faces.begin(), c.faces.begin() + std::ptrdiff_t(n / 2));
    parts[1].faces.assign(c.faces.begin() + std::ptrdiff_t(n / 2), c.faces.end());
  }
  for (auto& p : parts) queue.push_back(std::move(p));
}

/// isDisc's terms of one chart: welded vertices, half-edges (1 for one into the chart, 2 for
/// one out of it), edge-connected, faces sorted (isDisc's premise).
struct DiscStats {
  long verts = 0;
  long edges2 = 0;
  bool connected = false;
  bool sorted = false;
};

DiscStats discStats(const Mesh& S, const ChartsResult& cr, const std::vector<std::uint32_t>& faces) {
  DiscStats d;
  d.sorted = std::is_sorted(faces.begin(), faces.end());
  const auto& adj = cr.adjacency;
  DSU dsu(faces.size());
  std::vector<std::uint32_t> vs;
  vs.reserve(3 * faces.size());
  for (std::size_t k = 0; k < faces.size(); ++k)
    for (int e = 0; e < 3; ++e) {
      vs.push_back(cr.weld[S.indices[3 * std::size_t(faces[k]) + std::size_t(e)]]);
      const std::uint32_t o = adj[3 * std::size_t(faces[k]) + std::size_t(e)];
      auto it = o == kNoTexture ? faces.end() : std::lower_bound(faces.begin(), faces.end(), o);
      if (it != faces.end() && *it == o) {
        ++d.edges2;
        dsu.unite(std::uint32_t(k), std::uint32_t(it - faces.begin()));
      } else {
        d.edges2 += 2;
      }
    }
  std::sort(vs.begin(), vs.end());
  d.verts = long(std::unique(vs.begin(), vs.end()) - vs.begin());
  d.connected = true;
  for (std::size_t k = 0; k < faces.size(); ++k) d.connected = d.connected && dsu.find(std::uint32_t(k)) == 0;
  return d;
}

/// Whether `faces` (sorted) form one edge-connected disc over welded vertices (V - E + F = 1).
bool isDisc(const Mesh& S, const ChartsResult& cr, const std::vector<std::uint32_t>& faces) {
  const DiscStats d = discStats(S, cr, faces);
  return d.connected && d.verts - d.edges2 / 2 + long(faces.size()) == 1;
}

/// The faces around each welded vertex (CSR: faces of vertex v at [start[v], start[v + 1])).
struct VertexFaces {
  std::vector<std::uint32_t> start, faces;
  VertexFaces(const Mesh& S, const std::vector<std::uint32_t>& weld) {
    std::uint32_t n = 0;
    for (std::uint32_t v : S.indices) n = std::max(n, weld[v] + 1);
    start.assign(std::size_t(n) + 1, 0);
    for (std::uint32_t v : S.indices) ++start[weld[v] + 1];
    for (std::size_t v = 0; v < n; ++v) start[v + 1] += start[v];
    faces.resize(S.indices.size());
    std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
    for (std::size_t i = 0; i < S.indices.size(); ++i) faces[fill[weld[S.indices[i]]]++] = std::uint32_t(i / 3);
  }
};

/// isDisc of the union of charts ia and ib (the faces of both) from their terms, without
/// building it: V - E + F of the union = each one's less the vertices they share, its half-edges
/// those of both less the ones between them (face adjacency is symmetric: as many of b's
/// half-edges lead into a as a's into b); edge-connected when both are and an edge joins them.
/// The same answer as isDisc of the merged faces; where a chart is not edge-connected (or its
/// faces unsorted), isDisc decides.
bool unionIsDisc(const Mesh& S, const ChartsResult& cr, const VertexFaces& vf, const std::vector<std::uint32_t>& owner,
                 const std::vector<Chart>& charts, const std::vector<DiscStats>& stats, std::uint32_t ia,
                 std::uint32_t ib) {
  const DiscStats &a = stats[ia], &b = stats[ib];
  const auto &facesA = charts[ia].faces, &facesB = charts[ib].faces;
  if (!a.connected || !b.connected || !a.sorted || !b.sorted) {
    std::vector<std::uint32_t> u;
    u.reserve(facesA.size() + facesB.size());
    std::merge(facesA.begin(), facesA.end(), facesB.begin(), facesB.end(), std::back_inserter(u));
    return isDisc(S, cr, u);
  }
  // Walk the smaller chart: its half-edges into the other, its vertices on a face of the other.
  const bool aSmall = facesA.size() <= facesB.size();
  const auto& small = aSmall ? facesA : facesB;
  const std::uint32_t other = aSmall ? ib : ia;
  long between = 0;
  std::vector<std::uint32_t> vs;
  vs.reserve(3 * small.size());
  for (std::uint32_t f : small)
    for (int e = 0; e < 3; ++e) {
      const std::uint32_t o = cr.adjacency[3 * std::size_t(f) + std::size_t(e)];
      between += o != kNoTexture && owner[o] == other ? 1 : 0;
      vs.push_back(cr.weld[S.indices[3 * std::size_t(f) + std::size_t(e)]]);
    }
  if (between == 0) return false;
  std::sort(vs.begin(), vs.end());
  vs.erase(std::unique(vs.begin(), vs.end()), vs.end());
  long shared = 0;
  for (std::uint32_t v : vs)
    for (std::uint32_t k = vf.start[v]; k < vf.start[v + 1]; ++k)
      if (owner[vf.faces[k]] == other) {
        ++shared;
        break;
      }
  const long V = a.verts + b.verts - shared;
  const long edges2 = a.edges2 + b.edges2 - 2 * between;
  return V - edges2 / 2 + long(facesA.size() + facesB.size()) == 1;
}

/// A verified merge across one edge, where the union is no disc over welded vertices or its map
/// failed: chart `b`'s accepted map placed by the similarity that lays one of its edges shared with
/// `a` onto a's UVs of that edge (orientation kept: b unfolds on the other side of the edge), every
/// other vertex b shares with a duplicated (a seam inside the union: Chart::cut). A fin folded back
/// over its neighbour, or one of two coincident triangles of opposite winding (a double layer: a
/// closed two-face surface, no disc), joins its neighbour this way without a flip. The shared edges
/// are tried longest first (at most three); the union, area-normalized, must pass the same checks.
bool hingeMap(const Mesh& S, const ChartsResult& cr, const std::vector<std::uint32_t>& owner,
              const std::vector<Chart>& charts, std::uint32_t ia, std::uint32_t ib, Chart& u, double density,
              double maxStretch) {
  const Chart &a = charts[ia], &b = charts[ib];
  auto indexOf = [](const std::vector<std::uint32_t>& faces, std::uint32_t f) {
    const auto it = std::find(faces.begin(), faces.end(), f);
    return it == faces.end() ? kNoTexture : std::uint32_t(it - faces.begin());
  };
  struct Hinge {
    double length;
    std::uint32_t bp, bq, ap, aq;  // chart-local ends in b and in a
  };
  std::vector<Hinge> hinges;
  for (std::size_t kb = 0; kb < b.faces.size(); ++kb)
    for (int e = 0; e < 3; ++e) {
      const std::uint32_t f = b.faces[kb], o = cr.adjacency[3 * std::size_t(f) + std::size_t(e)];
      if (o == kNoTexture || owner[o] != ia) continue;
      const std::uint32_t ka = indexOf(a.faces, o);
      if (ka == kNoTexture) continue;
      const std::uint32_t vp = S.indices[3 * std::size_t(f) + std::size_t(e)];
      const std::uint32_t vq = S.indices[3 * std::size_t(f) + std::size_t((e + 1) % 3)];
      Hinge h{norm(sub(pos(S, vq), pos(S, vp))), b.tris[kb][std::size_t(e)], b.tris[kb][std::size_t((e + 1) % 3)],
              kNoTexture, kNoTexture};
      for (int j = 0; j < 3; ++j) {
        const std::uint32_t w = cr.weld[S.indices[3 * std::size_t(o) + std::size_t(j)]];
        if (w == cr.weld[vp]) h.ap = a.tris[ka][std::size_t(j)];
        if (w == cr.weld[vq]) h.aq = a.tris[ka][std::size_t(j)];
      }
      if (h.ap != kNoTexture && h.aq != kNoTexture && h.ap != h.aq && h.length > 0) hinges.push_back(h);
    }
  std::stable_sort(hinges.begin(), hinges.end(), [](const Hinge& x, const Hinge& y) { return x.length > y.length; });
  if (hinges.size() > 3) hinges.resize(3);
  // The union's faces in order, each with its chart and index there.
  std::vector<std::array<std::uint32_t, 3>> order;  // face, 0 = a / 1 = b, index
  for (std::size_t k = 0; k < a.faces.size(); ++k) order.push_back({a.faces[k], 0, std::uint32_t(k)});
  for (std::size_t k = 0; k < b.faces.size(); ++k) order.push_back({b.faces[k], 1, std::uint32_t(k)});
  std::sort(order.begin(), order.end());
  for (const Hinge& h : hinges) {
    const double bx = b.uv[h.bq][0] - b.uv[h.bp][0], by = b.uv[h.bq][1] - b.uv[h.bp][1];
    const double ax = a.uv[h.aq][0] - a.uv[h.ap][0], ay = a.uv[h.aq][1] - a.uv[h.ap][1];
    const double l2 = bx * bx + by * by;
    if (!(l2 > 0)) continue;
    const double cr0 = (ax * bx + ay * by) / l2, ci0 = (ay * bx - ax * by) / l2;  // (a edge) / (b edge), complex
    u.verts = a.verts;
    u.uv = a.uv;
    std::vector<std::uint32_t> local(b.verts.size(), kNoTexture);
    local[h.bp] = h.ap;
    local[h.bq] = h.aq;
    for (std::size_t v = 0; v < b.verts.size(); ++v) {
      if (local[v] != kNoTexture) continue;
      local[v] = std::uint32_t(u.verts.size());
      u.verts.push_back(b.verts[v]);
      const double x = b.uv[v][0] - b.uv[h.bp][0], y = b.uv[v][1] - b.uv[h.bp][1];
      u.uv.push_back({a.uv[h.ap][0] + cr0 * x - ci0 * y, a.uv[h.ap][1] + ci0 * x + cr0 * y});
    }
    u.faces.clear();
    u.tris.clear();
    for (const auto& [f, from, k] : order) {
      u.faces.push_back(f);
      if (from == 0) {
        u.tris.push_back(a.tris[k]);
      } else {
        const auto& t = b.tris[k];
        u.tris.push_back({local[t[0]], local[t[1]], local[t[2]]});
      }
    }
    std::vector<V3> P(u.verts.size());
    for (std::size_t k = 0; k < u.faces.size(); ++k)
      for (int j = 0; j < 3; ++j) P[u.tris[k][std::size_t(j)]] = pos(S, S.indices[3 * std::size_t(u.faces[k]) + std::size_t(j)]);
    u.cut = true;
    u.reused = false;
    u.sourceUv.clear();
    const bool ok = retex::normalizeMap(P, u.tris, u.uv) && passesChecks(P, u, density, maxStretch);
    u.failedFaces.clear();
    if (ok) return true;
  }
  return false;
}

/// lod.charts grow, after every chart passed: charts under segment.verifiedMergeBelowFaces faces
/// merge into the edge neighbour they share the most edges with where the union is a disc and
/// its map passes the same checks (xatlas' verified merge). In rounds (at most
/// segment.verifiedMergeRounds): smallest first, each chart in at most one pair a round, the
/// pairs parameterized in parallel and applied in order; a pair that failed is not tried again
/// (the next round takes the chart's next neighbour); deterministic. With segment.hingeMerges a
/// pair whose union is no disc (or whose union map fails) is hinged across one edge instead
/// (hingeMap); a cut chart merges on by hinges only.
void mergeVerified(const Mesh& S, const Finer& finer, const ChartsResult& cr, std::vector<Chart>& charts,
                   double density, double maxStretch, const RetextureOptions& options) {
  const std::uint32_t below = options.segment.verifiedMergeBelowFaces;
  if (below == 0) return;
  const int rounds = options.segment.verifiedMergeRounds;
  const auto& adj = cr.adjacency;
  std::vector<std::uint32_t> owner(S.triangleCount(), kNoTexture);
  // Stable chart identities (a merged chart gets a new one) and the pairs that failed.
  std::vector<std::uint64_t> uid(charts.size());
  std::iota(uid.begin(), uid.end(), std::uint64_t(0));
  std::uint64_t nextUid = charts.size();
  std::vector<std::pair<std::uint64_t, std::uint64_t>> failedPairs;  // sorted
  // Each chart's disc terms (kept along with the charts: a merged chart's computed anew).
  const VertexFaces vf(S, cr.weld);
  std::vector<DiscStats> stats(charts.size());
  tbb::parallel_for(std::size_t(0), charts.size(), [&](std::size_t i) { stats[i] = discStats(S, cr, charts[i].faces); });
  auto pairKey = [](std::uint64_t a, std::uint64_t b) { return std::make_pair(std::min(a, b), std::max(a, b)); };
  for (int round = 0; round < rounds; ++round) {
    std::vector<V3> normal(charts.size(), V3{0, 0, 0});  // unit area-weighted mean normal
    for (std::size_t i = 0; i < charts.size(); ++i) {
      for (std::uint32_t f : charts[i].faces) {
        owner[f] = std::uint32_t(i);
        const auto* I = &S.indices[3 * std::size_t(f)];
        const V3 a = pos(S, I[0]);
        const V3 n = cross(sub(pos(S, I[1]), a), sub(pos(S, I[2]), a));
        normal[i] = {normal[i][0] + n[0], normal[i][1] + n[1], normal[i][2] + n[2]};
      }
      const double l = norm(normal[i]);
      if (l > 0) normal[i] = {normal[i][0] / l, normal[i][1] / l, normal[i][2] / l};
    }
    std::vector<std::uint32_t> order(charts.size());
    std::iota(order.begin(), order.end(), 0u);
    std::stable_sort(order.begin(), order.end(),
                     [&](std::uint32_t a, std::uint32_t b) { return charts[a].faces.size() < charts[b].faces.size(); });
    std::vector<std::uint8_t> claimed(charts.size(), 0);
    std::vector<std::pair<std::uint32_t, std::uint32_t>> pairs;  // small, neighbour
    std::vector<std::uint8_t> disc;                              // the pair's union is a disc
    for (std::uint32_t i : order) {
      if (charts[i].faces.size() >= below) break;
      if (claimed[i]) continue;
      std::vector<std::pair<std::uint32_t, std::uint32_t>> nbrs;  // chart, shared edges
      for (std::uint32_t f : charts[i].faces)
        for (int e = 0; e < 3; ++e) {
          const std::uint32_t o = adj[3 * std::size_t(f) + std::size_t(e)];
          if (o == kNoTexture || owner[o] == i || claimed[owner[o]]) continue;
          auto it = std::find_if(nbrs.begin(), nbrs.end(), [&](const auto& p) { return p.first == owner[o]; });
          if (it == nbrs.end()) nbrs.push_back({owner[o], 1});
          else ++it->second;
        }
      nbrs.erase(std::remove_if(nbrs.begin(), nbrs.end(),
                                [&](const auto& p) {
                                  return std::binary_search(failedPairs.begin(), failedPairs.end(),
                                                            pairKey(uid[i], uid[p.first]));
                                }),
                 nbrs.end());
      if (nbrs.empty()) continue;
      // Most shared edges first, weighted by how well the two charts' mean normals agree (a
      // union across a crease folds, and folds more than it bends: less likely to map).
      std::vector<double> score(nbrs.size());
      for (std::size_t k = 0; k < nbrs.size(); ++k)
        score[k] = double(nbrs[k].second) * (1 + std::max(0.0, dot(normal[i], normal[nbrs[k].first])));
      std::vector<std::size_t> rank(nbrs.size());
      std::iota(rank.begin(), rank.end(), std::size_t(0));
      std::stable_sort(rank.begin(), rank.end(), [&](std::size_t a, std::size_t b) {
        return score[a] != score[b] ? score[a] > score[b] : nbrs[a].first < nbrs[b].first;
      });
      // The first neighbour whose union with the chart is a disc over welded vertices (an annulus
      // cannot map); with segment.hingeMerges the first neighbour: mapped whole where the union is
      // a disc, else (or when that fails) hinged across one edge.
      for (std::size_t k : rank) {
        const std::uint32_t j = nbrs[k].first;
        const bool d = !charts[i].cut && !charts[j].cut && unionIsDisc(S, cr, vf, owner, charts, stats, i, j);
        if (!d && !options.segment.hingeMerges) {
          failedPairs.insert(std::upper_bound(failedPairs.begin(), failedPairs.end(), pairKey(uid[i], uid[j])),
                             pairKey(uid[i], uid[j]));
          continue;
        }
        claimed[i] = claimed[j] = 1;
        pairs.push_back({i, j});
        disc.push_back(d ? 1 : 0);
        break;
      }
    }
    if (pairs.empty()) break;
    std::vector<Chart> unions(pairs.size());
    std::vector<std::uint8_t> good(pairs.size(), 0);
    tbb::parallel_for(std::size_t(0), pairs.size(), [&](std::size_t k) {
      Chart& u = unions[k];
      const auto& a = charts[pairs[k].first].faces;
      const auto& b = charts[pairs[k].second].faces;
      u.faces.reserve(a.size() + b.size());
      std::merge(a.begin(), a.end(), b.begin(), b.end(), std::back_inserter(u.faces));  // a disc where disc[k]
      bool rej = false;
      if (disc[k]) good[k] = parameterizeChart(S, finer, cr, u, density, maxStretch, options, rej) ? 1 : 0;
      if (!good[k] && options.segment.hingeMerges) {  // the smaller chart hinged onto the larger one
        const bool firstBig = a.size() >= b.size();
        good[k] = hingeMap(S, cr, owner, charts, firstBig ? pairs[k].first : pairs[k].second,
                           firstBig ? pairs[k].second : pairs[k].first, u, density, maxStretch)
                      ? 1
                      : 0;
      }
    });
    for (std::size_t k = 0; k < pairs.size(); ++k) {
      if (!good[k]) {
        failedPairs.push_back(pairKey(uid[pairs[k].first], uid[pairs[k].second]));
        continue;
      }
      charts[pairs[k].second] = std::move(unions[k]);
      uid[pairs[k].second] = nextUid++;
      charts[pairs[k].first].faces.clear();
    }
    tbb::parallel_for(std::size_t(0), pairs.size(), [&](std::size_t k) {
      if (good[k] && !charts[pairs[k].second].cut) stats[pairs[k].second] = discStats(S, cr, charts[pairs[k].second].faces);
    });
    std::sort(failedPairs.begin(), failedPairs.end());
    std::size_t w = 0;
    for (std::size_t i = 0; i < charts.size(); ++i) {
      if (charts[i].faces.empty()) continue;
      if (w != i) {
        charts[w] = std::move(charts[i]);
        uid[w] = uid[i];
        stats[w] = stats[i];
      }
      ++w;
    }
    charts.resize(w);
    uid.resize(w);
    stats.resize(w);
  }
}

}  // namespace

ParamResult parameterizeCharts(const Mesh& simplified, const Finer& finer, const ChartsResult& cr,
                               std::vector<Chart> initial, double density, const RetextureOptions& options) {
  ParamResult r;
  std::deque<Chart> queue(std::make_move_iterator(initial.begin()), std::make_move_iterator(initial.end()));
  initial = {};
  std::vector<Chart>& charts = r.charts;
  const double maxStretch = options.maxChartDistortion > 1 ? options.maxChartDistortion : 1e300;
  while (!queue.empty()) {
    // Parameterize a batch in parallel, then split the failures serially (deterministic).
    std::vector<Chart> batch(std::make_move_iterator(queue.begin()), std::make_move_iterator(queue.end()));
    queue.clear();
    std::vector<std::uint8_t> good(batch.size(), 0), rejected(batch.size(), 0);
    tbb::parallel_for(std::size_t(0), batch.size(), [&](std::size_t i) {
      bool rej = false;
      good[i] = parameterizeChart(simplified, finer, cr, batch[i], density, maxStretch, options, rej) ? 1 : 0;
      rejected[i] = rej ? 1 : 0;
    });
    for (std::size_t i = 0; i < batch.size(); ++i) {
      Chart& c = batch[i];
      r.reuseRejected += rejected[i];
      if (good[i]) {
        charts.push_back(std::move(c));
        continue;
      }
      ++r.splitCharts;
      if (options.charts == "grow" && !c.merged) bisectChart(simplified, cr, c, queue);
      else splitChart(simplified, cr, c, queue);
    }
  }
  // Deterministic chart order: by first face.
  auto byFirstFace = [](const Chart& a, const Chart& b) { return a.faces[0] < b.faces[0]; };
  std::sort(charts.begin(), charts.end(), byFirstFace);
  if (options.charts == "grow") {
    mergeVerified(simplified, finer, cr, charts, density, maxStretch, options);
    std::sort(charts.begin(), charts.end(), byFirstFace);
  }
  return r;
}

}  // namespace citylod::retex::steps
