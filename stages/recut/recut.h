// Re-cutting leaves of any layout into the quadtree's cells (issue 21 item 2). Inputs whose tiles
// do not line up with the quadtree cells (3D Tiles from other tilers, rotated or offset grids,
// overlapping or irregular tiles) are cut by the cell grid and each cell's pieces merged into one
// leaf, so the LOD build's locked borders are the cells' sides. Pure functions of meshes and the
// frame; the out-of-core, resumable driver over the store is engine/recut_phase. See README.md.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "engine/core/mesh.h"
#include "engine/core/tile_key.h"
#include "stages/ingest/ingest.h"

namespace citylod::recut {

/// Bumped when the output changes for the same inputs and options (goes into the record hashes).
inline constexpr int kRecutAlgorithmVersion = 2;  // 2: seams between pieces welded inside a cell

/// Metres within which open-border vertices of different pieces of one cell are snapped together
/// (mergePieces with a cell): seams between source tiles whose shared vertices are not bit-identical (3D Tiles
/// written relative to each tile's RTC_CENTER or transform, float positions, quantization).
inline constexpr double kWeldTolerance = 0.01;

struct RecutOptions {
  /// `ingest.recut`: "auto" = when the leaves do not line up with the cells (checkAlignment),
  /// "on" = always, "off" = never.
  std::string mode = "auto";
  /// Metres a leaf may cross its cell's sides without counting as misaligned, and the width of a
  /// strip beyond a cell side that is folded back into the cell it came from instead of making a
  /// leaf of its own (ContextCapture's tiles overrun their cells by ~0.17 m). The engine passes
  /// `lod.border_tolerance` (0.25 m), the distance within which the LOD build locks borders.
  double tolerance = 0.25;
};

/// A leaf as the plan placed it and its mesh's bounds (dataset frame).
struct LeafExtent {
  TileKey key;
  Box3 bounds;
};

/// Whether leaves line up with the quadtree cells, and why not.
struct Alignment {
  bool misaligned = false;
  std::size_t leaves = 0;
  std::size_t offLevel = 0;     ///< leaves not at the frame's leaf level
  std::size_t overrunning = 0;  ///< leaves crossing a side of their cell by more than the tolerance
  std::size_t overlapping = 0;  ///< pairs of leaves whose bounds overlap by more than 2x the tolerance
  double maxOverrun = 0;        ///< metres, the largest crossing of a cell side
  std::string why;              ///< for the log: empty when aligned
};

/// Misaligned when a leaf is not at the frame's leaf level, crosses a side of its cell by more
/// than `tolerance`, or overlaps another leaf by more than 2x the tolerance in both axes.
Alignment checkAlignment(const std::vector<LeafExtent>& leaves, const QuadtreeFrame& frame, double tolerance);

/// The level of the cells leaves are re-cut into: the frame's leaf level, or a coarser one where
/// the leaf level's cells are much smaller than the leaves (a frame placed by bounds goes deeper
/// until every tile centre has a cell of its own): the deepest level, at most the leaf level, whose
/// cells are at least 0.7x the median leaf extent.
int recutLevel(const std::vector<LeafExtent>& leaves, const QuadtreeFrame& frame);

/// The cell {minX, minY, maxX, maxY} of key (at `key.level`), computed on the integer grid so that
/// neighbours get bit-identical shared sides (the same values as stitch::cellOf and the frame's
/// footprint at that level).
std::array<double, 4> cellBox(const TileKey& key, const QuadtreeFrame& frame);

/// One cell's share of a leaf: the triangles (cut at the cell's sides) that fall in it, with the
/// leaf's textures that they use (faceTexture remapped), UVs interpolated at cut points.
struct Piece {
  TileKey cell;
  Mesh mesh;
  Box3 bounds;  ///< of the piece's vertices
};

/// Cuts `leaf` by the cell grid of `level` (columns and rows clamped to the root square: what lies
/// outside it stays with the edge cell). A triangle is split at every cell side it crosses; a cut
/// point is computed from the edge taken in a canonical direction (lexicographically smaller
/// endpoint first), so every triangle sharing the edge, in this leaf or another, gets the same
/// point, bit for bit, and the point lies exactly on the side. Geometry lying in a side plane goes
/// to the cell above/east of it. Degenerate results (two corners at one position) are dropped.
/// Pieces in depth-first key order. Deterministic.
std::vector<Piece> cutByGrid(const Mesh& leaf, const QuadtreeFrame& frame, int level);

/// A cell's content as the pieces of every leaf give it: used to fold strips.
struct CellContent {
  TileKey cell;
  Box3 bounds;  ///< union of its pieces' bounds
};

/// Cells whose whole content lies within `tolerance` of one of their sides (a strip a leaf pushed
/// across its side, like ContextCapture's 0.17 m overrun) are folded into the neighbour across that
/// side (or the diagonal one at a corner) when that neighbour has content of its own. Returns, per
/// cell (same order as `cells`), the cell its pieces go to (itself when kept). Deterministic.
std::vector<TileKey> foldStrips(const std::vector<CellContent>& cells, const QuadtreeFrame& frame, double tolerance);

/// One cell's leaf: the pieces concatenated in the given order (the caller sorts them by source),
/// textures of several leaves kept as several textures, faceTexture ids remapped. No weld.
Mesh mergePieces(std::vector<Mesh>&& pieces);

/// The same, and the seams between the pieces of cell `cell` ({minX, minY, maxX, maxY}, cellBox)
/// welded: an open-border vertex (on an edge of one triangle of its piece, by exact position) not
/// on the cell's sides, within `weldTolerance` of open-border vertices of other pieces, moves with
/// its cluster onto the lexicographically smallest vertex on a cell side among them, else onto the
/// cluster's lexicographically smallest member. Vertices on the sides never move, so the sides stay
/// bit-identical to the neighbour cells'; where a seam meets a side, the two cut points stay as the
/// cut made them. Only positions change (each vertex keeps its UV and texture); triangles the snap
/// collapses (two corners at one position) are dropped. Seams whose shared vertices are already
/// bit-identical are left as they are. Deterministic.
Mesh mergePieces(std::vector<Mesh>&& pieces, const std::array<double, 4>& cell, double weldTolerance = kWeldTolerance);

/// In memory, the whole re-cut of a set of leaves (tests, small inputs): cut, fold, merge.
/// Cells in depth-first key order.
std::vector<std::pair<TileKey, Mesh>> recutLeaves(const std::vector<std::pair<TileKey, Mesh>>& leaves,
                                                  const QuadtreeFrame& frame, const RecutOptions& options,
                                                  int level);

/// Mesh records with their textures (little-endian, engine/core/record_io.h; README.md).
std::string encodeMeshBlob(const Mesh& m);
std::optional<Mesh> decodeMeshBlob(const std::string& bytes);
/// Hash of a mesh's geometry, face arrays and texture bytes.
std::uint64_t meshHash(const Mesh& m);

}  // namespace citylod::recut
