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
//
// The steps are in their own files (steps.h): charts.cpp, parameterization.cpp, layout.cpp,
// bake.cpp, fill.cpp; retexture() below runs them in order.
#include "stages/retexture/retexture.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "stages/retexture/steps.h"
#include "stages/retexture/surface_query.h"

namespace citylod {

namespace {

using namespace retex::steps;
using retex::SurfaceIndex;
using retex::TextureSampler;

/// Area-weighted median texel density of the finer mesh with its texture sizes taken from the
/// decoded images (they may be unknown, 0, in the Texture records).
double decodedTexelDensity(const Mesh& finer, const TextureSampler& sampler) {
  Mesh sized;  // only for density: a shallow copy of the size fields
  sized.positions = finer.positions;
  sized.indices = finer.indices;
  sized.uvs = finer.uvs;
  sized.faceTexture = finer.faceTexture;
  sized.textures.resize(finer.textures.size());
  for (std::size_t t = 0; t < finer.textures.size(); ++t) {
    sized.textures[t].width = std::uint32_t(sampler.images()[t].cols);
    sized.textures[t].height = std::uint32_t(sampler.images()[t].rows);
  }
  return medianTexelDensity(sized);
}

double secondsSince(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

}  // namespace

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
  if (S.triangleCount() == 0) return r;
  if (finer.triangleCount() == 0 || !finer.hasUvs()) {
    r.diagnostics.error("", "retexture: the finer mesh has no textured triangles");
    return r;
  }

  // --- 0. finer mesh: charts, density, BVH, decoded textures ------------------------------
  std::vector<std::uint32_t> sourceChart;
  r.stats.sourceCharts = computeUvCharts(finer, sourceChart);
  // A finer mesh whose padding holds its charts' fill already (ingest.fill_padding, rebuilt
  // atlases) is read as it is.
  TextureSampler sampler(finer, r.diagnostics, options.fillSourcePadding && !finer.texturesFilled);
  if (r.diagnostics.hasErrors()) return r;
  r.stats.finerTexelsPerMetre = decodedTexelDensity(finer, sampler);
  const double density = options.texelsPerMetre > 0 ? options.texelsPerMetre : options.densityRatio * r.stats.finerTexelsPerMetre;
  if (!(density > 0)) {
    r.diagnostics.error("", "retexture: no texel density given and none derivable from the finer mesh");
    return r;
  }
  SurfaceIndex finerIndex(finer);
  if (!finerIndex.ok()) {
    r.diagnostics.error("", "retexture: " + finerIndex.error());
    return r;
  }
  const Finer F{finer, sourceChart, r.stats.sourceCharts, sampler, finerIndex, 0.25 + 8.0 / density};

  // --- 1. charts ---------------------------------------------------------------------------
  ChartsResult charts = makeCharts(S, F, options);

  // --- 2. parameterization with split-on-failure ---------------------------------------------
  const auto tp = std::chrono::steady_clock::now();
  ParamResult param = parameterizeCharts(S, F, charts, std::move(charts.charts), density, options);
  r.stats.reuseRejected = param.reuseRejected;
  r.stats.splitCharts = param.splitCharts;
  r.stats.charts = param.charts.size();
  r.stats.paramSeconds = secondsSince(tp);
  for (const auto& c : param.charts)
    if (c.reused) {
      ++r.stats.reusedCharts;
      r.stats.reusedFaces += c.faces.size();
    }
  r.stats.lscmCharts = r.stats.charts - r.stats.reusedCharts;

  // --- 3. layout: scale to the density and pack ------------------------------------------------
  const Layout layout = layoutCharts(param.charts, density, options);
  if (!layout.error.empty()) {
    r.diagnostics.error("", "retexture: packing failed: " + layout.error);
    return r;
  }
  r.stats.texelsPerMetre = layout.density;
  r.stats.pages = layout.packed.pageSizes.size();
  r.stats.packPath = layout.packPath;
  r.stats.packNet = layout.packed.stats.netUtilization;
  r.stats.packNetBound = layout.packed.stats.netBound;

  // --- 4. bake -----------------------------------------------------------------------------
  const auto tb = std::chrono::steady_clock::now();
  BakedPages baked = bakePages(S, F, param.charts, layout, charts.faceDistance, options);
  r.stats.closestPointFallbacks = baked.closestPointFallbacks;
  r.stats.directTexels = baked.directTexels;
  r.stats.bakedTexels = baked.bakedTexels;

  // --- 5. fill, encode, output mesh ------------------------------------------------------------
  std::vector<Texture> pages = fillPages(baked, layout.packed, options.jpegQuality);
  for (const auto& ps : layout.packed.pageSizes) r.stats.texels += std::uint64_t(ps[0]) * std::uint64_t(ps[1]);
  r.stats.utilization = r.stats.texels ? double(baked.insideTexels) / double(r.stats.texels) : 0;
  r.stats.bakeSeconds = secondsSince(tb);
  r.mesh = outputMesh(S, param.charts, layout, std::move(pages));
  r.stats.seconds = secondsSince(t0);
  return r;
}

}  // namespace citylod
