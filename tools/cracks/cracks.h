// `citylod cracks TILESET`: the crack report and the geometric-error honesty check of issue 6.
//
// Both work on the decoded content of a tileset (tools/check loadTileMeshes: Draco decoded, glTF
// node transforms and Y-up to Z-up applied), in the frame of the root tile (dataset frame, metres).
//
// Cracks: per depth, every tile's open-border vertices (edges used by one triangle, vertices
// welded by position) that lie inside a same-depth neighbour's box (expanded by boxTolerance)
// must have a twin vertex in that neighbour within matchTolerance plus the two tiles' Draco
// position quantization (sqrt(3)/2 step each). The gap of a vertex without twin is its distance
// to the neighbour's surface. Pairs where either tile is a leaf (finest level, the input's own
// tiles) are reported apart and do not fail the check: ContextCapture leaves overlap their
// neighbours by 10-20 cm and share no vertices (unless the build stitched them, stages/stitch).
// A vertex without twin whose gap exceeds holeDistance faces a hole of the neighbour (the
// neighbour has no geometry there to join): counted apart as facingHole, not as a crack.
//
// Geometric error: for each tile with content that is not a leaf, the sampled Hausdorff
// distance between its mesh and the finest input over its footprint, i.e. the leaves below it
// (their own overlaps and skirts included, the neighbours' not): tile -> leaves (tileToLeaves)
// and leaves -> tile (leavesToTile), each from the mesh's vertices (at most 2 x errorSamples,
// strided) plus errorSamples area-uniform points. A tile is flagged (dishonest) when its declared
// geometricError < max(tileToLeaves, leavesToTile). Also counts geometricError increases from
// parent to child. This is an implementation independent of the one the LOD stage uses to set
// the errors (stages/lod/hausdorff: Embree); `citylod inspect --check-error` runs it alone.
#pragma once

#include <array>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "engine/core/diagnostics.h"

namespace citylod::cracks {

struct CracksOptions {
  double matchTolerance = 1e-3;     ///< metres a twin may lie from the vertex, beyond quantization
  bool quantizationAllowance = true;///< add sqrt(3)/2 * (stepA + stepB) to matchTolerance
  double boxTolerance = 0.05;       ///< metres boxes are expanded by for "touching" and "on the boundary"
  /// metres: a vertex without twin whose distance to the neighbour's surface is larger faces a
  /// hole of the neighbour (no geometry there to join, an input property): counted apart
  /// (facingHole), not as a crack. 0 = every vertex without twin is a crack.
  double holeDistance = 5.0;
  std::size_t worstPairs = 10;      ///< worst pairs listed per depth
  bool checkCracks = true;          ///< run the crack check
  bool checkError = true;           ///< run the geometric-error honesty check
  std::size_t errorSamples = 20000; ///< surface samples per tile and direction (plus the tile's vertices, capped)
  std::uint32_t seed = 1;           ///< sampling seed (deterministic)
};

struct PairStat {
  std::string a, b;                 ///< TileVisit::where of the two tiles
  bool leafPair = false;            ///< either tile is a leaf
  std::size_t checked = 0;          ///< border vertices of either tile tested against the other
  std::size_t withoutTwin = 0;      ///< ... farther than the allowed twin distance from every vertex of the other
  std::size_t facingHole = 0;       ///< ... of those, farther than holeDistance from the other's surface (not in withoutTwin)
  std::size_t beyondMatchTolerance = 0;  ///< ... farther than matchTolerance alone (quantization not allowed)
  double maxTwinDistance = 0;       ///< largest distance from a checked vertex to the other tile's nearest vertex
  double maxGap = 0;                ///< largest distance from a vertex without twin to the other tile's surface
  double maxHoleGap = 0;            ///< largest such distance of a vertex facing a hole
  /// Where the first vertices without twin are (the tiles' common frame, as the tileset places
  /// them; at most kWhereWithoutTwin a pair), to find them in a viewer or a mesh dump.
  std::vector<std::array<double, 3>> withoutTwinAt;
};
inline constexpr std::size_t kWhereWithoutTwin = 8;

struct CrackTotals {
  std::size_t pairs = 0, checked = 0, withoutTwin = 0, beyondMatchTolerance = 0, facingHole = 0;
  double maxTwinDistance = 0, maxGap = 0, maxHoleGap = 0;
};

struct DepthStat {
  int depth = 0;                    ///< 1 = root
  std::size_t tiles = 0;            ///< tiles with content at this depth
  std::size_t leaves = 0;           ///< ... of which leaves
  double positionStep = 0;          ///< largest Draco position quantization step of the depth, metres
  CrackTotals rebuilt;              ///< pairs of two non-leaf tiles: must be crack-free
  CrackTotals leaf;                 ///< pairs with a leaf: reported, not failed
  std::vector<PairStat> worst;      ///< worst pairs (by withoutTwin, then maxGap)
};

struct ErrorStat {
  std::string tile;                 ///< TileVisit::where
  int depth = 0;
  double declared = 0;              ///< geometricError in tileset.json
  double tileToLeaves = 0;          ///< sampled one-sided Hausdorff, tile mesh -> leaves within its box
  double leavesToTile = 0;          ///< sampled one-sided Hausdorff, leaves within its box -> tile mesh
  std::size_t samples = 0;          ///< samples of the tile -> leaves direction
  std::size_t backSamples = 0;      ///< samples of the leaves -> tile direction
  std::size_t leaves = 0;           ///< leaf tiles below
  bool flagged = false;             ///< declared < measured()
  /// Folds: area samples of the tile (errorSamples, a generator of their own) whose triangle's
  /// normal points against the normal of the leaves' triangle closest to the sample (a triangle
  /// the simplifier turned over; also a thin double layer below, so a measurement, not a check).
  std::size_t foldSamples = 0, folded = 0;
  double measured() const { return tileToLeaves > leavesToTile ? tileToLeaves : leavesToTile; }
};

struct ErrorIncrease {
  std::string parent, child;        ///< TileVisit::where
  double parentError = 0, childError = 0;
};

struct CracksReport {
  Diagnostics diagnostics;          ///< loading errors (the tileset checker's) and warnings
  std::size_t tiles = 0, contents = 0;
  std::vector<DepthStat> depths;
  std::vector<ErrorStat> errors;    ///< one per non-leaf tile with content (checkError)
  std::size_t errorFlagged = 0;     ///< tiles whose declared error < measured()
  std::size_t errorIncreases = 0;   ///< parent -> child geometricError increases
  std::vector<ErrorIncrease> increases;  ///< the first worstPairs of them
  double worstErrorRatio = 0;       ///< max measured() / declared
  bool cracksOk = true;             ///< no rebuilt pair has a vertex without twin
  bool errorOk = true;              ///< nothing flagged, no increase
  nlohmann::json json;
  std::string text;
  int exitCode = 0;                 ///< 0 ok, 1 cracks or dishonest error, 2 the tileset did not load
};

/// Loads `tilesetPath` (tileset.json) and measures cracks (and, with options.checkError, the
/// geometric-error honesty).
CracksReport runCracks(const std::string& tilesetPath, const CracksOptions& options = {});

}  // namespace citylod::cracks
