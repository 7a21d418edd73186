// Atlas packing: charts (polygons in texel units) in, placements out.
//
// Standard C++ only (no other dependency), so the library also builds on a GPU machine that
// has CUDA and nothing else. The CUDA path (pack_cuda.cu, CITYLOD_WITH_CUDA) evaluates the
// same candidates with the same score and tie-breaking, so it gives the same placements,
// bit for bit, as the CPU path; its whole placement loop runs in one persistent kernel.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace citylod::pack {

/// One chart: triangles in texel units (any origin; the packer moves and rotates them).
struct Chart {
  std::vector<std::array<float, 6>> triangles;  ///< x0,y0, x1,y1, x2,y2 per triangle, texels
};

struct PackOptions {
  int gutter = 2;            ///< texels of free space around every chart (dilated before placing)
  bool sharedGutter = false; ///< false: each chart owns its gutter (charts 2*gutter apart); true: neighbours
                             ///< share it (chart texels at least gutter free texels apart)
  int maxPageSize = 4096;    ///< texels per page side; a chart larger than this is scaled down (reported)
  int pageMultiple = 4;      ///< page sides are rounded up to a multiple of this
  int rotations = 4;         ///< templates per chart: 1 (none), 2 (0/90 deg), 4 (right angles)
  int widthTrials = 1;       ///< pack with this many page widths (x1, x0.94, x1.06, x0.88, ...) and keep the
                             ///< least page area; the trials run concurrently (GPU: one launch)
  bool useCuda = false;      ///< evaluate candidates on the GPU when built with CUDA and one is present
  unsigned threads = 0;      ///< CPU threads, 0 = all: chart preparation (at most 4) and independent sets / width
                             ///< trials; one chart set's placement loop runs on one thread (results do not depend on it)
};

/// Where a chart went. A chart point p (texels, chart frame) lands on page `page` at
///   rotate(p - origin, rotation) + (x, y)
/// where origin is the chart's bounding-box minimum floored to whole texels (so integer offsets
/// keep the source texel grid) and rotate turns by rotation*90 degrees counter-clockwise in a
/// y-down image frame, then shifts back into the positive quadrant by the chart's raster size
/// W x H (W = max(1, ceil(max.x - origin.x)), likewise H; times scale when scaled):
///   rotation 1: (qy, W - qx)   2: (W - qx, H - qy)   3: (H - qy, qx)
/// The chart's texels are those its triangles overlap (conservative raster of the open texel
/// squares); each chart owns a further `gutter` texels around them (square dilation), so two
/// charts' texels are at least 2*gutter apart (with sharedGutter: gutter apart), and every
/// chart texel with its gutter lies inside the page.
struct Placement {
  std::uint32_t page = 0;
  std::int32_t x = 0, y = 0;   ///< texel offset of the rotated chart's bounding box on the page
  std::uint8_t rotation = 0;   ///< 0..3, quarter turns
  float scale = 1;             ///< < 1 only when the chart had to be shrunk to fit maxPageSize
};

struct PackStats {
  double netUtilization = 0;    ///< chart texels (rasterized, no gutter) / page texels, all pages
  double grossUtilization = 0;  ///< chart texels with gutter / page texels
  std::vector<double> netPerPage;
  /// Upper bound of netUtilization for these charts and gutter, whatever the packing: chart
  /// texels / the texels each chart must own (dilated by the gutter; by gutter/2 when shared).
  double netBound = 0;
  std::size_t scaledCharts = 0;
  std::size_t chartTexels = 0;  ///< rasterized chart texels, no gutter
  std::size_t grossTexels = 0;  ///< chart texels with their gutter
  std::size_t pageTexels = 0;   ///< sum of page areas
  bool usedCuda = false;        ///< the candidate search ran on the GPU
};

struct PackResult {
  std::vector<Placement> placements;                  ///< one per input chart, same order
  std::vector<std::array<std::int32_t, 2>> pageSizes;  ///< width, height of each page
  PackStats stats;
  std::string error;  ///< non-empty when packing failed (e.g. CUDA requested but unusable)
};

/// Packs `charts` into as few pages as it can. Deterministic for given charts and options
/// (independent of `threads`; the CUDA path gives the same placements). Thread-safe: calls may
/// run concurrently. Score: see pack.cpp (lowest bottom edge, then leftmost, then rotation).
/// Working set: about 2 * maxPageSize^2 / 8 bytes per open page plus the charts' bitmaps.
PackResult packCharts(const std::vector<Chart>& charts, const PackOptions& options);

/// The pack queue: packs many independent chart sets (e.g. many nodes' charts, or one set per
/// atlas) at once; result i equals packCharts(sets[i], options) bit for bit. On the GPU all
/// sets go to the device in one launch and run concurrently on groups of thread blocks; on
/// the CPU the sets run in parallel on `threads` threads.
std::vector<PackResult> packChartSets(const std::vector<std::vector<Chart>>& sets, const PackOptions& options);

/// Maps a chart-frame point (texels) to page texels for `placement` (same rule as packing).
std::array<float, 2> mapPoint(const Chart& chart, const Placement& placement, float x, float y);

/// Writes `charts` as a chart-set file (bench/pack/chart_file.h format, one atlas of size 0x0)
/// for bench_pack; false when the file cannot be written.
bool writeChartSet(const std::string& path, const std::vector<Chart>& charts);

/// True when this build has the CUDA path and a device is usable.
bool cudaAvailable();

}  // namespace citylod::pack
