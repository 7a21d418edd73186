// `citylod compare REFERENCE CANDIDATE`: the rendered fidelity of a tileset's levels against the
// finest input (issue 3, item 5). See tools/compare/README.md for the viewpoints, the distance
// rule and the metrics.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "engine/core/diagnostics.h"
#include "tools/compare/metrics.h"
#include "tools/compare/raster.h"

namespace citylod::compare {

struct CompareOptions {
  int width = 512, height = 512;    ///< render size, pixels
  double fovYDeg = 60;              ///< vertical field of view, degrees
  double sse = 16;                  ///< pixels: each level is viewed from where its geometricError covers this many
  std::vector<int> levels;          ///< levels (content depths) to score; empty = all
  /// Geometric error (metres) that sets the viewing distance of each scored level, in the order
  /// of `levels` (or of all levels); empty = each level's own (largest geometricError of its tiles).
  /// Used to score different tilesets from the same viewpoints.
  std::vector<double> viewErrors;
  int maxTargets = 6;               ///< look-at points spread over the reference (per level)
  int azimuths = 8;                 ///< oblique views per target (evenly spaced from north)
  double elevationDeg = 45;         ///< elevation of the oblique views, degrees
  bool nadir = true;                ///< also one straight-down view per target
  double tilesetSse = 0;            ///< > 0: also score the whole tileset refined at this SSE (3D Tiles rule)
  bool bytesOnly = false;           ///< list levels and bytes, render nothing
  std::string dumpImages;           ///< folder: write every view's reference and candidate render (PNG)
  /// Samples per pixel side (renderSupersampled): 1 = one sample at each pixel centre, the
  /// texture's trilinear mip level deciding the colour.
  int supersample = 1;
};

/// One scored row: a level, or the whole tileset at an SSE seen from one level's viewpoints.
struct LevelScore {
  std::string label;               ///< "3" or "sse 16 @ 1"
  int level = -1;                  ///< content depth (0 = the coarsest content); for SSE rows the views' level
  std::size_t nodes = 0;           ///< contents drawn (SSE rows: distinct contents over the views)
  std::size_t triangles = 0;
  std::size_t geometryBytes = 0;   ///< content bytes that are not images
  std::size_t textureBytes = 0;    ///< image bytes (bufferViews of images, external image files)
  double geometricError = 0;       ///< largest geometricError of the level's own tiles
  double viewError = 0;            ///< error that set the distance (after clamping 0)
  double distance = 0;             ///< metres, camera to target
  std::size_t views = 0;
  PairStats stats;                 ///< pooled over the views
  double minViewPsnr = 0;          ///< worst view
};

struct CompareReport {
  Diagnostics diagnostics;
  std::size_t referenceTriangles = 0;
  std::vector<LevelScore> rows;
  nlohmann::json json;
  std::string text;
  int exitCode = 0;  ///< 0 ok, 1 some content did not load, 2 reference or candidate unusable
};

/// Scores `candidate` (a tileset.json or its folder) against `reference` (an input production
/// read by stages/ingest, or a tileset whose leaf contents are the reference).
CompareReport runCompare(const std::string& reference, const std::string& candidate, const CompareOptions& options);

/// The viewpoints of one level: up to maxTargets look-at points on the reference (a grid over its
/// XY bounds with cells the width of a nadir view, the non-empty cells picked evenly, each target
/// at its cell's median vertex height), each seen straight down (north up) and from `azimuths`
/// directions at `elevationDeg`, all from `distance` metres.
std::vector<Camera> viewpoints(const Scene& reference, double distance, const CompareOptions& options);

/// Distance at which an error of `geometricError` metres spans `sse` pixels:
/// d = geometricError * height / (2 tan(fovY / 2) * sse).
double viewDistance(double geometricError, const CompareOptions& options);

}  // namespace citylod::compare
