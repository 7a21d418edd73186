// Colour: cross-tile colour balancing (issue 5). A pure core: no I/O, no store, no threads of its own.
//
// The engine calls it in four steps, never holding more than one tile pair in memory:
//
//   for each pair of adjacent tiles (a, b):            // bounded: two tiles
//     TileSampler sa(a), sb(b);
//     links.push_back({ia, ib, sampleBorder(sa, sb, options.border)});   // small: a few KB
//   gains = solveGraph(tileCount, links, options.graph);                 // global, tiny
//   for each tile t:                                   // bounded: one tile
//     corr = solveTileField(mesh_t, t, gains, links touching t, options.field);
//     applyCorrection(mesh_t, corr, options.apply);   // rewrites mesh_t.textures
//
// All colours are CIELAB (D65, L* 0..100). Grey textures are read as R=G=B and written back grey.
// See README.md for the method and the working set of each step.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <utility>
#include <vector>

#include "engine/core/diagnostics.h"
#include "engine/core/mesh.h"

namespace citylod::colour {

using Lab = std::array<float, 3>;

/// A point on a mesh surface: a triangle and barycentric weights of its three corners.
struct SurfacePoint {
  std::uint32_t triangle = 0;
  std::array<float, 3> bary{1.f / 3, 1.f / 3, 1.f / 3};
};

/// One pair of surface points that coincide geometrically, one on each tile, with the colour
/// each tile's own texture shows there.
struct BorderSample {
  SurfacePoint a, b;
  Lab labA{}, labB{};
  float distance = 0;  ///< metres between the two points
};

/// All sample pairs of one border. Empty when the tiles do not meet.
struct BorderSamples {
  std::vector<BorderSample> samples;
};

struct BorderOptions {
  double tolerance = 0.1;  ///< metres: two points closer than this coincide (CC overlap ~0.1-0.2 m)
  /// Where along each boundary edge samples go (fractions of the edge, 0..1). The seam metric
  /// uses a different set than balancing so that it does not grade the exact points it fitted.
  std::vector<float> edgeFractions{0.1f, 0.2f, 0.3f, 0.4f, 0.5f, 0.6f, 0.7f, 0.8f, 0.9f};
  bool sampleTriangleCentroids = true;  ///< also sample a's near-border triangle centroids (overlap case)
  /// Texels: colour is read this far from the sample point towards the triangle's UV centroid
  /// (at most half way), for textures whose charts have gutters that bleed into bilinear reads at
  /// the chart edge. 0 (default): read at the point itself (Mars: 1 texel inflates seam dE by 18%).
  float insetTexels = 0.0f;
};

/// A tile prepared for sampling: decoded textures and a closest-point grid over its triangles.
/// Working set: the decoded 8-bit textures plus ~40 bytes per triangle.
class TileSampler {
 public:
  /// `mesh` must outlive the sampler. Undecodable textures become diagnostics; their
  /// triangles read as "no colour" and are never sampled.
  explicit TileSampler(const Mesh& mesh);
  ~TileSampler();
  TileSampler(TileSampler&&) noexcept;
  TileSampler& operator=(TileSampler&&) noexcept;

  const Mesh& mesh() const;
  const Diagnostics& diagnostics() const;
  Box3 bounds() const;

  /// Bilinear colour at a surface point; false when its triangle has no readable texture.
  bool colourAt(const SurfacePoint& p, Lab& out) const;

  /// `p` moved `texels` towards its triangle's centroid in texture space (at most half way).
  SurfacePoint inset(const SurfacePoint& p, float texels) const;

  /// Closest point on this tile's surface to `q` within `maxDistance`; false if none.
  bool closestPoint(const std::array<double, 3>& q, double maxDistance, SurfacePoint& out,
                    double& distance) const;

  /// Triangles with at least one edge on the mesh boundary (positions welded exactly), and
  /// per triangle a bitmask of its boundary edges (bit e = edge from corner e to e+1).
  const std::vector<std::uint8_t>& boundaryEdgeMask() const;

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

/// Pairs of coinciding surface points on the shared border of two tiles: points on a's boundary
/// edges (and, for overlapping tiles, a's triangle centroids) whose closest point on b lies
/// within `tolerance`. Deterministic. Output size: O(boundary edges of a near b).
BorderSamples sampleBorder(const TileSampler& a, const TileSampler& b, const BorderOptions& options = {});
/// Convenience: builds both samplers.
BorderSamples sampleBorder(const Mesh& a, const Mesh& b, double tolerance, const BorderOptions& options = {});

/// Which sample pairs of a border the solves use: those whose per-channel Lab difference lies
/// within `k` robust standard deviations (1.4826 MAD, at least `floor` Lab units) of the border's
/// median difference. Two tiles' source photos rarely agree everywhere in an overlap strip
/// (facades, moving objects, chart gutters read at chart edges): those pairs are outliers that
/// would bend the tile-wide gains (used by momentsOf, hence the graph solve). The field and band
/// solves and the seam metric use all samples.
std::vector<char> inlierMask(const BorderSamples& samples, double k = 3.0, double floor = 1.0);

/// Low-frequency correction of one tile, in two parts applied in this order:
///  1. per sRGB channel c (R, G, B), an affine map in log space (a gamma and a gain):
///     X = log(v + d) - P,  X' = rgbGamma[c] * X + rgbLogGain[c],  v' = exp(X' + P) - d
///     (d = kLogDelta, P = log(0.5 + d)); exactly the inverse of v' = k v^gamma up to d;
///  2. per Lab channel c, x' = gain[c] * (x - pivot[c]) + pivot[c] + offset[c] with pivot (50, 0, 0).
struct GainOffset {
  std::array<double, 3> gain{1, 1, 1};
  std::array<double, 3> offset{0, 0, 0};
  std::array<double, 3> rgbGamma{1, 1, 1};
  std::array<double, 3> rgbLogGain{0, 0, 0};
  Lab apply(const Lab& x) const;
  /// Part 1 on one sRGB channel value in 0..1 (clamped).
  float applyRgb(std::size_t channel, float v) const;
  bool hasRgb(double eps = 1e-6) const;
  bool identity(double eps = 1e-6) const;
};
inline constexpr double kLogDelta = 0.02;

/// Bumped when balancing's output changes for the same options (2: log-RGB gamma/gain model,
/// outlier rejection, border band solve). Part of the colour stage's config hash, so a store
/// balanced by an older version balances again on resume.
inline constexpr int kColourAlgorithmVersion = 2;

/// One edge of the colour graph.
struct BorderLink {
  std::uint32_t tileA = 0, tileB = 0;  ///< indices of the two tiles; samples' `a` lies on tileA
  BorderSamples samples;
};

struct GraphOptions {
  /// LabGainOffset: per tile and Lab channel a gain (pulled to 1 by gainWeight) and offset. LogRgb: per tile
  /// and sRGB channel an affine map of log(v) (GainOffset part 1: a gain and a gamma, which is what
  /// camera exposure, tone curve and white balance differences are), pulled weakly to identity by
  /// logGainWeight and anchored per connected component so that the mean gamma and the mean log
  /// gain over its tiles stay 1 and 0 (the production keeps its mean colour; without an anchor
  /// every gamma would collapse towards 0, all tiles flat).
  /// Auto (default): LogRgb when any border's samples carry colour (a*, b* not all 0), else
  /// LabGainOffset. Measured: LogRgb on the grey Mars set flattens detail (high-pass SSIM min 0.90
  /// against 0.96), LabGainOffset on production5's perturbation (3 tiles) leaves ΔE 3.9 to the clean
  /// textures against 3.2 (stages/colour/README.md).
  enum class Model { Auto, LabGainOffset, LogRgb };
  Model model = Model::Auto;
  double logGainWeight = 0.3;  ///< LogRgb: pull of each gamma to 1, relative to a border (weight 1)
  /// Weight pulling each gain to 1, in (L* units)^2 per unit of gain deviation squared, relative to a
  /// border (each border weighs 1 in total, whatever its sample count). Large: prefer offsets,
  /// which keep the detail's contrast (what the high-pass SSIM measures).
  double gainWeight = 1000;
  double offsetWeight = 1e-4;  ///< weight pulling each offset to 0 (per L* unit squared); anchors the solve
  bool solveGains = true;      ///< false: offsets only
  std::size_t minSamples = 4;  ///< borders with fewer sample pairs are ignored
};

/// Least squares over all border sample pairs (Eigen sparse, SimplicialLDLT): tile gains and
/// offsets that make both sides of every border agree, regularised towards identity. A tile with
/// no border keeps the identity. Deterministic. Working set: O(tiles + samples).
std::vector<GainOffset> solveGraph(std::size_t tileCount, const std::vector<BorderLink>& links,
                                   const GraphOptions& options = {});

/// The sums one border contributes to the graph solve's normal equations, per Lab channel, with
/// X = x - pivot: count, sum XA, sum XB, sum XA^2, sum XB^2, sum XA XB. Lets the engine drop a
/// border's samples after sampling it (the graph solve then needs O(borders) memory).
struct LinkMoments {
  std::uint32_t tileA = 0, tileB = 0;
  double count = 0;
  std::array<std::array<double, 5>, 3> sums{};  ///< [channel][XA, XB, XA^2, XB^2, XA*XB]
  /// The same sums of X = log(v + kLogDelta) - log(0.5 + kLogDelta), v the sRGB channel (R, G, B).
  std::array<std::array<double, 5>, 3> logSums{};
};
LinkMoments momentsOf(const BorderLink& link);

/// solveGraph on border moments: the same normal equations, so the same result up to rounding.
std::vector<GainOffset> solveGraph(std::size_t tileCount, const std::vector<LinkMoments>& links,
                                   const GraphOptions& options = {});

/// What the vertex field could not fit at one border sample (the texture varies faster along a
/// border than the mesh's vertices do): splatted in texture space around the sample.
struct Splat {
  SurfacePoint at;
  Lab residual{};
};

/// Per-tile result: the low-frequency part, an offset field on the mesh vertices, and the
/// border residual splats.
struct TileCorrection {
  GainOffset lowFrequency;
  std::vector<Lab> vertexOffset;  ///< one per mesh vertex (wedge); equal on welded wedges
  std::vector<Splat> splats;      ///< empty when FieldOptions::splatResidual is off
  bool identity() const;
};

struct FieldOptions {
  double dataWeight = 8;      ///< weight of a border sample's target against one mesh edge's smoothness
  /// Screening length, metres: the offset field decays towards 0 over about this distance from
  /// the border. 0: a quarter of the tile's larger horizontal extent.
  double falloff = 0;
  double strength = 1;        ///< 0..1: fraction of the correction applied (graph and field)
  bool splatResidual = true;  ///< also correct what the vertex field leaves at the border samples
};

/// Solves the screened Poisson offset field on one tile (welded vertices, uniform edge weights,
/// vertex-area screening): at each border sample the target is the mean of both sides after the
/// graph solve minus this side. `links` may hold any links; only those touching `tile` are used.
/// Working set: O(vertices + edges) for the sparse factorisation of one tile.
TileCorrection solveTileField(const Mesh& mesh, std::uint32_t tile, const std::vector<GainOffset>& graph,
                              const std::vector<const BorderLink*>& links, const FieldOptions& options = {});

struct ApplyOptions {
  int jpegQuality = 95;  ///< re-encoding quality of JPEG textures (PNG stays PNG, WebP -> JPEG)
  /// Full-resolution chroma (4:4:4) in re-encoded JPEG textures. false: 2x2 subsampled (4:2:0).
  /// Balancing is one more generation before the LOD build and export re-encode; subsampling the
  /// chroma of an already subsampled and upsampled texture again blurs it again.
  bool jpegChroma444 = false;
  /// Texels: Gaussian sigma of the residual splats (normalised convolution, faded to 0 about
  /// 3 sigma from the border). Splats only reach texels of the sample triangle's chart when
  /// Mesh::faceChart is set.
  double splatSigma = 0.7;
  /// Texels: the border band solve (least-squares per-texel offsets that make the bilinear read at
  /// every border sample carry its target exactly, fading to 0 over this many texels beyond the
  /// samples' footprints). Negative: splat the residuals instead (splatSigma).
  int bandTexels = 3;
  double bandDataWeight = 100;  ///< weight of a sample's fit against one texel pair's smoothness
  double bandScreening = 0.05;  ///< pull of each band texel towards 0 (per texel)
};

/// Rewrites the textures of `mesh` with the correction: every texel gets the low-frequency part plus
/// the vertex offsets interpolated over the triangle covering it in UV space; texels no triangle
/// covers get the nearest covered texel's offset. Textures of an identity correction keep their
/// bytes. Working set: one decoded texture as float Lab (12 bytes/texel) plus a 4-byte label map.
Diagnostics applyCorrection(Mesh& mesh, const TileCorrection& correction, const ApplyOptions& options = {});

/// Options of the whole stage, grouped.
struct ColourOptions {
  bool enabled = true;
  BorderOptions border;
  GraphOptions graph;
  FieldOptions field;
  ApplyOptions apply;
};

/// Pairs (i < j) of tiles whose bounds, grown by `tolerance`, overlap: the candidate borders.
/// Sorted; O(n log n + pairs) by a sweep over x.
std::vector<std::pair<std::uint32_t, std::uint32_t>> candidatePairs(const std::vector<Box3>& bounds, double tolerance);

/// Reference driver of step 1 over a tile reader callback (the engine replaces it with flow-graph
/// nodes): samples every candidate border, holding at most `cacheTiles` decoded tiles at once
/// (pairs are visited in order of their first tile). Links with no samples are dropped.
std::vector<BorderLink> collectBorders(const std::vector<Box3>& bounds,
                                       const std::function<Mesh(std::uint32_t)>& readTile,
                                       const BorderOptions& options = {}, std::size_t cacheTiles = 16);

/// Steps 3 and 4 for one tile: solveTileField then applyCorrection. Returns the correction used.
TileCorrection balanceTile(Mesh& mesh, std::uint32_t tile, const std::vector<GainOffset>& graph,
                           const std::vector<BorderLink>& links, const ColourOptions& options,
                           Diagnostics* diagnostics = nullptr);

}  // namespace citylod::colour
