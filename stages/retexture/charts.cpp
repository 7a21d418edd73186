// Step 1 of retexture(): charts on the simplified mesh (steps.h).
//
//   sourceChart[f]   = UV-connected component of finer face f (computeUvCharts)
//   vote[s]          = most frequent sourceChart of the closest finer faces to a few points of s
//   charts           = edge-connected simplified faces with one vote (or lod.charts: grow,
//                      retex::growCharts); small ones merged into a neighbour while the union
//                      stays a disc within a normal cone
#include <algorithm>
#include <cmath>
#include <cstring>
#include <unordered_map>

#include <tbb/parallel_for.h>

#include "stages/retexture/segment.h"
#include "stages/retexture/steps.h"

namespace citylod {

namespace retex::steps {
namespace {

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

/// Per face: the vote (the source chart most of its vote points are closest to) and the
/// largest distance to the finer surface at its vote points and corners.
void voteSourceCharts(const Mesh& S, const Finer& finer, int votesPerFace, const std::vector<std::uint32_t>& weld,
                      std::uint32_t nWeld, std::vector<std::uint32_t>& vote, std::vector<double>& faceDistance) {
  const std::size_t nf = S.triangleCount();
  vote.assign(nf, kNoTexture);
  faceDistance.assign(nf, 0.0);
  // The corners' distances once per welded vertex (a query depends on the point only, and
  // welded vertices are bit-equal), not once per face around it; -1 where nothing was found.
  std::vector<std::uint32_t> rep(nWeld, kNoTexture);
  for (std::size_t i = 0; i < 3 * nf; ++i) {
    const std::uint32_t v = S.indices[i];
    if (rep[weld[v]] == kNoTexture) rep[weld[v]] = v;
  }
  std::vector<double> cornerDistance(nWeld, -1.0);
  tbb::parallel_for(std::size_t(0), std::size_t(nWeld), [&](std::size_t w) {
    if (rep[w] == kNoTexture) return;
    const SurfaceHit h = finer.closest(pos(S, rep[w]));
    if (h.found()) cornerDistance[w] = h.distance;
  });
  static const double kBary[7][2] = {{1. / 3, 1. / 3}, {2. / 3, 1. / 6}, {1. / 6, 2. / 3}, {1. / 6, 1. / 6},
                                     {0.45, 0.45},     {0.1, 0.45},     {0.45, 0.1}};
  const int nv = std::clamp(votesPerFace, 1, 7);
  tbb::parallel_for(std::size_t(0), nf, [&](std::size_t f) {
    const auto* I = &S.indices[3 * f];
    const V3 a = pos(S, I[0]), b = pos(S, I[1]), c = pos(S, I[2]);
    std::uint32_t ids[7];
    int count[7] = {0, 0, 0, 0, 0, 0, 0};
    int n = 0;
    for (int s = 0; s < nv; ++s) {
      const double b1 = kBary[s][0], b2 = kBary[s][1], b0 = 1 - b1 - b2;
      const V3 p{b0 * a[0] + b1 * b[0] + b2 * c[0], b0 * a[1] + b1 * b[1] + b2 * c[1], b0 * a[2] + b1 * b[2] + b2 * c[2]};
      const SurfaceHit h = finer.closest(p);
      if (!h.found()) continue;
      faceDistance[f] = std::max(faceDistance[f], h.distance);
      const std::uint32_t id = finer.sourceChart[h.face];
      int k = 0;
      while (k < n && ids[k] != id) ++k;
      if (k == n) ids[n++] = id;
      ++count[k];
    }
    for (int k = 0; k < 3; ++k) {
      const double dc = cornerDistance[weld[I[k]]];
      if (dc >= 0) faceDistance[f] = std::max(faceDistance[f], dc);
    }
    int best = -1;
    for (int k = 0; k < n; ++k)
      if (best < 0 || count[k] > count[best]) best = k;
    vote[f] = best < 0 ? kNoTexture : ids[best];
  });
}

/// Per face, its chart before the merge, named by a face id: the DSU roots of edge-connected
/// faces of one vote, or the first face of each grown chart (charts "grow").
std::vector<std::uint32_t> initialCharts(const Mesh& S, const ChartsResult& cr, const RetextureOptions& options) {
  const std::size_t nf = S.triangleCount();
  const auto& weld = cr.weld;
  const auto& adj = cr.adjacency;
  const auto& vote = cr.vote;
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
  return initialId;
}

/// Merges small charts into neighbours (normal cone via area-weighted normal sums, disc test
/// by Euler characteristic V - E + F = 1); returns the charts in group order, faces sorted.
std::vector<Chart> mergeSmallCharts(const Mesh& S, const ChartsResult& cr, const RetextureOptions& options) {
  const std::size_t nf = S.triangleCount();
  const auto& weld = cr.weld;
  const auto& adj = cr.adjacency;
  const auto& initialId = cr.initialId;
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
  std::vector<Chart> charts;
  for (std::size_t g = 0; g < nf; ++g)
    if (!groups[g].faces.empty()) {
      Chart ch;
      ch.faces = std::move(groups[g].faces);
      std::sort(ch.faces.begin(), ch.faces.end());
      ch.merged = groups[g].merged;
      charts.push_back(std::move(ch));
    }
  return charts;
}

}  // namespace

ChartsResult makeCharts(const Mesh& simplified, const Finer& finer, const RetextureOptions& options) {
  ChartsResult r;
  std::uint32_t nWeld = 0;
  r.weld = weldPositions(simplified, nWeld);
  r.adjacency = faceAdjacency(simplified, r.weld);
  voteSourceCharts(simplified, finer, options.votesPerFace, r.weld, nWeld, r.vote, r.faceDistance);
  r.initialId = initialCharts(simplified, r, options);
  r.charts = mergeSmallCharts(simplified, r, options);
  return r;
}

}  // namespace retex::steps

using retex::steps::DSU;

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

}  // namespace citylod
