// Texture reconstruction for simplified meshes: the method of the master's thesis "Research on
// Algorithms of Urban Scene LOD Fast Texture Reconstruction and Model Generation" (XUST 2022),
// chapter on texture reconstruction: charts from the finer mesh's charts, conformal
// parameterization (Lévy et al. 2002, LSCM), atlas packing, texels taken from the finer mesh.
// Gutters are filled by push-pull (Gortler et al. 1996, "The Lumigraph", pull-push).
//
//   sourceChart[f]   = UV-connected component of finer face f (computeUvCharts)
//   vote[s]          = most frequent sourceChart of the closest finer faces to a few points of s
//   charts           = edge-connected simplified faces with one vote; small ones merged into a
//                      neighbour while the union stays a disc within a normal cone
//   for each chart   with reuseSourceUv and of one source chart: its source UVs (vertices
//                    projected onto that chart, UVs interpolated, uniform scale to the
//                    density) when clean; else LSCM;
//                    flipped / self-overlapping / over-stretched -> split (source charts,
//                    then halves along the longest axis, down to single triangles)
//   scale to density; pack (shelf, or citylod::pack::packCharts); bake; push-pull; JPEG
#include "stages/retexture/retexture.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <map>
#include <numeric>
#include <unordered_map>

#include <opencv2/imgcodecs.hpp>
#include <tbb/parallel_for.h>

#include "stages/pack/pack.h"
#include "stages/retexture/lscm.h"
#include "stages/retexture/surface_query.h"

namespace citylod {

namespace {

using retex::SurfaceHit;
using retex::SurfaceIndex;
using retex::TextureSampler;
using V3 = std::array<double, 3>;
using V2 = std::array<double, 2>;

V3 pos(const Mesh& m, std::uint32_t v) { return {m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]}; }
V3 sub(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
V3 cross(const V3& a, const V3& b) { return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]}; }
double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
double norm(const V3& a) { return std::sqrt(dot(a, a)); }

V3 faceNormalArea(const Mesh& m, std::size_t f) {  // |n| = 2 * area
  const auto* I = &m.indices[3 * f];
  return cross(sub(pos(m, I[1]), pos(m, I[0])), sub(pos(m, I[2]), pos(m, I[0])));
}

struct DSU {
  std::vector<std::uint32_t> p;
  explicit DSU(std::size_t n) : p(n) { std::iota(p.begin(), p.end(), 0u); }
  std::uint32_t find(std::uint32_t x) {
    while (p[x] != x) x = p[x] = p[p[x]];
    return x;
  }
  void unite(std::uint32_t a, std::uint32_t b) {
    a = find(a);
    b = find(b);
    if (a != b) p[std::max(a, b)] = std::min(a, b);
  }
};

/// Vertex ids welded by bit-identical position.
std::vector<std::uint32_t> weldPositions(const Mesh& m, std::uint32_t& count) {
  struct Key {
    double x, y, z;
    bool operator==(const Key& o) const { return std::memcmp(this, &o, sizeof(Key)) == 0; }
  };
  struct Hash {
    std::size_t operator()(const Key& k) const {
      std::uint64_t h[3];
      std::memcpy(h, &k, sizeof h);
      return std::size_t(h[0] * 0x9E3779B97F4A7C15ull ^ (h[1] + 0x632BE59BD9B4E019ull) * 0xC2B2AE3D27D4EB4Full ^ h[2]);
    }
  };
  std::unordered_map<Key, std::uint32_t, Hash> ids;
  std::vector<std::uint32_t> out(m.vertexCount());
  count = 0;
  for (std::size_t v = 0; v < m.vertexCount(); ++v) {
    const Key k{m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]};
    auto [it, inserted] = ids.emplace(k, count);
    if (inserted) ++count;
    out[v] = it->second;
  }
  return out;
}

/// Edge adjacency of faces by welded vertex: for face f, corner c, the face across edge
/// (c, c+1), or kNoTexture if the edge is open or non-manifold.
std::vector<std::uint32_t> faceAdjacency(const Mesh& m, const std::vector<std::uint32_t>& weld) {
  const std::size_t nf = m.triangleCount();
  std::unordered_map<std::uint64_t, std::vector<std::uint32_t>> edges;
  edges.reserve(nf * 2);
  auto key = [&](std::size_t f, int c) {
    std::uint64_t a = weld[m.indices[3 * f + std::size_t(c)]], b = weld[m.indices[3 * f + std::size_t((c + 1) % 3)]];
    if (a > b) std::swap(a, b);
    return a << 32 | b;
  };
  for (std::size_t f = 0; f < nf; ++f)
    for (int c = 0; c < 3; ++c) edges[key(f, c)].push_back(std::uint32_t(3 * f + std::size_t(c)));
  std::vector<std::uint32_t> adj(3 * nf, kNoTexture);
  for (const auto& [k, list] : edges)
    if (list.size() == 2) {
      adj[list[0]] = list[1] / 3;
      adj[list[1]] = list[0] / 3;
    }
  return adj;
}

/// One chart being parameterized: its faces (simplified mesh ids) and, once accepted, the
/// UV (texels, chart frame) of each of its faces' corners.
struct Chart {
  std::vector<std::uint32_t> faces;
  bool merged = false;                  ///< made of several source charts
  bool reused = false;                  ///< uv = the source chart's UVs, scaled (else LSCM)
  std::uint32_t sourceChart = kNoTexture;    ///< reused: the source chart
  std::uint32_t sourceTexture = kNoTexture;  ///< reused: its texture
  std::vector<V2> sourceUv;             ///< reused: per chart-local vertex, source-texture texels
  std::vector<std::uint32_t> verts;     ///< welded vertex ids, chart-local order
  std::vector<std::array<std::uint32_t, 3>> tris;  ///< chart-local corners per face
  std::vector<V2> uv;                   ///< per chart-local vertex, metres then texels
  double area3 = 0;
};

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

/// Texel centres strictly inside two triangles of the chart (UV in texels).
std::size_t selfOverlap(const Chart& c) {
  double lo[2] = {1e300, 1e300}, hi[2] = {-1e300, -1e300};
  for (const auto& p : c.uv)
    for (int k = 0; k < 2; ++k) {
      lo[k] = std::min(lo[k], p[std::size_t(k)]);
      hi[k] = std::max(hi[k], p[std::size_t(k)]);
    }
  const int x0 = int(std::floor(lo[0])), y0 = int(std::floor(lo[1]));
  const int W = int(std::ceil(hi[0])) - x0 + 1, H = int(std::ceil(hi[1])) - y0 + 1;
  if (double(W) * H > 64e6) return 0;  // too large to check cheaply; stretch check still applies
  std::vector<std::uint8_t> cov(std::size_t(W) * std::size_t(H), 0);
  std::size_t overlaps = 0;
  for (const auto& t : c.tris) {
    const V2 &a = c.uv[t[0]], &b = c.uv[t[1]], &d = c.uv[t[2]];
    const double area = (b[0] - a[0]) * (d[1] - a[1]) - (d[0] - a[0]) * (b[1] - a[1]);
    if (!(std::abs(area) > 0)) continue;
    const double s = area > 0 ? 1 : -1;
    const int bx0 = std::max(0, int(std::floor(std::min({a[0], b[0], d[0]}))) - x0);
    const int bx1 = std::min(W - 1, int(std::ceil(std::max({a[0], b[0], d[0]}))) - x0);
    const int by0 = std::max(0, int(std::floor(std::min({a[1], b[1], d[1]}))) - y0);
    const int by1 = std::min(H - 1, int(std::ceil(std::max({a[1], b[1], d[1]}))) - y0);
    for (int y = by0; y <= by1; ++y)
      for (int x = bx0; x <= bx1; ++x) {
        const double px = x0 + x + 0.5, py = y0 + y + 0.5;
        const double e0 = s * ((b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]));
        const double e1 = s * ((d[0] - b[0]) * (py - b[1]) - (d[1] - b[1]) * (px - b[0]));
        const double e2 = s * ((a[0] - d[0]) * (py - d[1]) - (a[1] - d[1]) * (px - d[0]));
        if (e0 > 0 && e1 > 0 && e2 > 0) {
          auto& cv = cov[std::size_t(y) * std::size_t(W) + std::size_t(x)];
          if (cv) ++overlaps;
          cv = 1;
        }
      }
  }
  return overlaps;
}

/// Moves the chart's UV box minimum to the origin (reused source UVs keep their orientation:
/// the packers turn by right angles only, so the source texel grid's axes survive).
void chartToOrigin(std::vector<V2>& uv) {
  double lo[2] = {1e300, 1e300};
  for (const auto& p : uv) {
    lo[0] = std::min(lo[0], p[0]);
    lo[1] = std::min(lo[1], p[1]);
  }
  for (auto& p : uv) p = {p[0] - lo[0], p[1] - lo[1]};
}

/// Rotates the chart UVs to their principal axes (tighter boxes for a rectangle packer),
/// longer side horizontal, and moves the box minimum to the origin.
void orientChart(std::vector<V2>& uv) {
  double mx = 0, my = 0;
  for (const auto& p : uv) {
    mx += p[0];
    my += p[1];
  }
  mx /= double(uv.size());
  my /= double(uv.size());
  double sxx = 0, syy = 0, sxy = 0;
  for (const auto& p : uv) {
    sxx += (p[0] - mx) * (p[0] - mx);
    syy += (p[1] - my) * (p[1] - my);
    sxy += (p[0] - mx) * (p[1] - my);
  }
  const double ang = 0.5 * std::atan2(2 * sxy, sxx - syy);
  const double c = std::cos(ang), s = std::sin(ang);
  double lo[2] = {1e300, 1e300};
  for (auto& p : uv) {
    const double x = p[0] - mx, y = p[1] - my;
    p = {c * x + s * y, -s * x + c * y};
    lo[0] = std::min(lo[0], p[0]);
    lo[1] = std::min(lo[1], p[1]);
  }
  for (auto& p : uv) p = {p[0] - lo[0], p[1] - lo[1]};
}

/// The "shelf" placement: rectangles (chart box + gutter), tallest first, on shelves of
/// near-square pages. Deterministic; fast, less dense than stages/pack.
pack::PackResult shelfPack(const std::vector<pack::Chart>& charts, const pack::PackOptions& o) {
  pack::PackResult r;
  const std::size_t n = charts.size();
  r.placements.resize(n);
  std::vector<std::array<int, 2>> size(n);
  double total = 0;
  int widest = 0;
  for (std::size_t i = 0; i < n; ++i) {
    float hx = 0, hy = 0;
    for (const auto& t : charts[i].triangles)
      for (int k = 0; k < 3; ++k) {
        hx = std::max(hx, t[std::size_t(2 * k)]);
        hy = std::max(hy, t[std::size_t(2 * k + 1)]);
      }
    size[i] = {int(std::ceil(hx)) + o.gutter, int(std::ceil(hy)) + o.gutter};
    total += double(size[i][0]) * size[i][1];
    widest = std::max(widest, size[i][0]);
  }
  const int side = std::min(o.maxPageSize, std::max(widest, int(std::ceil(std::sqrt(total * 1.1)))));
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), std::size_t(0));
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return size[a][1] != size[b][1] ? size[a][1] > size[b][1] : size[a][0] > size[b][0];
  });
  int page = -1, shelfY = 0, shelfH = 0, cursorX = 0;
  auto newPage = [&] {
    ++page;
    r.pageSizes.push_back({0, 0});
    shelfY = shelfH = cursorX = 0;
  };
  newPage();
  const int half = o.gutter / 2 + (o.gutter % 2);
  for (std::size_t i : order) {
    const int w = size[i][0], h = size[i][1];
    if (cursorX + w > side) {
      shelfY += shelfH;
      shelfH = 0;
      cursorX = 0;
    }
    if (shelfY + h > o.maxPageSize) newPage();
    r.placements[i].page = std::uint32_t(page);
    r.placements[i].x = cursorX + half;
    r.placements[i].y = shelfY + half;
    cursorX += w;
    shelfH = std::max(shelfH, h);
    auto& ps = r.pageSizes[std::size_t(page)];
    ps[0] = std::max(ps[0], cursorX + half);
    ps[1] = std::max(ps[1], shelfY + shelfH + half);
  }
  const int mul = std::max(1, o.pageMultiple);
  for (auto& ps : r.pageSizes) {
    ps[0] = std::min(o.maxPageSize, (ps[0] + mul - 1) / mul * mul);
    ps[1] = std::min(o.maxPageSize, (ps[1] + mul - 1) / mul * mul);
  }
  return r;
}

struct TexelJob {
  std::uint32_t page, x, y, face;
  float b1, b2;
  std::uint32_t tri;  ///< chart-local triangle (b1, b2 refer to its corners 1 and 2)
};

}  // namespace

std::uint32_t computeUvCharts(const Mesh& mesh, std::vector<std::uint32_t>& faceChart) {
  const std::size_t nf = mesh.triangleCount();
  faceChart.assign(nf, 0);
  if (nf == 0) return 0;
  DSU dsu(nf);
  if (mesh.hasUvs()) {
    std::unordered_map<std::uint64_t, std::vector<std::uint32_t>> corners;  // hash -> face*3+c
    auto uvKey = [&](std::uint32_t v) {
      std::uint64_t k;
      std::memcpy(&k, &mesh.uvs[2 * std::size_t(v)], sizeof k);
      return k;
    };
    struct EdgeKey {
      std::uint32_t tex;
      std::uint64_t a, b;
    };
    std::unordered_map<std::uint64_t, std::vector<std::pair<EdgeKey, std::uint32_t>>> edges;
    edges.reserve(nf * 2);
    for (std::size_t f = 0; f < nf; ++f) {
      const std::uint32_t t = mesh.faceTexture.empty() ? kNoTexture : mesh.faceTexture[f];
      for (int c = 0; c < 3; ++c) {
        std::uint64_t a = uvKey(mesh.indices[3 * f + std::size_t(c)]), b = uvKey(mesh.indices[3 * f + std::size_t((c + 1) % 3)]);
        if (a > b) std::swap(a, b);
        const std::uint64_t h = (a * 0x9E3779B97F4A7C15ull) ^ (b + 0x7F4A7C159E3779B9ull) * 0xBF58476D1CE4E5B9ull ^ t;
        auto& list = edges[h];
        bool joined = false;
        for (const auto& [k, g] : list)
          if (k.tex == t && k.a == a && k.b == b) {
            dsu.unite(g, std::uint32_t(f));
            joined = true;
            break;
          }
        if (!joined) list.push_back({EdgeKey{t, a, b}, std::uint32_t(f)});
      }
    }
  }
  std::vector<std::uint32_t> id(nf, kNoTexture);
  std::uint32_t n = 0;
  for (std::size_t f = 0; f < nf; ++f) {
    const std::uint32_t r = dsu.find(std::uint32_t(f));
    if (id[r] == kNoTexture) id[r] = n++;
    faceChart[f] = id[r];
  }
  return n;
}

double medianTexelDensity(const Mesh& mesh) {
  std::vector<std::pair<double, double>> d;  // density, area
  if (!mesh.hasUvs()) return 0;
  for (std::size_t f = 0; f < mesh.triangleCount(); ++f) {
    const std::uint32_t t = mesh.faceTexture.empty() ? kNoTexture : mesh.faceTexture[f];
    if (t == kNoTexture || t >= mesh.textures.size()) continue;
    const double a3 = 0.5 * norm(faceNormalArea(mesh, f));
    const auto* I = &mesh.indices[3 * f];
    const float* a = &mesh.uvs[2 * I[0]];
    const float* b = &mesh.uvs[2 * I[1]];
    const float* c = &mesh.uvs[2 * I[2]];
    const double at = 0.5 * std::abs(double(b[0] - a[0]) * (c[1] - a[1]) - double(c[0] - a[0]) * (b[1] - a[1])) *
                      mesh.textures[t].width * mesh.textures[t].height;
    if (a3 > 0 && at > 0) d.push_back({std::sqrt(at / a3), a3});
  }
  if (d.empty()) return 0;
  std::sort(d.begin(), d.end());
  double total = 0;
  for (const auto& x : d) total += x.second;
  double acc = 0;
  for (const auto& x : d) {
    acc += x.second;
    if (acc >= total / 2) return x.first;
  }
  return d.back().first;
}

RetextureResult retexture(const Mesh& simplified, const Mesh& finer, const RetextureOptions& options) {
  const auto t0 = std::chrono::steady_clock::now();
  RetextureResult r;
  const Mesh& S = simplified;
  const std::size_t nf = S.triangleCount();
  if (nf == 0) return r;
  if (finer.triangleCount() == 0 || !finer.hasUvs()) {
    r.diagnostics.error("", "retexture: the finer mesh has no textured triangles");
    return r;
  }
  const int gutter = std::max(1, options.gutter);

  // --- 0. finer mesh: charts, density, BVH, decoded textures ------------------------------
  std::vector<std::uint32_t> sourceChart;
  r.stats.sourceCharts = computeUvCharts(finer, sourceChart);
  // Texture sizes may be unknown (0) in the Texture records: take them from the decoded images.
  TextureSampler sampler(finer, r.diagnostics, options.fillSourcePadding);
  if (r.diagnostics.hasErrors()) return r;
  Mesh sized;  // only for density: a shallow copy of the size fields
  {
    sized.positions = finer.positions;
    sized.indices = finer.indices;
    sized.uvs = finer.uvs;
    sized.faceTexture = finer.faceTexture;
    sized.textures.resize(finer.textures.size());
    for (std::size_t t = 0; t < finer.textures.size(); ++t) {
      sized.textures[t].width = std::uint32_t(sampler.images()[t].cols);
      sized.textures[t].height = std::uint32_t(sampler.images()[t].rows);
    }
  }
  r.stats.finerTexelsPerMetre = medianTexelDensity(sized);
  sized = Mesh{};
  double density = options.texelsPerMetre > 0 ? options.texelsPerMetre : options.densityRatio * r.stats.finerTexelsPerMetre;
  if (!(density > 0)) {
    r.diagnostics.error("", "retexture: no texel density given and none derivable from the finer mesh");
    return r;
  }
  SurfaceIndex finerIndex(finer);
  if (!finerIndex.ok()) {
    r.diagnostics.error("", "retexture: " + finerIndex.error());
    return r;
  }

  // Closest point: a bounded query first (the simplified surface is near the finer one, and a
  // small radius prunes the BVH early), unbounded if that finds nothing. Same result either way.
  const double nearRadius = 0.25 + 8.0 / density;
  auto closestFiner = [&](const V3& p) {
    const SurfaceHit h = finerIndex.closest(p, nearRadius);
    return h.found() ? h : finerIndex.closest(p, std::numeric_limits<double>::infinity());
  };

  // Source-UV reuse for a chart of one source chart `src` (P: its chart-local positions).
  // Each vertex: the closest point of the finer mesh among the faces of `src` within its bound
  // (its distance to the whole finer surface plus its longest chart edge: a border vertex may
  // lie up to one face beyond the source chart), then the source UV of that face's affine map
  // at the vertex projected onto the face's plane (the interpolated UV on the face; a planar
  // extension past the source chart's border). UVs in source-page texels, then one uniform
  // scale per chart so that UV area = surface area (metres, as lscm() leaves them), mirrored
  // when the source winds the other way. False when a vertex has no source point in bound or
  // the chart spans no UV area; the caller checks flips, stretch and self-overlap.
  auto reuseUv = [&](Chart& c, const std::vector<V3>& P, std::uint32_t src) -> bool {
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
      const SurfaceHit all = closestFiner(P[v]);
      if (!all.found()) return false;
      const SurfaceHit h = finerIndex.closestTagged(P[v], all.distance + reach[v], sourceChart.data(), src);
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
  };

  // --- 1. charts -------------------------------------------------------------------------
  std::uint32_t nWeld = 0;
  const std::vector<std::uint32_t> weld = weldPositions(S, nWeld);
  const std::vector<std::uint32_t> adj = faceAdjacency(S, weld);
  std::vector<std::uint32_t> vote(nf, kNoTexture);
  // Per face, the largest distance to the finer surface at its vote points and corners: bounds
  // how far the bake's rays along the normal need to reach on that face (so a texel needs no
  // closest-point query of its own unless no ray hits).
  std::vector<double> faceDistance(nf, 0.0);
  {
    static const double kBary[7][2] = {{1. / 3, 1. / 3}, {2. / 3, 1. / 6}, {1. / 6, 2. / 3}, {1. / 6, 1. / 6},
                                       {0.45, 0.45},     {0.1, 0.45},     {0.45, 0.1}};
    const int nv = std::clamp(options.votesPerFace, 1, 7);
    tbb::parallel_for(std::size_t(0), nf, [&](std::size_t f) {
      const auto* I = &S.indices[3 * f];
      const V3 a = pos(S, I[0]), b = pos(S, I[1]), c = pos(S, I[2]);
      std::uint32_t ids[7];
      int count[7] = {0, 0, 0, 0, 0, 0, 0};
      int n = 0;
      for (int s = 0; s < nv; ++s) {
        const double b1 = kBary[s][0], b2 = kBary[s][1], b0 = 1 - b1 - b2;
        const V3 p{b0 * a[0] + b1 * b[0] + b2 * c[0], b0 * a[1] + b1 * b[1] + b2 * c[1], b0 * a[2] + b1 * b[2] + b2 * c[2]};
        const SurfaceHit h = closestFiner(p);
        if (!h.found()) continue;
        faceDistance[f] = std::max(faceDistance[f], h.distance);
        const std::uint32_t id = sourceChart[h.face];
        int k = 0;
        while (k < n && ids[k] != id) ++k;
        if (k == n) ids[n++] = id;
        ++count[k];
      }
      for (const V3& corner : {a, b, c}) {
        const SurfaceHit h = closestFiner(corner);
        if (h.found()) faceDistance[f] = std::max(faceDistance[f], h.distance);
      }
      int best = -1;
      for (int k = 0; k < n; ++k)
        if (best < 0 || count[k] > count[best]) best = k;
      vote[f] = best < 0 ? kNoTexture : ids[best];
    });
  }
  std::vector<std::uint32_t> initialId(nf);
  if (options.charts == "grow") {
    std::uint32_t grown = 0;
    const std::vector<std::uint32_t> chartOf = retex::growCharts(S, weld, adj, options.segment, grown);
    // Group ids are face ids (the first face of each grown chart), as the vote's DSU roots are.
    std::vector<std::uint32_t> first(grown, kNoTexture);
    for (std::size_t f = 0; f < nf; ++f)
      if (first[chartOf[f]] == kNoTexture) first[chartOf[f]] = std::uint32_t(f);
    for (std::size_t f = 0; f < nf; ++f) initialId[f] = first[chartOf[f]];
  } else {
    DSU initial(nf);
    for (std::size_t f = 0; f < nf; ++f)
      for (int c = 0; c < 3; ++c) {
        const std::uint32_t g = adj[3 * f + std::size_t(c)];
        if (g != kNoTexture && vote[g] == vote[f]) initial.unite(std::uint32_t(f), g);
      }
    for (std::size_t f = 0; f < nf; ++f) initialId[f] = initial.find(std::uint32_t(f));
  }

  // Merge small charts into neighbours (normal cone via area-weighted normal sums, disc test
  // by Euler characteristic V - E + F = 1).
  struct Group {
    std::vector<std::uint32_t> faces;
    V3 nsum{0, 0, 0};
    double area = 0;
    bool merged = false;
  };
  std::vector<Group> groups(nf);
  std::vector<std::uint32_t> groupOf(nf);
  for (std::size_t f = 0; f < nf; ++f) {
    const std::uint32_t g = initialId[f];
    groupOf[f] = g;
    groups[g].faces.push_back(std::uint32_t(f));
    const V3 n = faceNormalArea(S, f);
    for (int k = 0; k < 3; ++k) groups[g].nsum[std::size_t(k)] += n[std::size_t(k)];
    groups[g].area += norm(n);
  }
  if (options.mergeBelowFaces > 0) {
    auto euler = [&](const Group& g, std::uint32_t id) {  // V - E + F of group `id`
      std::vector<std::uint32_t> vs;
      long edges2 = 0;  // interior edges counted twice, boundary once
      for (std::uint32_t f : g.faces)
        for (int c = 0; c < 3; ++c) {
          vs.push_back(weld[S.indices[3 * std::size_t(f) + std::size_t(c)]]);
          const std::uint32_t o = adj[3 * std::size_t(f) + std::size_t(c)];
          edges2 += (o != kNoTexture && groupOf[o] == id) ? 1 : 2;
        }
      std::sort(vs.begin(), vs.end());
      const long V = long(std::unique(vs.begin(), vs.end()) - vs.begin());
      return V - edges2 / 2 + long(g.faces.size());
    };
    const double cosCone = std::cos(options.mergeNormalDegrees * M_PI / 180.0);
    std::vector<std::uint32_t> order;
    for (std::size_t g = 0; g < nf; ++g)
      if (!groups[g].faces.empty()) order.push_back(std::uint32_t(g));
    std::stable_sort(order.begin(), order.end(),
                     [&](std::uint32_t a, std::uint32_t b) { return groups[a].faces.size() < groups[b].faces.size(); });
    for (std::uint32_t g : order) {
      Group& G = groups[g];
      if (G.faces.empty() || G.faces.size() >= options.mergeBelowFaces) continue;
      // Candidate neighbours, best flatness of the union first.
      std::vector<std::uint32_t> nbrs;
      for (std::uint32_t f : G.faces)
        for (int c = 0; c < 3; ++c) {
          const std::uint32_t o = adj[3 * std::size_t(f) + std::size_t(c)];
          if (o != kNoTexture && groupOf[o] != g) nbrs.push_back(groupOf[o]);
        }
      std::sort(nbrs.begin(), nbrs.end());
      nbrs.erase(std::unique(nbrs.begin(), nbrs.end()), nbrs.end());
      std::uint32_t best = kNoTexture;
      double bestFlat = -2;
      for (std::uint32_t h : nbrs) {
        const Group& Hh = groups[h];
        const V3 s{G.nsum[0] + Hh.nsum[0], G.nsum[1] + Hh.nsum[1], G.nsum[2] + Hh.nsum[2]};
        const double a = G.area + Hh.area;
        if (!(a > 0)) continue;
        const double n = norm(s);
        if (!(n > 0)) continue;
        // Every face of the small group must be within the cone around the union's normal;
        // the large group is checked by its own flatness (its mean normal).
        const V3 u{s[0] / n, s[1] / n, s[2] / n};
        bool ok = true;
        for (std::uint32_t f : G.faces) {
          const V3 fn = faceNormalArea(S, f);
          const double l = norm(fn);
          if (l > 0 && dot(fn, u) / l < cosCone) {
            ok = false;
            break;
          }
        }
        const double hn = norm(Hh.nsum);
        if (!ok || (hn > 0 && dot(Hh.nsum, u) / hn < cosCone)) continue;
        const double flat = n / a;
        if (flat < cosCone) continue;
        if (flat > bestFlat) {
          bestFlat = flat;
          best = h;
        }
      }
      if (best == kNoTexture) continue;
      // Tentatively merge g into best, keep only if the union is a disc.
      Group& B = groups[best];
      for (std::uint32_t f : G.faces) groupOf[f] = best;
      const std::size_t oldSize = B.faces.size();
      B.faces.insert(B.faces.end(), G.faces.begin(), G.faces.end());
      if (euler(B, best) != 1) {
        B.faces.resize(oldSize);
        for (std::uint32_t f : G.faces) groupOf[f] = g;
        continue;
      }
      for (int k = 0; k < 3; ++k) B.nsum[std::size_t(k)] += G.nsum[std::size_t(k)];
      B.area += G.area;
      B.merged = true;
      G.faces.clear();
      G.faces.shrink_to_fit();
    }
  }

  // --- 2. parameterization with split-on-failure --------------------------------------------
  std::deque<Chart> queue;
  for (std::size_t g = 0; g < nf; ++g)
    if (!groups[g].faces.empty()) {
      Chart c;
      c.faces = std::move(groups[g].faces);
      std::sort(c.faces.begin(), c.faces.end());
      c.merged = groups[g].merged;
      queue.push_back(std::move(c));
    }
  groups.clear();
  const auto tp = std::chrono::steady_clock::now();
  std::vector<Chart> charts;
  const double maxStretch = options.maxChartDistortion > 1 ? options.maxChartDistortion : 1e300;
  while (!queue.empty()) {
    // Parameterize a batch in parallel, then split the failures serially (deterministic).
    std::vector<Chart> batch(std::make_move_iterator(queue.begin()), std::make_move_iterator(queue.end()));
    queue.clear();
    std::vector<std::uint8_t> good(batch.size(), 0), rejected(batch.size(), 0);
    tbb::parallel_for(std::size_t(0), batch.size(), [&](std::size_t i) {
      Chart& c = batch[i];
      std::vector<V3> P;
      buildLocal(S, weld, c, P);
      // The checks every parameterization must pass (c.uv in metres, area-normalized).
      auto clean = [&] {
        const auto q = retex::paramQuality(P, c.tris, c.uv);
        if (q.flipped != 0 || !(q.maxStretch <= maxStretch)) return false;
        if (c.faces.size() == 1) return true;
        std::vector<V2> metres = c.uv;
        for (auto& p : c.uv) p = {p[0] * density, p[1] * density};
        const bool none = selfOverlap(c) == 0;
        c.uv = std::move(metres);
        return none;
      };
      bool ok = false;
      c.reused = false;
      if (options.reuseSourceUv) {
        const std::uint32_t src = vote[c.faces[0]];
        bool single = src != kNoTexture;
        for (std::uint32_t f : c.faces) single = single && vote[f] == src;
        if (single) {
          ok = c.reused = reuseUv(c, P, src) && clean();
          rejected[i] = ok ? 0 : 1;
        }
      }
      if (!ok) {
        c.sourceUv.clear();
        ok = retex::lscm(P, c.tris, c.uv) && clean();
      }
      if (!ok && c.faces.size() == 1) {  // a degenerate single triangle: keep it, zero area
        c.uv.assign(3, V2{0, 0});
        const auto& t = c.tris[0];
        const double l = norm(sub(P[t[1]], P[t[0]]));
        c.uv[t[1]] = {l, 0};
        c.uv[t[2]] = {0, 1e-6};
        ok = true;
      }
      good[i] = ok ? 1 : 0;
    });
    for (std::size_t i = 0; i < batch.size(); ++i) {
      Chart& c = batch[i];
      r.stats.reuseRejected += rejected[i];
      if (good[i]) {
        charts.push_back(std::move(c));
        continue;
      }
      ++r.stats.splitCharts;
      // Split: by initial (source) chart if merged, else in two halves along the longest axis.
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
  }
  // Deterministic chart order: by first face.
  std::sort(charts.begin(), charts.end(), [](const Chart& a, const Chart& b) { return a.faces[0] < b.faces[0]; });
  r.stats.charts = charts.size();
  r.stats.paramSeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - tp).count();
  for (const auto& c : charts)
    if (c.reused) {
      ++r.stats.reusedCharts;
      r.stats.reusedFaces += c.faces.size();
    }
  r.stats.lscmCharts = r.stats.charts - r.stats.reusedCharts;

  // --- 3. scale to the density and pack -------------------------------------------------------
  for (auto& c : charts) c.reused ? chartToOrigin(c.uv) : orientChart(c.uv);
  pack::PackOptions po;
  po.gutter = gutter;
  po.maxPageSize = int(options.maxAtlasSize);
  const bool shelf = options.packer == "shelf";
  // The GPU path when built with CUDA and a device is present (same placements as the CPU's).
  po.useCuda = !shelf && options.useGpu && pack::cudaAvailable();
  pack::PackResult packed;
  std::vector<pack::Chart> pcharts(charts.size());
  for (int attempt = 0; attempt < 6; ++attempt) {
    for (std::size_t i = 0; i < charts.size(); ++i) {
      auto& pc = pcharts[i];
      pc.triangles.clear();
      for (const auto& t : charts[i].tris) {
        std::array<float, 6> tri{};
        for (int k = 0; k < 3; ++k) {
          tri[std::size_t(2 * k)] = float(charts[i].uv[t[std::size_t(k)]][0] * density);
          tri[std::size_t(2 * k + 1)] = float(charts[i].uv[t[std::size_t(k)]][1] * density);
        }
        pc.triangles.push_back(tri);
      }
    }
    if (const char* dump = std::getenv("CITYLOD_RETEXTURE_DUMP_CHARTS"); dump && attempt == 0) {
      // The charts of this parent node, in texels, for bench_pack (one file per call).
      static std::atomic<int> dumped{0};
      pack::writeChartSet(std::string(dump) + "." + std::to_string(dumped++) + ".charts", pcharts);
    }
    packed = shelf ? shelfPack(pcharts, po) : options.pack ? options.pack(pcharts, po) : pack::packCharts(pcharts, po);
    if (!packed.error.empty()) {
      r.diagnostics.error("", "retexture: packing failed: " + packed.error);
      return r;
    }
    std::uint64_t texels = 0;
    for (const auto& ps : packed.pageSizes) texels += std::uint64_t(ps[0]) * std::uint64_t(ps[1]);
    if (options.maxTexels == 0 || texels <= options.maxTexels) break;
    density *= std::sqrt(double(options.maxTexels) / double(texels)) * 0.985;
  }
  r.stats.texelsPerMetre = density;
  const std::size_t nPages = packed.pageSizes.size();
  r.stats.pages = nPages;
  r.stats.packPath = shelf ? "shelf" : packed.stats.usedCuda ? "stages/pack (GPU)" : "stages/pack (CPU)";

  // Page coordinates of every chart corner.
  auto pagePoint = [&](std::size_t ci, float x, float y) -> std::array<float, 2> {
    const auto& pl = packed.placements[ci];
    if (!shelf) return pack::mapPoint(pcharts[ci], pl, x, y);
    return {x * pl.scale + float(pl.x), y * pl.scale + float(pl.y)};
  };
  std::vector<std::vector<std::array<float, 2>>> pageUv(charts.size());
  for (std::size_t i = 0; i < charts.size(); ++i) {
    pageUv[i].resize(charts[i].uv.size());
    for (std::size_t v = 0; v < charts[i].uv.size(); ++v)
      pageUv[i][v] = pagePoint(i, float(charts[i].uv[v][0] * density), float(charts[i].uv[v][1] * density));
  }

  // --- 4. bake --------------------------------------------------------------------------
  const auto tb = std::chrono::steady_clock::now();
  const double radius = std::min(1.0, 0.5 * gutter) - 1e-3;  // texels around a chart that get baked
  std::vector<std::vector<TexelJob>> jobs(charts.size());
  std::vector<std::uint64_t> inside(charts.size(), 0);
  tbb::parallel_for(std::size_t(0), charts.size(), [&](std::size_t ci) {
    const Chart& c = charts[ci];
    const auto& uv = pageUv[ci];
    const auto& ps = packed.pageSizes[packed.placements[ci].page];
    float lo[2] = {1e30f, 1e30f}, hi[2] = {-1e30f, -1e30f};
    for (const auto& p : uv)
      for (int k = 0; k < 2; ++k) {
        lo[k] = std::min(lo[k], p[std::size_t(k)]);
        hi[k] = std::max(hi[k], p[std::size_t(k)]);
      }
    const int x0 = std::max(0, int(std::floor(lo[0] - float(radius))) - 1);
    const int y0 = std::max(0, int(std::floor(lo[1] - float(radius))) - 1);
    const int x1 = std::min(ps[0] - 1, int(std::ceil(hi[0] + float(radius))) + 1);
    const int y1 = std::min(ps[1] - 1, int(std::ceil(hi[1] + float(radius))) + 1);
    if (x1 < x0 || y1 < y0) return;
    const int W = x1 - x0 + 1, H = y1 - y0 + 1;
    struct Best {
      float dist = 1e30f;
      std::uint32_t tri = kNoTexture;
      float b1 = 0, b2 = 0;
    };
    std::vector<Best> best(std::size_t(W) * std::size_t(H));
    for (std::size_t t = 0; t < c.tris.size(); ++t) {
      const auto& tr = c.tris[t];
      const double a[3] = {uv[tr[0]][0], uv[tr[0]][1], 0}, b[3] = {uv[tr[1]][0], uv[tr[1]][1], 0},
                   d[3] = {uv[tr[2]][0], uv[tr[2]][1], 0};
      const double den = (b[0] - a[0]) * (d[1] - a[1]) - (d[0] - a[0]) * (b[1] - a[1]);
      if (!(std::abs(den) > 1e-12)) continue;
      const int bx0 = std::max(x0, int(std::floor(std::min({a[0], b[0], d[0]}) - radius)));
      const int bx1 = std::min(x1, int(std::ceil(std::max({a[0], b[0], d[0]}) + radius)));
      const int by0 = std::max(y0, int(std::floor(std::min({a[1], b[1], d[1]}) - radius)));
      const int by1 = std::min(y1, int(std::ceil(std::max({a[1], b[1], d[1]}) + radius)));
      for (int y = by0; y <= by1; ++y)
        for (int x = bx0; x <= bx1; ++x) {
          const double p[3] = {x + 0.5, y + 0.5, 0};
          // Unclamped barycentrics (planar extrapolation outside the triangle).
          const double l1 = ((p[0] - a[0]) * (d[1] - a[1]) - (d[0] - a[0]) * (p[1] - a[1])) / den;
          const double l2 = ((b[0] - a[0]) * (p[1] - a[1]) - (p[0] - a[0]) * (b[1] - a[1])) / den;
          double dist = 0;
          if (l1 < 0 || l2 < 0 || l1 + l2 > 1) {
            const auto cb = retex::closestOnTriangle(p, a, b, d);
            const double qx = (1 - cb[0] - cb[1]) * a[0] + cb[0] * b[0] + cb[1] * d[0] - p[0];
            const double qy = (1 - cb[0] - cb[1]) * a[1] + cb[0] * b[1] + cb[1] * d[1] - p[1];
            dist = std::sqrt(qx * qx + qy * qy);
            if (dist >= radius) continue;
          }
          Best& bb = best[std::size_t(y - y0) * std::size_t(W) + std::size_t(x - x0)];
          if (float(dist) < bb.dist) {
            bb = {float(dist), std::uint32_t(t), float(l1), float(l2)};
          }
        }
    }
    const std::uint32_t page = packed.placements[ci].page;
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const Best& bb = best[std::size_t(y) * std::size_t(W) + std::size_t(x)];
        if (bb.tri == kNoTexture) continue;
        if (bb.dist == 0) ++inside[ci];
        jobs[ci].push_back({page, std::uint32_t(x + x0), std::uint32_t(y + y0), c.faces[bb.tri], bb.b1, bb.b2, bb.tri});
      }
  });
  // Page buffers.
  std::vector<std::vector<float>> rgb(nPages), wgt(nPages);
  for (std::size_t p = 0; p < nPages; ++p) {
    const std::size_t n = std::size_t(packed.pageSizes[p][0]) * std::size_t(packed.pageSizes[p][1]);
    rgb[p].assign(3 * n, 0.f);
    wgt[p].assign(n, 0.f);
  }
  // Direct bake of reused charts: the finer faces of each reused source chart (CSR). A texel of
  // a reused chart whose source UV lands on a texel of its own source chart (texel centre
  // within ~0.7 texel of one of that chart's faces, as the sampler's padding mask) takes the
  // bilinear source colour there, without a surface query; the other texels take the rays.
  std::vector<std::uint32_t> srcStart, srcFaces;
  if (options.bakeReusedFromSource) {
    std::vector<std::uint8_t> used(r.stats.sourceCharts, 0);
    for (const auto& c : charts)
      if (c.reused) used[c.sourceChart] = 1;
    srcStart.assign(r.stats.sourceCharts + 1, 0);
    for (std::size_t f = 0; f < finer.triangleCount(); ++f)
      if (used[sourceChart[f]]) ++srcStart[sourceChart[f] + 1];
    for (std::size_t k = 0; k < r.stats.sourceCharts; ++k) srcStart[k + 1] += srcStart[k];
    srcFaces.resize(srcStart.back());
    std::vector<std::uint32_t> fill(srcStart.begin(), srcStart.end() - 1);
    for (std::size_t f = 0; f < finer.triangleCount(); ++f)
      if (used[sourceChart[f]]) srcFaces[fill[sourceChart[f]]++] = std::uint32_t(f);
  }
  std::vector<std::uint8_t> direct;  // per job: baked from the source texture
  // Which corner of a chart-local triangle is which simplified vertex: bary (b1, b2) refer to
  // corners 1 and 2 of the face as stored in the simplified mesh (buildLocal keeps the order).
  std::vector<std::size_t> jobStart(charts.size() + 1, 0);
  for (std::size_t i = 0; i < charts.size(); ++i) jobStart[i + 1] = jobStart[i] + jobs[i].size();
  std::vector<std::uint8_t> fellBack(jobStart.back(), 0);
  direct.assign(jobStart.back(), 0);
  tbb::parallel_for(std::size_t(0), charts.size(), [&](std::size_t ci) {
    const Chart& ch = charts[ci];
    const bool fromSource = ch.reused && !srcStart.empty();
    // The source chart's texels: a mask over its UV box (source-texture texels).
    int mx0 = 0, my0 = 0, mw = 0, mh = 0;
    std::vector<std::uint8_t> mask;
    if (fromSource) {
      const int sw = sampler.images()[ch.sourceTexture].cols, sh = sampler.images()[ch.sourceTexture].rows;
      double lo[2] = {1e300, 1e300}, hi[2] = {-1e300, -1e300};
      for (std::uint32_t k = srcStart[ch.sourceChart]; k < srcStart[ch.sourceChart + 1]; ++k)
        for (int c = 0; c < 3; ++c) {
          const std::uint32_t v = finer.indices[3 * std::size_t(srcFaces[k]) + std::size_t(c)];
          lo[0] = std::min(lo[0], double(finer.uvs[2 * std::size_t(v)]) * sw);
          hi[0] = std::max(hi[0], double(finer.uvs[2 * std::size_t(v)]) * sw);
          lo[1] = std::min(lo[1], double(finer.uvs[2 * std::size_t(v) + 1]) * sh);
          hi[1] = std::max(hi[1], double(finer.uvs[2 * std::size_t(v) + 1]) * sh);
        }
      mx0 = std::max(0, int(std::floor(lo[0])) - 1);
      my0 = std::max(0, int(std::floor(lo[1])) - 1);
      mw = std::min(sw - 1, int(std::ceil(hi[0])) + 1) - mx0 + 1;
      mh = std::min(sh - 1, int(std::ceil(hi[1])) + 1) - my0 + 1;
      if (mw > 0 && mh > 0 && double(mw) * mh <= 16e6) {
        mask.assign(std::size_t(mw) * std::size_t(mh), 0);
        for (std::uint32_t k = srcStart[ch.sourceChart]; k < srcStart[ch.sourceChart + 1]; ++k) {
          double P[3][3];
          for (int c = 0; c < 3; ++c) {
            const std::uint32_t v = finer.indices[3 * std::size_t(srcFaces[k]) + std::size_t(c)];
            P[c][0] = double(finer.uvs[2 * std::size_t(v)]) * sw - mx0;
            P[c][1] = double(finer.uvs[2 * std::size_t(v) + 1]) * sh - my0;
            P[c][2] = 0;
          }
          const int bx0 = std::max(0, int(std::floor(std::min({P[0][0], P[1][0], P[2][0]}) - 1)));
          const int bx1 = std::min(mw - 1, int(std::ceil(std::max({P[0][0], P[1][0], P[2][0]}) + 1)));
          const int by0 = std::max(0, int(std::floor(std::min({P[0][1], P[1][1], P[2][1]}) - 1)));
          const int by1 = std::min(mh - 1, int(std::ceil(std::max({P[0][1], P[1][1], P[2][1]}) + 1)));
          for (int y = by0; y <= by1; ++y)
            for (int x = bx0; x <= bx1; ++x) {
              auto& m = mask[std::size_t(y) * std::size_t(mw) + std::size_t(x)];
              if (m) continue;
              const double q[3] = {x + 0.5, y + 0.5, 0};
              const auto b = retex::closestOnTriangle(q, P[0], P[1], P[2]);
              const double qx = (1 - b[0] - b[1]) * P[0][0] + b[0] * P[1][0] + b[1] * P[2][0] - q[0];
              const double qy = (1 - b[0] - b[1]) * P[0][1] + b[0] * P[1][1] + b[1] * P[2][1] - q[1];
              if (qx * qx + qy * qy < 0.5) m = 1;
            }
        }
      }
    }
    const double sw = fromSource ? sampler.images()[ch.sourceTexture].cols : 1;
    const double sh = fromSource ? sampler.images()[ch.sourceTexture].rows : 1;
    for (std::size_t j = 0; j < jobs[ci].size(); ++j) {
      const TexelJob& job = jobs[ci][j];
      if (!mask.empty()) {
        const auto& tr = ch.tris[job.tri];
        const double b1 = job.b1, b2 = job.b2, b0 = 1 - b1 - b2;
        const V2 &A = ch.sourceUv[tr[0]], &B = ch.sourceUv[tr[1]], &C = ch.sourceUv[tr[2]];
        const double su = b0 * A[0] + b1 * B[0] + b2 * C[0], sv = b0 * A[1] + b1 * B[1] + b2 * C[1];
        const double fx = std::floor(su) - mx0, fy = std::floor(sv) - my0;
        if (fx >= 0 && fy >= 0 && fx < mw && fy < mh && mask[std::size_t(fy) * std::size_t(mw) + std::size_t(fx)]) {
          std::array<float, 3> col{0, 0, 0};
          sampler.sampleUv(ch.sourceTexture, su / sw, sv / sh, col);
          const std::size_t idx = std::size_t(job.y) * std::size_t(packed.pageSizes[job.page][0]) + job.x;
          for (int k = 0; k < 3; ++k) rgb[job.page][3 * idx + std::size_t(k)] = col[std::size_t(k)];
          wgt[job.page][idx] = 1;
          direct[jobStart[ci] + j] = 1;
          continue;
        }
      }
      const auto* I = &S.indices[3 * std::size_t(job.face)];
      const V3 a = pos(S, I[0]), b = pos(S, I[1]), c = pos(S, I[2]);
      const double b1 = job.b1, b2 = job.b2, b0 = 1 - b1 - b2;
      const V3 p{b0 * a[0] + b1 * b[0] + b2 * c[0], b0 * a[1] + b1 * b[1] + b2 * c[1], b0 * a[2] + b1 * b[2] + b2 * c[2]};
      V3 n = cross(sub(b, a), sub(c, a));
      const double ln = norm(n);
      SurfaceHit hit;
      bool rayHit = false;
      if (ln > 0) {
        n = {n[0] / ln, n[1] / ln, n[2] / ln};
        const double reach = 2 * faceDistance[job.face] + options.rayReachTexels / density;
        SurfaceHit bestRay;
        for (int sgn = -1; sgn <= 1; sgn += 2) {
          const V3 dir{sgn * n[0], sgn * n[1], sgn * n[2]};
          const SurfaceHit h = finerIndex.ray(p, dir, reach);
          if (!h.found()) continue;
          // Only surfaces facing the same way as the simplified face.
          if (dot(faceNormalArea(finer, h.face), n) <= 0) continue;
          if (!bestRay.found() || h.distance < bestRay.distance) bestRay = h;
        }
        if (bestRay.found()) {
          hit = bestRay;
          rayHit = true;
        }
      }
      if (!rayHit) hit = closestFiner(p);
      if (!hit.found()) continue;
      if (!rayHit) fellBack[jobStart[ci] + j] = 1;
      // The texel's sides in 3D (page x and y through the face's affine map), for the
      // area-filtered lookup over its footprint in the finer texture.
      V3 ex{0, 0, 0}, ey{0, 0, 0};
      if (options.bakeFootprintTaps > 1) {
        const auto& tr = ch.tris[job.tri];
        const auto& q = pageUv[ci];
        const double bx1 = double(q[tr[1]][0]) - q[tr[0]][0], by1 = double(q[tr[1]][1]) - q[tr[0]][1];
        const double bx2 = double(q[tr[2]][0]) - q[tr[0]][0], by2 = double(q[tr[2]][1]) - q[tr[0]][1];
        const double d = bx1 * by2 - bx2 * by1;
        if (std::abs(d) > 1e-12) {
          const V3 ab = sub(b, a), ac = sub(c, a);
          for (std::size_t k = 0; k < 3; ++k) {
            ex[k] = (ab[k] * by2 - ac[k] * by1) / d;
            ey[k] = (ac[k] * bx1 - ab[k] * bx2) / d;
          }
        }
      }
      std::array<float, 3> col{0, 0, 0};
      if (!sampler.sampleFootprint(hit.face, hit.b1, hit.b2, ex, ey, options.bakeFootprintTaps, col)) continue;
      const std::size_t idx = std::size_t(job.y) * std::size_t(packed.pageSizes[job.page][0]) + job.x;
      for (int k = 0; k < 3; ++k) rgb[job.page][3 * idx + std::size_t(k)] = col[std::size_t(k)];
      wgt[job.page][idx] = 1;
    }
  });
  for (auto f : fellBack) r.stats.closestPointFallbacks += f;
  for (auto d : direct) r.stats.directTexels += d;
  srcStart = {};
  srcFaces = {};
  for (const auto& j : jobs) r.stats.bakedTexels += j.size();
  jobs.clear();
  std::uint64_t insideTotal = 0;
  for (auto v : inside) insideTotal += v;

  // --- 5. fill, encode, output mesh -----------------------------------------------------------
  Mesh& out = r.mesh;
  out.doubleSided = S.doubleSided;
  out.textures.resize(nPages);
  tbb::parallel_for(std::size_t(0), nPages, [&](std::size_t p) {
    const int W = packed.pageSizes[p][0], H = packed.pageSizes[p][1];
    retex::pushPull(rgb[p], wgt[p], W, H);
    cv::Mat img(H, W, CV_8UC3);
    for (int y = 0; y < H; ++y) {
      auto* row = img.ptr<std::uint8_t>(y);
      for (int x = 0; x < W; ++x) {
        const std::size_t i = std::size_t(y) * std::size_t(W) + std::size_t(x);
        for (int k = 0; k < 3; ++k)
          row[3 * x + k] = cv::saturate_cast<std::uint8_t>(std::lround(rgb[p][3 * i + std::size_t(2 - k)]));
      }
    }
    rgb[p] = {};
    wgt[p] = {};
    std::vector<unsigned char> buf;
    cv::imencode(".jpg", img, buf, {cv::IMWRITE_JPEG_QUALITY, std::clamp(options.jpegQuality, 1, 100)});
    Texture& tex = out.textures[p];
    tex.format = ImageFormat::Jpeg;
    tex.width = std::uint32_t(W);
    tex.height = std::uint32_t(H);
    tex.channels = 3;
    tex.bytes.assign(buf.begin(), buf.end());
  });
  for (std::size_t p = 0; p < nPages; ++p) r.stats.texels += std::uint64_t(packed.pageSizes[p][0]) * std::uint64_t(packed.pageSizes[p][1]);
  r.stats.utilization = r.stats.texels ? double(insideTotal) / double(r.stats.texels) : 0;
  r.stats.bakeSeconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - tb).count();

  out.indices.resize(3 * nf);
  out.faceTexture.resize(nf);
  out.faceChart.resize(nf);
  for (std::size_t ci = 0; ci < charts.size(); ++ci) {
    const Chart& c = charts[ci];
    const std::uint32_t base = std::uint32_t(out.vertexCount());
    const auto& ps = packed.pageSizes[packed.placements[ci].page];
    // A representative simplified vertex per welded id of this chart.
    for (std::size_t k = 0; k < c.faces.size(); ++k)
      for (int j = 0; j < 3; ++j) out.indices[3 * std::size_t(c.faces[k]) + std::size_t(j)] = base + c.tris[k][std::size_t(j)];
    std::vector<std::uint32_t> rep(c.verts.size(), kNoTexture);
    for (std::size_t k = 0; k < c.faces.size(); ++k)
      for (int j = 0; j < 3; ++j) {
        auto& rp = rep[c.tris[k][std::size_t(j)]];
        if (rp == kNoTexture) rp = S.indices[3 * std::size_t(c.faces[k]) + std::size_t(j)];
      }
    for (std::size_t v = 0; v < c.verts.size(); ++v) {
      for (int k = 0; k < 3; ++k) out.positions.push_back(S.positions[3 * std::size_t(rep[v]) + std::size_t(k)]);
      out.uvs.push_back(std::clamp(pageUv[ci][v][0] / float(ps[0]), 0.f, 1.f));
      out.uvs.push_back(std::clamp(pageUv[ci][v][1] / float(ps[1]), 0.f, 1.f));
    }
    for (std::uint32_t f : c.faces) {
      out.faceTexture[f] = packed.placements[ci].page;
      out.faceChart[f] = std::uint32_t(ci);
    }
  }
  r.stats.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

}  // namespace citylod
