// Charts grown on the simplified mesh itself (issue 20, `lod.charts: grow`).
//
// ContextCapture's chart soup (~5 faces a chart) makes every atlas rebuilt from its charts half
// to three quarters gutter and fill. The bake reads the finer mesh by ray and closest point, so
// a rebuilt chart need not follow any source chart: here charts are grown over the simplified
// mesh's own faces in the manner of D-Charts (Julius, Kraevoy, Sheffer 2005) and xatlas' chart
// growing, made for photogrammetry noise (a third of a simplified ContextCapture city's edges
// fold more than 45 degrees, at the scale of its faces):
//   - planarity on smoothed normals: per face, the area-weighted normal of the faces within
//     `smoothRings` vertex rings (face -> welded vertex -> face, repeated); a face may join a
//     chart when its smoothed normal *or* its own normal is within `coneDegrees` of the chart's
//     proxy normal (the area-weighted mean smoothed normal of its faces): charts cross the folds
//     of single faces, and the faces beside a clean crease, whose smoothed normals are blended,
//     still go with their own side; optionally (`rawConeDegrees` < 180) a face's own normal must
//     also stay within that cone (seams on every crease sharper than it);
//   - a curvature budget, since LSCM's stretch grows with the cone points it has to flatten:
//     a vertex becomes interior to a chart only when its angle deficit (2 pi - the angles of
//     its faces) is at most `maxConeDegrees`, and the deficits of a chart's interior vertices
//     add up to at most `maxCurvatureDegrees` in magnitude; sharper vertices stay on seams; and
//     a vertex on a chart's border keeps the chart's angles there under `maxBorderAngleDegrees`
//     (a conformal map keeps them: a border vertex with more than 2 pi covers itself);
//   - seeds in order of decreasing flatness of their vertex ring (|sum a n| / sum a, in steps
//     of 1/256), then area, then face id; each chart grown best-first by a cost of planarity
//     (smoothed-normal deviation from the proxy over the cone's), compactness (centroid distance
//     over the chart's equivalent radius, `compactness`) and seam length (`seamWeight` x (1 - 2 x
//     the fraction of the face's perimeter it shares with the chart): notches fill first);
//   - a face joins only where the chart stays a topological disc (it shares one edge with the
//     chart and its third vertex is not yet in it, or it shares two edges and fills a notch);
//   - then charts under `mergeBelowFaces` faces merge into the edge neighbour they share the
//     longest border with, while the union is a disc (V - E + F = 1), the small chart's faces
//     pass the cone test against the union's proxy and the union keeps the curvature budget,
//     smallest first, until nothing merges (at most 4 passes).
// Deterministic for a given mesh (serial, every tie broken by face id). The caller
// parameterizes (LSCM; where its map fails, reweighted ARAP from it: lscm.h arap), checks
// (flips, overlap, stretch), merges accepted neighbours whose union still passes (any size,
// `verifiedMergeBelowFaces`) and splits only what fails
// (parameterization.cpp: the failed faces peeled off where the rest stays a disc, else two
// breadth-first halves around the first failed face).
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "engine/core/mesh.h"

namespace citylod::retex {

struct SegmentOptions {
  double coneDegrees = 45;         ///< half angle: a face's smoothed normal vs the chart's proxy normal
  double rawConeDegrees = 180;     ///< half angle: a face's own normal vs the chart's proxy normal (180 = any)
  /// Largest angle deficit (2 pi - the angles of its faces) of a vertex inside a chart: sharper
  /// cone points stay on a seam (the flattening's stretch grows with them).
  double maxConeDegrees = 60;
  double maxCurvatureDegrees = 180;
  /// Largest sum of a chart's face angles at a vertex on its border (a conformal map keeps it:
  /// over 360 the chart covers itself there).
  double maxBorderAngleDegrees = 350; ///< |sum of the deficits of a chart's interior vertices| at most
  int smoothRings = 2;             ///< vertex rings the smoothed normals average over (0 = the face's own)
  double compactness = 0.5;        ///< growth order: weight of the centroid distance / equivalent radius
  double seamWeight = 0.5;         ///< growth order: weight of (1 - 2 x the perimeter fraction shared with the chart)
  std::uint32_t maxFaces = 0;      ///< faces per chart at most (0 = no limit)
  std::uint32_t mergeBelowFaces = 64;  ///< charts under this many faces merge into a neighbour (0 = none)
  /// After the parameterization (parameterization.cpp): accepted charts under this many faces
  /// (default: any size) merge into a neighbour where the union is a disc and its map passes
  /// the checks (0 = none), in at most `verifiedMergeRounds` rounds; a pair that failed is not
  /// tried again, the chart's next neighbour is.
  std::uint32_t verifiedMergeBelowFaces = 1u << 30;
  int verifiedMergeRounds = 16;
  /// Verified merges may also join across one edge (parameterization.cpp hingeMap: the smaller
  /// chart's map laid onto the larger one's along a shared edge, the other shared vertices
  /// duplicated: a seam inside the chart, Chart::cut) where the union is no disc over welded
  /// vertices or its map failed (lod.chart_hinges).
  bool hingeMerges = false;
  /// A chart whose LSCM map fails the flip / stretch / overlap checks gets ARAP from the LSCM
  /// start (lscm.h arap: `arapIterations` local/global rounds a pass, up to `arapPasses` passes
  /// reweighted towards the triangles over the stretch bound) and is kept when that map passes
  /// (arapIterations 0 = LSCM only, the old path).
  int arapIterations = 10;
  int arapPasses = 8;
};

/// Chart id per face (0 .. count-1), faces connected across edges of `adjacency` (per face f
/// and corner c, the face across edge (c, c+1) or kNoTexture), topologically discs over the
/// welded vertex ids `weld`. Degenerate faces become charts of their own.
std::vector<std::uint32_t> growCharts(const Mesh& mesh, const std::vector<std::uint32_t>& weld,
                                      const std::vector<std::uint32_t>& adjacency, const SegmentOptions& options,
                                      std::uint32_t& count);

}  // namespace citylod::retex
