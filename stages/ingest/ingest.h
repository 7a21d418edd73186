// Ingest: find the input tiles of a production and read one tile into a Mesh.
//
// Formats (detected from the input path):
//   osgb     ContextCapture OSGB production: <dir>/metadata.xml + <dir>/Data/Tile_*/ PagedLOD
//            pyramids; the finest level present of each tile is the input. Also tile folders of
//            any name, without Data/, a flat folder of .osgb files, one .osgb file; without
//            metadata.xml only with options.georef (README.md "Input layouts").
//   obj      OBJ/MTL/JPG tile folders: <dir>/metadata.xml (optional) + <dir>/Data/Tile_*/*.obj
//            (or Tile_* folders directly under <dir>).
//   ply      one PLY file with per-corner texcoord (SUM/ContextCapture style), texture next to it.
//   3dtiles  a tileset.json (3D Tiles 1.0/1.1) whose leaf b3dm/glb contents are the input.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "engine/core/diagnostics.h"
#include "engine/core/georef.h"
#include "engine/core/mesh.h"
#include "engine/core/source_record.h"

namespace citylod {

struct IngestOptions {
  std::string format = "auto";  ///< "auto" (detect), "osgb", "obj", "ply", "3dtiles"
  std::uint32_t maxTextureSize = 8192;  ///< textures larger than this (pixels per side) fail the tile
  /// Mesh::doubleSided of the tiles read: "auto" = what the source says (OSGB: both sides unless
  /// a CullFace is on; glTF / 3D Tiles: the materials' doubleSided; OBJ and PLY say nothing:
  /// both sides), "true" / "false" = every tile.
  std::string doubleSided = "auto";
  /// Fill the padding between the charts of every tile's textures (stages/retexture/padding.h),
  /// re-encoding them at jpegQuality: the viewer's mip levels then keep the charts' colours.
  bool fillPadding = true;
  int jpegQuality = 92;  ///< JPEG quality of textures that ingest re-encodes (fillPadding)
  /// `ingest.recut`: re-cut the leaves into the quadtree's cells before the LOD build
  /// (stages/recut, engine/recut_phase): "auto" = when they do not line up with the cells, "on", "off".
  std::string recut = "auto";
  /// `georef.*` / `--srs`, `--origin`: the georeference where the input has none (an OSGB
  /// production without metadata.xml must have one) or replacing its own; heights' datum and
  /// offset (engine/core/georef.h). Applied by planInput for every format.
  GeorefOptions georef;
};

/// The quadtree that the input tiles are leaves of. Node (level, x, y) covers the square
/// [originX + x*s, originX + (x+1)*s] x [originY + y*s, originY + (y+1)*s], s = rootSize/2^level.
struct QuadtreeFrame {
  double originX = 0;   ///< dataset-frame metres
  double originY = 0;
  double rootSize = 1;  ///< side of the root square, metres
  int leafLevel = 0;    ///< the level of the grid leaves (leaves may also sit higher, never deeper)

  double nodeSize(int level) const { return rootSize / double(1u << level); }
  /// Footprint of a node: {minX, minY, maxX, maxY}.
  std::array<double, 4> footprint(const TileKey& k) const {
    const double s = nodeSize(k.level);
    return {originX + k.x * s, originY + k.y * s, originX + (k.x + 1) * s, originY + (k.y + 1) * s};
  }
};

struct IngestPlan {
  std::string format;                 ///< detected format
  std::string root;                   ///< the production's root folder or file
  Georeference georef;                ///< from metadata.xml (osgb/obj), the tileset's transform, or options.georef
  std::string metadataFile;           ///< the metadata.xml read (osgb/obj), "" when there is none
  /// Input coordinates minus this = dataset frame (readTile subtracts it): non-zero only when
  /// the input's coordinates are absolute in an SRS given by --srs without metadata.xml.
  std::array<double, 3> datasetShift{0, 0, 0};
  QuadtreeFrame frame;
  std::vector<SourceRecord> sources;  ///< one per input tile, keys unique, none an ancestor of another
  Diagnostics diagnostics;            ///< errors here mean the input as a whole is unusable
};

/// Bumped when ingest's records change for the same options (part of every phase's config
/// hash, so that stores built by an older version are read again). 1: the leaves say whether
/// their textures' padding was filled (Mesh::texturesFilled).
inline constexpr int kIngestAlgorithmVersion = 1;

/// The input layouts planInput reads, for messages that must say what was expected.
inline constexpr const char* kInputLayouts =
    "a ContextCapture OSGB production (<dir>/metadata.xml + <dir>/Data/<tile>/*.osgb), OSGB tile folders "
    "(<dir>/<tile>/*.osgb, tile folders named Tile_+XXX_+YYY, Tile_XXX_YYY, tile_X_Y, Tile_N or any name), a flat "
    "folder of tile .osgb files (<dir>/*.osgb or <dir>/Data/*.osgb: every file no other file names as its "
    "PagedLOD child is a tile's root), OBJ tile folders (<dir>/Data/Tile_*/*.obj), a .ply file, or a tileset.json";

/// Finds the tiles of the production at `inputPath` and places them in a quadtree.
/// Reads only what it needs to place tiles (metadata, directory listing, tile bounds).
/// Then applies options.georef: an OSGB production without metadata.xml and without
/// georef.srs / georef.origin is an error (no silent ungeoreferenced output).
IngestPlan planInput(const std::string& inputPath, const IngestOptions& options);

struct IngestResult {
  Mesh mesh;                ///< empty on failure
  Diagnostics diagnostics;  ///< errors name the file and the problem; the tile failed if any
};

/// Reads one input tile. Never throws on bad input: problems become diagnostics.
/// Worst-case working set: about 3x the tile's files plus its decoded textures.
IngestResult readTile(const SourceRecord& source, const IngestPlan& plan, const IngestOptions& options);

/// Estimated bytes in memory while readTile works on `source` (for the engine's budget).
std::size_t estimateReadBytes(const SourceRecord& source);

}  // namespace citylod
