// What the store keeps about one LOD node besides its mesh.
#pragma once

#include <cstdint>
#include <string>

#include "engine/core/mesh.h"
#include "engine/core/tile_key.h"

namespace citylod {

/// One quadtree node of the LOD pyramid (an input tile at the leaf level).
struct NodeInfo {
  TileKey key;
  double geometricError = 0;  ///< metres; never smaller than any descendant's
  Box3 contentBounds;         ///< bounds of this node's own mesh (empty if no content)
  Box3 subtreeBounds;         ///< bounds of this node's mesh and all descendants'
  std::uint64_t triangles = 0;   ///< triangles in this node's mesh
  std::uint64_t sourceTriangles = 0;  ///< triangles of the finest input under this node
  std::uint32_t textureCount = 0;     ///< textures stored with the mesh
  std::uint64_t texels = 0;           ///< sum of width*height over the textures
  std::uint8_t childMask = 0;  ///< bit i set: child(i) exists in the pyramid
  std::string source;          ///< input tile name(s) or file, for diagnostics
};

}  // namespace citylod
