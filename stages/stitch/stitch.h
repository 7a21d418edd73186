// Border stitching of the leaf tiles (issue 6): every leaf is clipped to its quadtree cell and
// the borders that neighbouring leaves share are made identical, vertex for vertex, bit for bit.
// See README.md for the method. Pure functions of meshes and small records; the out-of-core,
// resumable driver over the store is engine/stitch_phase.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "engine/core/mesh.h"
#include "engine/core/tile_key.h"
#include "stages/ingest/ingest.h"

namespace citylod::stitch {

/// Bumped when the output changes for the same options (goes into the stage hashes).
/// 2: sides that face no other leaf are not clipped (their overrun stays).
inline constexpr int kStitchAlgorithmVersion = 2;

struct StitchOptions {
  bool enabled = false;     ///< `stitch.enabled`
  /// `stitch.tolerance` (metres): in the side plane, a vertex of one side is joined to the other
  /// side's border when that border passes within this distance (else it stays as it is, facing
  /// a hole of the neighbour). ContextCapture neighbours' surfaces cut by the same plane differ
  /// by up to ~3.5 m on production5 (vegetation, facades), so 4; moves are at most half of it.
  double tolerance = 4.0;
  /// `stitch.snap` (metres): open-border vertices this close to a cell side (inside the cell)
  /// are put on the side first, so that no border vertex lies just off a shared side.
  double snap = 0.1;
};

using Vec3 = std::array<double, 3>;

/// The exact cell of a leaf: {minX, minY, maxX, maxY}, computed on the integer grid of the
/// frame's leaf level, so that neighbours (of any level) get bit-identical shared sides.
std::array<double, 4> cellOf(const TileKey& key, const QuadtreeFrame& frame);

/// Which sides of each cell face another cell of the set with a shared part of positive length
/// (bit s = side s: 0 west, 1 east, 2 south, 3 north). A leaf is clipped on those sides only:
/// beyond a side that faces no leaf (the production's outer boundary, a tile that failed) its
/// overrun is surface no other tile has, and stays. O(n log n).
std::vector<std::uint8_t> neighbourSides(const std::vector<std::array<double, 4>>& cells);

struct PrepareStats {
  std::size_t clippedTriangles = 0;   ///< input triangles that crossed or lay outside the cell
  std::size_t snappedVertices = 0;    ///< border vertices put onto a side
};

/// Step 1: clips `mesh` to the sides of `cell` in `sides` (bit s = side s; triangles crossing a
/// side are split, the new vertices lie exactly on the side, UVs interpolated,
/// faceTexture/faceChart kept), then snaps the open-border vertices within options.snap of one
/// of those sides onto it, and drops unused vertices. Deterministic.
PrepareStats prepareTile(Mesh& mesh, const std::array<double, 4>& cell, const StitchOptions& options,
                         std::uint8_t sides = 0xF);

/// A tile's open border on one cell side: the welded border vertices lying exactly on the side
/// plane, and the border edges between two of them.
struct SideChain {
  std::vector<Vec3> points;
  std::vector<std::array<std::uint32_t, 2>> segments;
};

/// Sides: 0 west (x = minX), 1 east (x = maxX), 2 south (y = minY), 3 north (y = maxY).
struct TileSides {
  TileKey key;
  std::array<double, 4> cell{};
  std::uint8_t clipped = 0xF;  ///< the sides the tile was clipped to (prepareTile's `sides`)
  std::array<SideChain, 4> side;  ///< empty for a side not clipped
};

/// Step 2a: the side chains of a tile prepared with `clipped` (prepareTile's `sides`).
TileSides extractSides(const Mesh& prepared, const TileKey& key, const std::array<double, 4>& cell,
                       std::uint8_t clipped = 0xF);

/// One tile's share of the common borders: vertices to move (by exact position) and border
/// edges to split (the edge between positions a and b of the prepared tile, at parameter u from
/// a, the new vertex placed at `to`).
struct Move {
  Vec3 from, to;
};
struct Split {
  Vec3 a, b;
  double u = 0;
  Vec3 to;
};
struct TileEdits {
  std::vector<Move> moves;
  std::vector<Split> splits;
};

struct JoinStats {
  std::size_t matched = 0;     ///< vertex pairs of the two sides joined into one position
  std::size_t inserted = 0;    ///< vertices inserted into the other side's border edge
  std::size_t unmatched = 0;   ///< side vertices with no border of the other side within tolerance
  double maxMove = 0;          ///< largest distance a vertex is moved, metres
};

/// Whether the cells of a and b share a side of positive length; if so, the side index of a.
std::optional<int> sharedSide(const TileSides& a, const TileSides& b);

/// Step 2b: the common border of neighbours a and b (a's key before b's in depth-first order,
/// sharing a side): every non-corner vertex of either side on the shared part is joined to the
/// other side's polyline (mutual nearest vertices become one vertex at their midpoint; any other
/// vertex is inserted into the other side's nearest border edge, both at the midpoint), so both
/// sides end up with the same vertex positions there. Corner-line vertices are left to
/// joinCorner. Where both cells end at the same point of the side and neither was clipped on its
/// side there (an outer corner of the set), the shared part goes on beyond it: the two overruns
/// are joined too. Deterministic.
JoinStats joinPair(const TileSides& a, const TileSides& b, const StitchOptions& options, TileEdits& editsA,
                   TileEdits& editsB);

/// Step 2c: the vertical line (x, y) where the corners of 2..4 cells meet: the corner-line
/// vertices of the tiles, clustered by height (a cluster spans at most the tolerance), each
/// become one vertex at the cluster's mean height (several of one tile collapse into it). A tile
/// not clipped on both of its sides through the point takes no part. `edits[i]` belongs to tiles[i].
JoinStats joinCorner(const std::vector<const TileSides*>& tiles, double x, double y, const StitchOptions& options,
                     std::vector<TileEdits*>& edits);

/// The grid points where a corner of `t` lies (4 per tile).
std::array<std::array<double, 2>, 4> cornersOf(const TileSides& t);

struct ApplyStats {
  std::size_t moved = 0;     ///< vertices (wedges) moved
  std::size_t inserted = 0;  ///< vertices added by splits
  std::size_t missing = 0;   ///< edits whose vertex or edge was not found (a stale record)
  std::size_t dropped = 0;   ///< triangles dropped because two of their corners were joined
  double maxMove = 0;
};

/// Step 3: applies a tile's edits (all its pairs' and corners', concatenated) to its prepared mesh.
ApplyStats applyEdits(Mesh& prepared, const TileEdits& edits);

/// Record encodings (little-endian; storage/README.md "Stitch phase records").
std::string encodeSides(const TileSides& s);
std::optional<TileSides> decodeSides(const std::string& bytes);
std::string encodeEdits(const TileEdits& e);
std::optional<TileEdits> decodeEdits(const std::string& bytes);

/// In memory, all steps over a set of leaves (tests, small inputs). Returns summed statistics.
struct StitchStats {
  std::size_t pairs = 0, corners = 0;
  JoinStats join;
  ApplyStats apply;
  PrepareStats prepare;
};
StitchStats stitchTiles(std::vector<std::pair<TileKey, Mesh>>& tiles, const QuadtreeFrame& frame,
                        const StitchOptions& options);

}  // namespace citylod::stitch
