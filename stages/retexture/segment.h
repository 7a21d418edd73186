// Charts grown on the simplified mesh itself (issue 20, `lod.charts: grow`).
//
// ContextCapture's chart soup (~5 faces a chart) makes every atlas rebuilt from its charts half
// to three quarters gutter and fill. The bake reads the finer mesh by ray and closest point, so
// a rebuilt chart need not follow any source chart: here charts are grown over the simplified
// mesh's own faces, greedily, in the manner of xatlas' chart growing and D-Charts' planarity
// term (Julius, Kraevoy, Sheffer 2005):
//   - seeds in order of decreasing face area (ties: lower face id), each grown while a face
//     is adjacent across an edge and within `coneDegrees` of the chart's area-weighted mean
//     normal (so seams fall on creases: walls, roofs and ground part where they meet);
//   - candidates taken best-first, by normal deviation plus a compactness term (distance of the
//     face's centroid from the chart's, over the square root of the chart's area), so charts
//     grow round rather than as strips;
//   - a face joins only where the chart stays a topological disc (it shares one edge with the
//     chart and its third vertex is not yet in it, or it shares two edges and fills a notch):
//     every chart can be flattened without a cut;
//   - at most `maxFaces` faces per chart (0: no limit).
// Deterministic for a given mesh. The caller parameterizes (LSCM) and splits what fails.
#pragma once

#include <cstdint>
#include <vector>

#include "engine/core/mesh.h"

namespace citylod::retex {

struct SegmentOptions {
  double coneDegrees = 40;        ///< half angle of the normal cone around a chart's mean normal
  double compactness = 0.25;      ///< weight of the centroid-distance term against normal deviation
  std::uint32_t maxFaces = 4096;  ///< faces per chart at most (0 = no limit)
};

/// Chart id per face (0 .. count-1), faces connected across edges of `adjacency` (per face f
/// and corner c, the face across edge (c, c+1) or kNoTexture), topologically discs over the
/// welded vertex ids `weld`. Degenerate faces become charts of their own.
std::vector<std::uint32_t> growCharts(const Mesh& mesh, const std::vector<std::uint32_t>& weld,
                                      const std::vector<std::uint32_t>& adjacency, const SegmentOptions& options,
                                      std::uint32_t& count);

}  // namespace citylod::retex
