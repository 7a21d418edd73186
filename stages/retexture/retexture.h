// Texture reconstruction for a simplified mesh ("texture: rebuild"), and the texture-fidelity
// metric that scores it.
//
//   retexture(simplified, finer):
//     1. charts    every simplified face takes the finer chart it covers most (closest-point
//                  votes of a few points per face; a finer chart = connected component of the
//                  finer mesh in UV space, per texture); edge-connected faces of one source
//                  chart form a new chart; small charts are merged into neighbours while the
//                  union stays a flat-enough disc.
//     2. param.    with reuseSourceUv (off by default), a chart of one source chart first
//                  tries that chart's own UVs (vertices projected onto it, source UVs
//                  interpolated, one uniform scale to the density); otherwise, or when that
//                  map is not clean, LSCM per chart (two pinned vertices, Eigen sparse solve),
//                  scaled to the texel density; a chart with a flipped triangle, a self-overlap
//                  or too much stretch is split back to its source charts, then to single
//                  triangles.
//     3. pack      charts (triangles in texels) are placed on atlas pages.
//     4. bake      every texel within half the gutter of a chart triangle gets the colour of
//                  the finer mesh at the point it stands for (ray along the face normal, both
//                  ways, nearest hit; closest point as fallback), area-filtered in the
//                  finer texture (the mean of up to 4 x 4 bilinear lookups over the texel's
//                  footprint there); the rest of the page is filled by push-pull; JPEG.
//
// The input is never modified; stages own no threads (nested tbb::parallel_for only).
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "engine/core/diagnostics.h"
#include "engine/core/mesh.h"
#include "stages/pack/pack.h"
#include "stages/retexture/segment.h"

namespace citylod {

struct RetextureOptions {
  /// Texels per metre of surface on the new atlas. 0 = derive from the finer mesh: densityRatio
  /// times its area-weighted median density.
  double texelsPerMetre = 0;
  /// With texelsPerMetre 0: the new atlas' density over the finer mesh's (0.5: one level
  /// coarser is seen from twice as far).
  double densityRatio = 0.5;
  /// Upper bound on the total page texels (all pages, w*h summed); the density is lowered
  /// until the atlas fits. 0 = no bound.
  std::uint64_t maxTexels = 0;
  std::uint32_t maxAtlasSize = 4096;  ///< pixels per page side
  int gutter = 2;                     ///< texels of free space around every chart (>= 1)
  int jpegQuality = 90;               ///< 1..100, quality of the encoded pages
  /// Largest stretch allowed in a chart: per triangle max(sigma_max, 1/sigma_min) of the
  /// 3D-to-UV map after the chart is scaled to preserve its total area (1 = isometric).
  /// Charts above it are split. Default 2: texel density within a factor 2 inside a chart.
  double maxChartDistortion = 2.0;
  /// Source-UV reuse: a chart whose faces all voted for one source chart takes that chart's
  /// UVs (each vertex projected onto the source chart's faces, the source UVs interpolated
  /// there, extended over the face's plane past the chart's border), uniformly scaled to the
  /// level's density; kept only when clean (no flipped or degenerate triangle, no
  /// self-overlap, stretch <= maxChartDistortion, every vertex within its bound of the source
  /// chart: its distance to the finer surface plus its longest chart edge), else LSCM.
  /// Default off: on production5 it changes nothing measurable with the ray bake (surface
  /// PSNR -0.01..0 dB, 0.3-0.9% more page texels; README.md, "Source-UV reuse").
  bool reuseSourceUv = false;
  /// Reused charts: a texel whose source UV (the reused map, inverted) lands on a texel of its
  /// own source chart takes the bilinear source colour there directly (no surface query, the
  /// source texel layout resampled); the others, and every texel when false, are baked by
  /// the ray / closest-point path. Default off: -0.04..0 dB on production5 (README.md).
  bool bakeReusedFromSource = false;
  /// Charts of fewer faces than this are merged into an edge neighbour when the union stays
  /// within `mergeNormalDegrees` of its mean normal (0 = no merging: pure source charts).
  std::uint32_t mergeBelowFaces = 64;
  /// Where charts come from: "source" = each face votes for the finer chart it covers and
  /// edge-connected faces of one vote form a chart (then the small ones merge, see above);
  /// "grow" = charts grown on the simplified mesh itself (retex::growCharts,
  /// stages/retexture/segment.h: smoothed-normal cone, curvature budget, compactness and seam
  /// length, discs only), the source charts ignored; a grown chart that fails the checks is
  /// split where its map fails (the failed faces peeled off, else two breadth-first halves).
  std::string charts = "source";
  retex::SegmentOptions segment;  ///< charts: grow
  double mergeNormalDegrees = 50;     ///< degrees, normal cone half angle for merged charts
  int votesPerFace = 4;               ///< closest-point samples per face for the chart vote (1..7)
  /// Texels of the new atlas: a bake ray along the face normal (both ways) may travel twice
  /// the face's distance to the finer surface (largest at its vote points and corners) plus
  /// this many texels; a texel no ray reaches takes the closest point.
  double rayReachTexels = 2.0;
  /// Bake filter: a texel takes the mean of up to this many x this many bilinear lookups spread
  /// over its footprint in the finer texture (TextureSampler::sampleFootprint; at the usual
  /// half density 2 x 2), 1 = one bilinear lookup at its centre (aliases when minifying).
  int bakeFootprintTaps = 4;
  /// Refill the finer textures' padding (texels no finer face reads) by push-pull before
  /// sampling, so bilinear lookups at the finer charts' borders do not pull in black.
  bool fillSourcePadding = true;
  /// Chart placement: "atlas" = stages/pack, the hybrid rectangle/polygon packer with rotated
  /// templates (its GPU path when `useGpu`, built with CUDA and a device present: the same
  /// placements either way); "shelf" = chart boxes on shelves (fast, about a quarter less dense).
  std::string packer = "atlas";
  bool useGpu = true;
  /// With packer "atlas": packs the charts instead of pack::packCharts when set (the engine's
  /// pack queue, engine/pack_queue.h); must return what packCharts would.
  std::function<pack::PackResult(const std::vector<pack::Chart>&, const pack::PackOptions&)> pack;
};

struct RetextureStats {
  std::uint64_t charts = 0;           ///< charts after splitting
  std::uint64_t sourceCharts = 0;     ///< UV charts found in the finer mesh
  std::uint64_t splitCharts = 0;      ///< charts that failed the LSCM checks and were split
  std::uint64_t reusedCharts = 0;     ///< final charts that kept their source chart's UVs (reuseSourceUv)
  std::uint64_t lscmCharts = 0;       ///< final charts parameterized by LSCM (charts - reusedCharts)
  std::uint64_t reuseRejected = 0;    ///< reuse attempts that failed the checks (fell back to LSCM)
  std::uint64_t reusedFaces = 0;      ///< faces in reused charts
  std::uint64_t pages = 0;            ///< atlas pages
  std::uint64_t texels = 0;           ///< page texels, all pages
  std::uint64_t bakedTexels = 0;      ///< texels that took a colour from the finer mesh
  std::uint64_t closestPointFallbacks = 0;  ///< baked texels where no ray hit was accepted
  std::uint64_t directTexels = 0;     ///< baked texels of reused charts taken from the source texture directly
  double utilization = 0;             ///< chart texels (centre inside a triangle) / page texels
  double packNet = 0;                 ///< the placement's net utilization (stages/pack PackStats::netUtilization; 0 on the shelf path)
  double packNetBound = 0;            ///< its bound whatever the packing (PackStats::netBound)
  double texelsPerMetre = 0;          ///< density used
  double finerTexelsPerMetre = 0;     ///< area-weighted median density of the finer mesh
  double seconds = 0;                 ///< wall time of retexture()
  double bakeSeconds = 0;             ///< wall time of the bake step
  double paramSeconds = 0;            ///< wall time of the parameterization step (reuse, LSCM, splits)
  std::string packPath = "shelf";     ///< chart placement that ran: "shelf", "stages/pack (CPU)" or "stages/pack (GPU)"
};

struct RetextureResult {
  /// The simplified positions with new wedge UVs (glTF convention), faceTexture = page,
  /// faceChart = new chart id, textures = the new JPEG pages. Empty on error.
  Mesh mesh;
  Diagnostics diagnostics;
  RetextureStats stats;
};

/// Rebuilds the texture of `simplified` (positions + indices; its UVs and textures are
/// ignored) from `finer` (the textured source, e.g. the merged children), same frame.
/// Deterministic: the output does not depend on the thread count.
/// Worst-case working set: finer textures decoded (w*h*3 each) + the new pages as floats
/// (w*h*16 each) + about 200 bytes per finer triangle (BVH) and 300 per simplified triangle.
RetextureResult retexture(const Mesh& simplified, const Mesh& finer, const RetextureOptions& options);

/// Face ids of the finer mesh's UV charts: faces of one texture joined across edges whose two
/// ends carry equal UVs (bit-exact). Ids are 0..n-1 in first-face order. Returns n.
std::uint32_t computeUvCharts(const Mesh& mesh, std::vector<std::uint32_t>& faceChart);

/// Area-weighted median texel density (texels per metre) of a textured mesh; 0 if none.
double medianTexelDensity(const Mesh& mesh);

struct FidelityOptions {
  std::uint32_t samples = 200000;  ///< surface samples on the candidate (area-uniform)
  std::uint64_t seed = 1;          ///< sample positions are a fixed function of this
  /// Metres: closest-point search radius tried first (speed only; the unbounded search
  /// follows when nothing is that near, so the result does not depend on it).
  double nearRadius = 0.5;
};

struct FidelityResult {
  double psnr = 0;          ///< dB over RGB, 8-bit peak; +inf when identical
  double rmse = 0;          ///< 0..255
  double meanAbs = 0;       ///< 0..255, mean absolute difference per channel
  double meanDistance = 0;  ///< metres, candidate sample to closest reference point
  std::uint64_t samples = 0;
  Diagnostics diagnostics;
};

/// Texture fidelity of `candidate` (a retextured or downscaled mesh) against `reference` (the
/// finer textured mesh): area-uniform samples on the candidate surface; the candidate colour
/// (bilinear in its texture) against the reference colour at the closest reference point.
FidelityResult measureTextureFidelity(const Mesh& candidate, const Mesh& reference,
                                      const FidelityOptions& options = {});

}  // namespace citylod
