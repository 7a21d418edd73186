// The repairs ingest makes on every tile it reads (safe ones only: nothing that moves a vertex).
#pragma once

#include <cstddef>

#include "engine/core/mesh.h"

namespace citylod {

struct RepairCounts {
  std::size_t degenerate = 0;   ///< triangles dropped: two corners share an index or a position
  std::size_t duplicate = 0;    ///< triangles dropped: same corners (any rotation, same winding) as an earlier one
  std::size_t uvOutside = 0;    ///< vertices whose UV lies outside [0, 1] (kept: the texture repeats)
};

/// Drops degenerate and duplicate triangles (keeping faceTexture / faceChart in step) and
/// counts UVs outside [0, 1]. Unreferenced vertices are kept. `mesh` must be valid
/// (Mesh::validate() empty). Back-to-back pairs (same corners, opposite winding) are kept:
/// both sides of a thin wall are real.
RepairCounts repairTriangles(Mesh& mesh);

}  // namespace citylod
