// Quadric-error edge-collapse simplification on flat arrays (Garland & Heckbert 1997,
// "Surface Simplification Using Quadric Error Metrics"), with attribute-aware wedges.
//
// Vertices are wedges (see engine/core/mesh.h): vertices with equal positions but different
// UVs or textures form a UV seam. Seam handling is set by `SimplifyOptions::seams`.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/core/mesh.h"

namespace citylod {

struct SimplifyOptions {
  double targetRatio = 0.25;       ///< stop at this fraction of the input triangles (0..1]
  double maxError = 0;             ///< metres; stop before a collapse costs more (0 = no bound)
  /// Seams: false = a collapse never moves a seam vertex off its seam and both wedges move
  /// together along the seam (UVs kept exact: "keep chart UVs"); true = seams ignored.
  bool ignoreSeams = false;
  double maxNormalFlipCos = 0.2;   ///< reject collapses that turn a face normal by more than acos(this)
  double minTriangleQuality = 0.05;///< reject collapses producing triangles below this aspect quality (0..1)
  /// Vertices to keep exactly (e.g. on borders shared with neighbour nodes); indexed by
  /// vertex, empty = none locked.
  std::vector<std::uint8_t> locked;
};

struct SimplifyResult {
  std::uint64_t inputTriangles = 0;
  std::uint64_t outputTriangles = 0;
  double maxError = 0;  ///< metres: largest distance of an input vertex to the output surface,
                        ///< as bounded by the collapse quadrics (sqrt of the largest quadric cost)
  bool stalled = false; ///< true when the target could not be reached (locked/seam vertices)
};

/// Simplifies `mesh` in place: positions, uvs, indices, faceTexture and faceChart are
/// rewritten (unused vertices removed), textures untouched. Deterministic.
/// Worst-case working set: about 200 bytes per input vertex plus 40 per triangle.
SimplifyResult simplifyMesh(Mesh& mesh, const SimplifyOptions& options);

/// Welds vertices with bit-identical positions and equal UVs and texture (wedges stay
/// separate) and drops degenerate triangles (two equal corners). Returns vertices removed.
std::size_t weldExact(Mesh& mesh);

/// Marks open-boundary vertices (on an edge used by one triangle, counted by position so
/// UV seams are not borders) that lie within `tolerance` of the rectangle's sides or outside
/// it. Returns a per-vertex lock mask for SimplifyOptions::locked.
std::vector<std::uint8_t> lockFootprintBorder(const Mesh& mesh, double minX, double minY, double maxX,
                                              double maxY, double tolerance);

}  // namespace citylod
