// Reader for the "osgb" input format (ContextCapture OSGB production); see
// stages/ingest/ingest.h for the contract.
//
// Layout: <root>/metadata.xml + <root>/Data/Tile_+XXX_+YYY/Tile_+XXX_+YYY.osgb (the tile's root
// file) and its PagedLOD pyramid Tile_+XXX_+YYY_L<n>_<path>.osgb. Also read (stages/ingest/README.md
// "Input layouts"): tile folders of any name (Tile_11, Tile_011_005, tile_11_5, Block_A) under Data/
// or the folder itself, a flat folder of .osgb files (every file no other one names as a child is a
// tile's root), a single .osgb file, and no metadata.xml (then planInput wants --srs / --origin).
// Tiles whose names give no grid position are placed by their bounds (tile_grid.h, placeTiles).
// Each file is an osg::PagedLOD
// tree whose inline children (empty RangeDataList entry, child 0 in ContextCapture files) hold the
// geometry of that level and whose file children name the next level's files.
//
// Finest level rule: the input of a tile is every file reachable from its root file through
// child file names that exist, whose own child files are all absent (or who have none). That
// covers truncated pyramids (L19 listing absent L20 children) and uneven depth across a tile.
// Without a root file, every .osgb in the folder is a candidate (a warning says so).
#pragma once

#include <array>
#include <cstddef>
#include <string>
#include <vector>

#include "stages/ingest/ingest.h"

namespace citylod {

/// Finds the tiles of an osgb production at `root` (see ingest.h, planInput). Reads
/// metadata.xml, lists Data/Tile_*/, scans the pyramid's files for child file names (no
/// decoding) and reads each tile's root file (small) for its bounds.
IngestPlan planOsgb(const std::string& root, const IngestOptions& options);

/// Reads one tile found by planOsgb: the inline geometry of every listed file, merged.
/// Textures keep the embedded JPEG bytes as stored in the .osgb (see osgb_file.h). Problems
/// become error diagnostics naming the file; then the mesh is empty.
/// Thread-safe: tiles may be read concurrently.
IngestResult readOsgbTile(const SourceRecord& source, const IngestPlan& plan, const IngestOptions& options);

/// One file of a tile's PagedLOD pyramid, as ContextCapture made it.
struct OsgbPyramidNode {
  std::string file;       ///< absolute path of the .osgb
  int lodLevel = -1;      ///< the L number of the file name; root: one less than its children's, -1 if unknown
  Mesh mesh;              ///< the file's inline geometry with its textures
  std::vector<std::size_t> children;  ///< indices of the child files that exist (missing ones dropped)
  /// Pixel size on screen (PagedLOD PIXEL_SIZE_ON_SCREEN range) from which the children replace
  /// this node; the smallest over the file's PagedLODs. 0 when the file lists no child.
  double pixelRange = 0;
  Box3 bounds;                 ///< bounds of `mesh`
  double boundingRadius = 0;   ///< radius of the file's bounding sphere (PagedLOD user radius)
  std::array<double, 3> boundingCenter{0, 0, 0};  ///< centre of that sphere
};

/// Reads a tile's whole pyramid, node 0 = the root file `<tileDir>/<tile.name>.osgb` (without
/// one: an empty node, file "", over the folder's files that no other file names as a child), then
/// breadth first (parents before children). Child file names that do not exist are dropped
/// silently (normal truncation); unreadable files are errors in `diagnostics` and dropped with
/// their subtrees. Memory: the whole pyramid of one tile (about twice its finest level).
std::vector<OsgbPyramidNode> readOsgbPyramid(const SourceRecord& tile, const std::string& tileDir,
                                             Diagnostics& diagnostics);

}  // namespace citylod
