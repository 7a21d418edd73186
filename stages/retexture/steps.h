// The steps of retexture() (retexture.h), each a function from an input to an output struct;
// retexture.cpp runs them in order:
//
//   makeCharts            charts.cpp            the source-chart vote (or lod.charts: grow), the
//                                               small-chart merge
//   parameterizeCharts    parameterization.cpp  source-UV reuse or LSCM per chart, split on failure
//   layoutCharts          layout.cpp            scale to the density, pack (stages/pack or shelf),
//                                               page coordinates of every chart corner
//   bakePages             bake.cpp              the texels around every chart from the finer mesh
//   fillPages, outputMesh fill.cpp              push-pull + JPEG per page; the output mesh
//
// Internal to stages/retexture: nothing outside it includes this header.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <string>
#include <vector>

#include "engine/core/mesh.h"
#include "stages/pack/pack.h"
#include "stages/retexture/retexture.h"
#include "stages/retexture/surface_query.h"

namespace citylod::retex::steps {

using V3 = std::array<double, 3>;
using V2 = std::array<double, 2>;

inline V3 pos(const Mesh& m, std::uint32_t v) { return {m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]}; }
inline V3 sub(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
inline V3 cross(const V3& a, const V3& b) { return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]}; }
inline double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
inline double norm(const V3& a) { return std::sqrt(dot(a, a)); }

inline V3 faceNormalArea(const Mesh& m, std::size_t f) {  // |n| = 2 * area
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

/// The finer (textured) mesh as the steps query it; built once by retexture().
struct Finer {
  const Mesh& mesh;
  const std::vector<std::uint32_t>& sourceChart;  ///< per finer face, its UV chart (computeUvCharts)
  std::uint64_t sourceCharts = 0;                 ///< number of UV charts
  const TextureSampler& sampler;                  ///< decoded textures (padding refilled)
  const SurfaceIndex& index;                      ///< BVH
  double nearRadius = 0;                          ///< metres, radius of the bounded closest-point query

  /// Closest point: a bounded query first (the simplified surface is near the finer one, and a
  /// small radius prunes the BVH early), unbounded if that finds nothing. Same result either way.
  SurfaceHit closest(const V3& p) const {
    const SurfaceHit h = index.closest(p, nearRadius);
    return h.found() ? h : index.closest(p, std::numeric_limits<double>::infinity());
  }
};

/// One chart being parameterized: its faces (simplified mesh ids) and, once accepted, the
/// UV (texels, chart frame) of each of its faces' corners.
struct Chart {
  std::vector<std::uint32_t> faces;
  bool merged = false;                  ///< made of several source charts
  bool reused = false;                  ///< uv = the source chart's UVs, scaled (else LSCM)
  /// Cut inside: a hinge merge (parameterization.cpp hingeMap) joined charts across one edge, so a
  /// welded vertex may have several chart-local copies (a seam inside the chart).
  bool cut = false;
  std::uint32_t sourceChart = kNoTexture;    ///< reused: the source chart
  std::uint32_t sourceTexture = kNoTexture;  ///< reused: its texture
  std::vector<V2> sourceUv;             ///< reused: per chart-local vertex, source-texture texels
  std::vector<std::uint32_t> verts;     ///< welded vertex ids, chart-local order (repeated where cut)
  std::vector<std::array<std::uint32_t, 3>> tris;  ///< chart-local corners per face
  std::vector<V2> uv;                   ///< per chart-local vertex, metres then texels
  double area3 = 0;
  /// A chart that failed the checks: its faces where the map failed (flipped or stretched above
  /// the bound; empty when it failed on overlap or the solve), for lod.charts grow's split.
  std::vector<std::uint32_t> failedFaces;
};

// --- 1. charts (charts.cpp) ---------------------------------------------------------------------

struct ChartsResult {
  std::vector<std::uint32_t> weld;       ///< per simplified vertex, its id welded by bit-equal position
  std::vector<std::uint32_t> adjacency;  ///< per face f, corner c: the face across edge (c, c+1), kNoTexture if open
  std::vector<std::uint32_t> vote;       ///< per face, the source chart most of its vote points are closest to
  /// Per face, the largest distance to the finer surface at its vote points and corners: bounds
  /// how far the bake's rays along the normal need to reach on that face.
  std::vector<double> faceDistance;
  std::vector<std::uint32_t> initialId;  ///< per face, its chart before the merge (a face id)
  std::vector<Chart> charts;             ///< after the small-chart merge, faces sorted, in group order
};

/// Step 1: every simplified face votes for the finer chart it covers most and edge-connected
/// faces of one vote form a chart (options.charts "grow": retex::growCharts instead); charts
/// under options.mergeBelowFaces faces are merged into a neighbour while the union stays a disc
/// inside a normal cone.
ChartsResult makeCharts(const Mesh& simplified, const Finer& finer, const RetextureOptions& options);

// --- 2. parameterization (parameterization.cpp) -------------------------------------------------

struct ParamResult {
  std::vector<Chart> charts;        ///< accepted charts (uv in metres, area-normalized), by first face
  std::uint64_t splitCharts = 0;    ///< charts that failed the checks and were split
  std::uint64_t reuseRejected = 0;  ///< reuse attempts that failed the checks
};

/// Step 2: each chart takes its source chart's UVs (options.reuseSourceUv) or LSCM, checked
/// for flips, stretch and self-overlap at `density`; a chart that fails is split (by initial
/// chart if merged, else in halves along the longest axis) and its pieces go round again.
ParamResult parameterizeCharts(const Mesh& simplified, const Finer& finer, const ChartsResult& charts,
                               std::vector<Chart> initial, double density, const RetextureOptions& options);

// --- 3. layout (layout.cpp) ---------------------------------------------------------------------

struct Layout {
  pack::PackResult packed;  ///< placements (one per chart) and page sizes
  /// Per chart, per chart-local vertex: its page coordinates (texels).
  std::vector<std::vector<std::array<float, 2>>> pageUv;
  double density = 0;       ///< texels per metre used (lowered until the pages fit maxTexels)
  std::string packPath;     ///< "shelf", "stages/pack (CPU)" or "stages/pack (GPU)"
  std::string error;        ///< packing failed (empty when packed)
};

/// Step 3: charts oriented (LSCM: principal axes; reused: as they are) and moved to the origin
/// (their uv changes), scaled to `density` and packed (options.packer, options.pack); the
/// density is lowered and the charts packed again (at most 6 attempts) while the pages exceed
/// options.maxTexels.
Layout layoutCharts(std::vector<Chart>& charts, double density, const RetextureOptions& options);

/// The "shelf" placement: rectangles (chart box + gutter), tallest first, on shelves of
/// near-square pages. Deterministic; fast, less dense than stages/pack.
pack::PackResult shelfPack(const std::vector<pack::Chart>& charts, const pack::PackOptions& o);

// --- 4. bake (bake.cpp) -------------------------------------------------------------------------

struct BakedPages {
  std::vector<std::vector<float>> rgb;  ///< per page, 3 floats per texel (0..255)
  std::vector<std::vector<float>> wgt;  ///< per page, 1 where a texel was baked, else 0
  std::uint64_t bakedTexels = 0;            ///< texels within the bake radius of a chart triangle
  std::uint64_t closestPointFallbacks = 0;  ///< baked texels where no ray hit was accepted
  std::uint64_t directTexels = 0;           ///< texels of reused charts taken from the source texture
  std::uint64_t insideTexels = 0;           ///< texels whose centre lies inside a chart triangle
};

/// Step 4: every texel within min(1, gutter/2) of a chart triangle takes the colour of the finer
/// mesh at the point it stands for (ray along +-normal, closest point as fallback; reused charts
/// with options.bakeReusedFromSource: the source texel directly where it is the chart's own).
BakedPages bakePages(const Mesh& simplified, const Finer& finer, const std::vector<Chart>& charts,
                     const Layout& layout, const std::vector<double>& faceDistance, const RetextureOptions& options);

// --- 5. fill, encode, output mesh (fill.cpp) ----------------------------------------------------

/// Step 5a: the unbaked texels of every page filled by push-pull, the page encoded as JPEG at
/// `jpegQuality`; the page buffers are released on the way.
std::vector<Texture> fillPages(BakedPages& baked, const pack::PackResult& packed, int jpegQuality);

/// Step 5b: the simplified mesh with one vertex per chart-local vertex (a representative
/// simplified vertex's position, the page UV in glTF convention), faceTexture = page,
/// faceChart = chart index, and the pages.
Mesh outputMesh(const Mesh& simplified, const std::vector<Chart>& charts, const Layout& layout,
                std::vector<Texture> pages);

}  // namespace citylod::retex::steps
