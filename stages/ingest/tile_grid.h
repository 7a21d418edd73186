// Placing ContextCapture-style grid tiles ("Tile_+XXX_+YYY") in the quadtree.
#pragma once

#include <string>
#include <vector>

#include "engine/core/mesh.h"
#include "engine/core/tile_key.h"
#include "stages/ingest/ingest.h"

namespace citylod {

/// Parses "Tile_+000_+012", "Tile_-001_+003" (also with a suffix like "_L19_0"): the grid
/// column (x, east) and row (y, north). False when `name` does not start with that pattern.
bool parseTileGridName(const std::string& name, int& ix, int& iy);

/// Grid position from a tile name as producers write it: "Tile_+011_+005", "Tile_-001_+002",
/// "Tile_011_005", "tile_11_5", "Tile-11-5", "Tile_11_5_L19_0" (case-insensitive "tile", then
/// '_' or '-', two integers with optional signs separated by '_' or '-', then the end or a
/// '_', '-' or '.'). False for names that give no grid position ("Tile_11", "Tile_5", "block_a").
bool parseAnyTileGridName(const std::string& name, int& ix, int& iy);

struct GridTile {
  int ix = 0, iy = 0;  ///< grid indices from the tile name
  Box3 bounds;         ///< approximate bounds (any level of the tile), dataset frame
};

/// Chooses the quadtree frame for grid tiles and returns one leaf key per tile (same order).
/// Tile size: the median of max(extent x, extent y), snapped to a round number (1, 2, 2.5, 5
/// times a power of ten) within 5%; origin: the median of (min - index*size) per axis, so the
/// tile cut planes fall on node footprint sides. Leaf level: the smallest L with 2^L >= columns
/// and rows.
QuadtreeFrame placeGridTiles(const std::vector<GridTile>& tiles, std::vector<TileKey>& keys);

/// Places tiles of which some, all or none have a grid position from their names (`named`,
/// parallel to `tiles`). The tile size and the origin come from the named tiles' bounds (as
/// placeGridTiles), or from all bounds when none is named (the origin: the median of every
/// tile's lower corner modulo the size); a tile without a name gets the cell its bounds' centre
/// falls in. Named tiles whose bounds' centres lie outside their named cells (by more than 10%
/// of a cell) mean the names are not grid positions: every tile is then placed by its bounds.
/// Two tiles in one cell, or a tile without a name or bounds: placeBoundedTiles over all
/// bounds. `how` says which placement was used ("names", "names and bounds", "bounds on the
/// tile grid", "bounds") and why, for a diagnostic.
QuadtreeFrame placeTiles(std::vector<GridTile> tiles, const std::vector<bool>& named, std::vector<TileKey>& keys,
                         std::string& how);

/// Places tiles that have only bounds (no grid names): one leaf per tile, on a square grid
/// over the union of the bounds whose cell is the median tile size; tiles whose centres fall
/// into the same cell get distinct cells by moving deeper. Returns the frame; keys per tile.
QuadtreeFrame placeBoundedTiles(const std::vector<Box3>& bounds, std::vector<TileKey>& keys);

}  // namespace citylod
