// The project's own checks of the 3D Tiles 1.1 rules, and glTF content checks.
#pragma once

#include <array>
#include <cstddef>
#include <functional>
#include <string>

#include "engine/core/diagnostics.h"
#include "engine/core/mesh.h"

namespace citylod {

struct TilesetCheckOptions {
  bool decodeContent = true;   ///< parse every content file (glb/b3dm), decode Draco, check bounds
  double boundsTolerance = 1e-3;  ///< metres of slack when testing containment
  /// When non-empty: write every content's Draco-decoded geometry as an uncompressed .glb
  /// under this folder (same relative path), so gltf-validator can check the geometry.
  std::string writeDecodedTo;
};

struct TilesetCheckReport {
  Diagnostics diagnostics;   ///< errors = rule violations, each naming the file and the rule
  std::size_t tiles = 0;
  std::size_t contents = 0;
  std::size_t triangles = 0;
  int depth = 0;             ///< number of levels (root alone = 1)
};

/// Checks `tilesetPath` (a tileset.json): required properties (asset.version, geometricError,
/// boundingVolume, refine on the root), geometricError >= 0 and never increasing from parent to
/// child, bounding volumes well formed and containing their children and their content's
/// vertices, every content file present, parseable, and of a valid glTF 2.0 / b3dm layout.
TilesetCheckReport checkTileset(const std::string& tilesetPath, const TilesetCheckOptions& options);

/// One tile as loadTileMeshes walks the tileset (external tilesets followed), before its content.
struct TileVisit {
  std::size_t id = 0;              ///< visiting order, 0 = the top root
  std::ptrdiff_t parent = -1;      ///< id of the parent tile, -1 for the top root
  int depth = 0;                   ///< 1 = the top root (as TilesetCheckReport::depth counts)
  double geometricError = 0;
  bool hasBox = false;             ///< boundingVolume is a box (else center/halfAxes are unset)
  std::array<double, 3> center{};  ///< box centre, frame of loadTileMeshes
  std::array<std::array<double, 3>, 3> halfAxes{};
  std::string where;               ///< tileset file and JSON path, e.g. ".../tileset.json root.children[2]"
};

/// One decoded content of a tile: positions in the same frame as TileVisit's box (metres),
/// triangles of every TRIANGLES primitive (strips/fans/points are skipped), no UVs or textures.
struct TileContentMesh {
  std::size_t tile = 0;            ///< TileVisit::id
  std::string file;                ///< content file path
  Mesh mesh;
  double positionStep = 0;         ///< largest Draco position quantization step (metres, 0 when not quantized)
};

/// Walks `tilesetPath` like checkTileset (same diagnostics) and hands every tile and every decoded
/// glb/b3dm content to the callbacks. Positions and boxes are in the frame of the top root tile's
/// parent with the top root's own `transform` left out (for our output: the dataset frame, Z up,
/// metres) when `withoutRootTransform`, else in the checker's world frame (ECEF for georeferenced
/// tilesets). `options.decodeContent` is forced on.
TilesetCheckReport loadTileMeshes(const std::string& tilesetPath, const std::function<void(const TileVisit&)>& onTile,
                                  const std::function<void(TileContentMesh&&)>& onContent,
                                  bool withoutRootTransform = true, TilesetCheckOptions options = {});

}  // namespace citylod
