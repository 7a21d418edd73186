// LOD pyramid, first version: a parent node is its children merged and simplified.
#pragma once

#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "engine/core/diagnostics.h"
#include "engine/core/mesh.h"
#include "engine/core/node.h"
#include "stages/ingest/ingest.h"
#include "stages/lod/hausdorff.h"
#include "stages/pack/pack.h"
#include "stages/simplify/simplify.h"

namespace citylod {

/// Bumped when buildParent's output changes for the same options (2: geometricError from the
/// sampled Hausdorff distance; 4: the rebuild bake's area filter, lod.bake_taps). Meant for
/// the lod stage's config hash, so that stores built by an older version redo their parents
/// on resume. 5: small connected pieces kept (lod.keep_pieces_below). 6: lod.charts grow
/// rewritten (smoothed cones, curvature budget, verified merges) and the default. 7: grown
/// charts that fail LSCM's checks retried with reweighted ARAP; verified merges of charts of
/// any size, 16 rounds. 8: LSCM's normal equations assembled directly, ARAP's rotations
/// without trigonometry and its passes stopped when the third still folds (0.76x the lod CPU).
/// 9: a finer mesh whose padding is filled already (Mesh::texturesFilled) is not filled again.
/// 10: ARAP's rotations normalized by sqrt instead of hypot (maps equal up to rounding).
/// 11: lod.target_ratio's heights count from the tree's leaves (the re-cut's cells when it ran:
/// it may cut coarser than the plan's frame, which gave the levels above the wrong ratio).
/// 12: a footprint side with no node across it (the tree's outer edge, no input there) is
/// simplified freely (buildParent's freeSides); the simplifier refuses a collapse that would take
/// a locked vertex's last triangle (it vanished from the output).
/// 13: the simplifier's aspect check refuses a bad new triangle only if it is worse than the
/// worst triangle of the collapsed vertex's one-ring too (slivers froze re-tiled inputs' tops);
/// a vertex on no open edge that lies exactly on a side with a neighbour, its triangles all on
/// the node's side, is locked (lockFootprintBorder: closed by a sliver in the side plane).
/// 14: the sampled Hausdorff distance takes a second pass of as many points on the faces where a
/// sample came within half of the max (declared errors up to 18% low on relaxed Mars builds).
inline constexpr int kLodAlgorithmVersion = 14;

struct LodOptions {
  /// "downscale": keep chart UVs, children's atlases halved (the classic baseline; simplification
  /// stalls on chart soup). "rebuild": simplify ignoring UV seams and rebuild the texture from
  /// the children (stages/retexture), half the children's texel density.
  std::string texture = "rebuild";
  double targetRatio = 0.25;          ///< parent triangles / sum of children's triangles
  /// Per level, from the finest up: entry h-1 is the ratio of the parents h levels above the
  /// frame's leaf level; heights beyond the list use targetRatio. Empty: targetRatio everywhere.
  /// Default `lod.target_ratio: [0.8, 0.8, 0.25]`: the two levels above the leaves stay close
  /// to them in geometry (their geometric errors small, so a viewer stops there instead of
  /// fetching leaves; their textures still halve in density), the levels above shrink fast
  /// (bench/quality/RESULTS-viewer.md).
  std::vector<double> targetRatioByHeight{0.8, 0.8};
  double ratioAt(int height) const {
    return height >= 1 && std::size_t(height) <= targetRatioByHeight.size() ? targetRatioByHeight[std::size_t(height) - 1]
                                                                            : targetRatio;
  }
  /// Connected pieces of fewer faces than this (a lamp post, a cable, a floating fragment)
  /// are kept as they are instead of simplified away: erased, each would set the parent's
  /// geometric error by its own size (stages/simplify lockSmallComponents). 0 = off.
  std::uint32_t keepPiecesBelow = 64;
  std::uint32_t maxAtlasSize = 4096;  ///< pixels per side of a parent atlas page
  /// metres: open-border vertices this close to a footprint side, or outside it, are locked.
  /// ContextCapture tiles overrun their cut planes by up to ~0.17 m (production5), so 0.25.
  double borderTolerance = 0.25;
  /// Largest simplification error per level, as a fraction of the node's footprint side
  /// (0.005: 1 m on a 200 m node). Seam-keeping simplification stalls long before the
  /// target on chart soup; this bound stops it accepting very costly collapses there.
  double maxErrorFraction = 0.005;
  /// texture: rebuild: the open borders on the footprint's sides are decimated too, the same way
  /// on both nodes of a side (stages/simplify planFootprintBorder: one vertex kept per cell of the
  /// side's plane as large as the level's error bound, the rest collapsed along the border). Off:
  /// every side vertex stays locked, so every level keeps its leaves' border resolution. Needs
  /// the merge pass off (a config error otherwise).
  bool simplifyBorders = false;
  int jpegQuality = 80;               ///< 1..100 for the rebuilt atlases (seen minified through mip levels)
  /// Chart placement of rebuilt atlases: "atlas" (stages/pack, GPU when present) or "shelf".
  std::string packer = "atlas";
  /// Rebuilt atlases: a chart of one source chart keeps that chart's UVs, scaled, when the map
  /// is clean (RetextureOptions::reuseSourceUv), else LSCM. Off by default (measured no better).
  bool reuseSourceUv = false;
  /// lod.charts grow: verified merges may join across one edge, a seam inside the chart
  /// (RetextureOptions::segment.hingeMerges). Off by default (more faces per chart, not fewer bytes).
  bool chartHinges = false;
  /// Rebuilt atlases: "grow" (charts grown on the simplified mesh, RetextureOptions::charts; the
  /// default since 2026-12-24: 20-24% fewer bytes per view at higher PSNR in the viewer benchmark)
  /// or "source" (from the finer mesh's charts).
  std::string charts = "grow";
  /// Rebuilt atlases: the bake's area filter, up to bakeTaps x bakeTaps bilinear lookups over a
  /// texel's footprint in the finer texture (RetextureOptions::bakeFootprintTaps); 1 = one.
  int bakeTaps = 4;
  /// Rebuilt atlases: a parent's texel density over its children's (RetextureOptions::
  /// densityRatio); 0.5 = one level coarser is seen from twice as far.
  double texelDensityRatio = 0.5;
  /// The pack queue (engine/pack_queue.h): "auto" = when the GPU path is available, "on",
  /// "off". Batching never changes a placement (not in the stage hash).
  std::string packQueue = "auto";
  /// Set by the engine (not a config key): packs a rebuilt atlas's charts in place of
  /// pack::packCharts (RetextureOptions::pack).
  std::function<pack::PackResult(const std::vector<pack::Chart>&, const pack::PackOptions&)> pack;
};

struct LodResult {
  Mesh mesh;
  NodeInfo info;
  SimplifyResult simplify;
  HausdorffResult hausdorff;  ///< sampled: parent -> merged children (forward), children -> parent
  double hausdorffSeconds = 0;  ///< wall time of that measurement
  /// lod.simplify_borders: open positions on the footprint's sides, those planned away, and of
  /// those the ones no allowed collapse removed (each a possible T-junction with the neighbour).
  std::uint64_t borderPositions = 0, borderRemoved = 0, borderLeft = 0;
  std::uint64_t borderUnchecked = 0;  ///< removed without the one-ring checks (SimplifyResult)
  std::string packPath;         ///< rebuilt atlas: the chart placement that ran (RetextureStats::packPath)
  /// Rebuilt atlas (texture: rebuild): its charts, page texels and the placement's net utilization
  /// with its bound (RetextureStats); zero otherwise.
  struct Atlas {
    std::uint64_t charts = 0, pages = 0, texels = 0;
    double net = 0, netBound = 0, coverage = 0;
  } atlas;
  Diagnostics diagnostics;
};

/// Builds the parent `key` from its existing children (their NodeInfo and Mesh); its target ratio
/// is options.ratioAt(frame.leafLevel - key.level), so `frame.leafLevel` is the tree's leaves' level.
/// Worst-case working set: the children's meshes with decoded textures, twice.
/// `freeSides` (1 minX, 2 maxX, 4 minY, 8 maxY of the footprint): sides with no node across them at
/// this level (the tree's outer edge, or no input there), whose border is simplified freely: no
/// neighbour to crack against.
LodResult buildParent(const TileKey& key, std::vector<std::pair<NodeInfo, Mesh>> children,
                      const QuadtreeFrame& frame, const LodOptions& options, std::uint8_t freeSides = 0);

/// `leaf` re-atlased from its own textures (export.rebake_leaves): charts grown on it (options'
/// chart and pack settings), baked from it at its own texel density, the page texels at most its
/// own; `atlas` gets the new atlas' figures. A leaf without textures, or whose re-atlas fails
/// (a warning in `diagnostics`), comes back as it is.
Mesh rebakeLeaf(const Mesh& leaf, const LodOptions& options, Diagnostics& diagnostics, LodResult::Atlas* atlas = nullptr);

/// Estimated working bytes for building a parent from children of the given sizes.
std::size_t estimateParentBytes(const std::vector<NodeInfo>& children);

}  // namespace citylod
