// The project's own checks of the 3D Tiles 1.1 rules, and glTF content checks.
#pragma once

#include <string>

#include "engine/core/diagnostics.h"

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

}  // namespace citylod
