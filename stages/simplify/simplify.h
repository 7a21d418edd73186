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
  /// together along the seam (UVs kept exact: "keep chart UVs"); true = the mesh is treated
  /// as position-welded: one vertex per position, carrying the UV of its first wedge (UVs may
  /// then be wrong; for the retexture path, which rebuilds them).
  bool ignoreSeams = false;
  double maxNormalFlipCos = 0.2;   ///< reject collapses that turn a face normal by more than acos(this)
  /// Reject collapses producing a triangle below this aspect quality (4√3·area / Σ edge²,
  /// 1 = equilateral) that is worse than the triangle before it and than the worst triangle of
  /// the moved vertex's one-ring before the collapse (0 = no check).
  double minTriangleQuality = 0.05;
  /// Vertices to keep exactly (e.g. on borders shared with neighbour nodes); indexed by
  /// vertex, empty = none locked.
  std::vector<std::uint8_t> locked;
  /// Vertices that must go, indexed by vertex (empty = none): open-border vertices, collapsed
  /// along their border onto a border neighbour. The passes take them as any border vertex
  /// while simplifying; those left at the target, the error bound or a stall are then
  /// collapsed regardless of cost: with the one-ring checks, then laxer ones, then none
  /// (SimplifyResult::mustRemoveUnchecked; planFootprintBorder).
  std::vector<std::uint8_t> mustRemove;
};

struct SimplifyResult {
  std::uint64_t inputTriangles = 0;
  std::uint64_t outputTriangles = 0;
  /// Metres: sqrt of the largest accepted collapse cost. Quadric planes are unweighted, so this
  /// bounds the distance of every kept vertex to each input triangle plane (and open-edge
  /// plane) merged into it; in the tests it is above the sampled distance of the input
  /// vertices to the output surface. 0 when nothing collapsed or all collapses were exact.
  double maxError = 0;
  bool stalled = false; ///< true when the target was not reached because no allowed collapse
                        ///< was left (locked, seam and complex vertices, flips, aspect)
  bool reachedMaxError = false;  ///< true when it stopped because every collapse left costs
                                 ///< more than SimplifyOptions::maxError
  std::uint32_t passes = 0;      ///< collapse passes run (diagnostics)
  std::uint64_t mustRemove = 0;      ///< positions of SimplifyOptions::mustRemove in the input
  std::uint64_t mustRemoveLeft = 0;  ///< ... still there: no collapse left to try (no neighbour)
  /// ... removed without the one-ring checks (each may fold a triangle): the checks blocked every
  /// direction, also with a normal turn up to 90 degrees and no aspect bound; or removed with
  /// the isolated piece of one or two triangles it was in (its locked corners go too).
  std::uint64_t mustRemoveUnchecked = 0;
};

/// Simplifies `mesh` in place: positions, uvs, indices, faceTexture and faceChart are
/// rewritten (degenerate triangles and unused vertices removed, vertices in first-use order),
/// textures untouched. Half-edge collapses only: every output vertex is an input vertex with
/// its exact position and UV. Open borders (holes) simplify along themselves; vertices in
/// `locked` never move and keep a triangle (a collapse that would take a locked vertex's last
/// triangles is refused; only mustRemove's last resort may, see there); with seams kept, a seam vertex moves only along its seam onto a seam
/// (or locked) vertex, both wedges together, and a position with 3+ wedges never moves.
/// A vertex used by triangles of two textures is treated as two wedges. Deterministic:
/// single-threaded, ordered by array index.
/// Worst-case working set: about 200 bytes per input vertex plus 40 per triangle.
SimplifyResult simplifyMesh(Mesh& mesh, const SimplifyOptions& options);

/// Welds vertices with bit-identical positions and equal UVs and texture (wedges stay
/// separate; a vertex used by two textures becomes two) and drops degenerate triangles (two
/// corners at one position). Vertices come out in first-use order, unused ones dropped.
/// Returns the number of vertices removed (0 if splits outnumber merges).
std::size_t weldExact(Mesh& mesh);

/// Marks open-boundary vertices (on an edge used by one triangle, counted by position so
/// UV seams are not borders) that lie within `tolerance` of the rectangle's sides or outside
/// it. `freeSides` (1 minX, 2 maxX, 4 minY, 8 maxY): sides with no neighbour node, whose
/// vertices stay free (unless near another side). Vertices on no open edge are locked too where
/// they lie exactly on a side with a neighbour and no triangle of theirs reaches beyond it (a
/// fan closed by triangles in the side plane: the neighbour may have that position on its open
/// border). Returns a per-vertex lock mask for SimplifyOptions::locked.
std::vector<std::uint8_t> lockFootprintBorder(const Mesh& mesh, double minX, double minY, double maxX,
                                              double maxY, double tolerance, std::uint8_t freeSides = 0);

/// Footprint-side border decimation: the open-border vertices that lockFootprintBorder would lock
/// split into those to keep (`locked`) and those to collapse away (`remove`, for
/// SimplifyOptions::mustRemove). Only vertices exactly on one side (not a corner, not a free
/// side) may go: per side, the side's plane is cut into cells `maxDeviation` square (along the
/// side x height, on a grid fixed to the coordinates' origin), and each cell keeps its vertex
/// nearest the cell's centre. A function of positions alone, each decision of its own cell's:
/// two nodes with the same vertices on their common side keep the same ones, whatever triangles
/// join them, and a vertex only one of them has changes at most its own cell (border.cpp).
struct FootprintBorderPlan {
  std::vector<std::uint8_t> locked;  ///< per vertex
  std::vector<std::uint8_t> remove;  ///< per vertex
  std::size_t sidePositions = 0;     ///< open positions lockFootprintBorder would lock
  std::size_t removePositions = 0;   ///< of them, to collapse away
  std::size_t cells = 0;             ///< side cells with a vertex (each keeps one)
};
FootprintBorderPlan planFootprintBorder(const Mesh& mesh, double minX, double minY, double maxX, double maxY,
                                        double tolerance, double maxDeviation, std::uint8_t freeSides = 0);

/// Sets `locked` (per vertex, sized to the mesh) for every vertex of a connected component
/// (faces joined through shared positions) of fewer than `maxFaces` triangles. A quadric
/// simplifier erases such pieces first (a few faces of a lamp post, a cable, a floating
/// fragment of reconstruction), and the distance from the erased piece to the rest is then the
/// simplified mesh's geometric error: metres, for ~1% of the faces. Returns the faces locked.
std::size_t lockSmallComponents(const Mesh& mesh, std::size_t maxFaces, std::vector<std::uint8_t>& locked);

}  // namespace citylod
