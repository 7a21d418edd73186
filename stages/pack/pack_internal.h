// Internals shared by the CPU packer (pack.cpp) and its CUDA twin (pack_cuda.cu).
// Not part of the public interface.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#if defined(__CUDACC__)
#define CITYLOD_PACK_HD __host__ __device__ __forceinline__
#else
#define CITYLOD_PACK_HD inline
#endif

namespace citylod::pack::detail {

/// Bit i of the result: bits [i, i + len) of the 128-bit window (lo, hi) all set, 1 <= len <= 64.
/// The run test of both searches (pack.cpp, pack_cuda.cu).
CITYLOD_PACK_HD std::uint64_t erodeWindow(std::uint64_t lo, std::uint64_t hi, int len) {
  int span = 1;
  while (span * 2 <= len) {
    lo &= (lo >> span) | (hi << (64 - span));
    hi &= hi >> span;
    span *= 2;
  }
  if (span < len) {
    const int d = len - span;
    lo &= (lo >> d) | (hi << (64 - d));
  }
  return lo;
}

/// A packed bitmap: `words` 64-bit words per row, bit i of word k is column 64k+i.
/// keyRow/keyOff/keyLen: the longest run of set bits (first one in raster order); a
/// placement needs a free run of keyLen texels in page row y+keyRow (necessary condition).
struct Mask {
  int w = 0, h = 0, words = 0;
  std::vector<std::uint64_t> bits;
  int keyRow = 0, keyOff = 0, keyLen = 0;
  int sq = 0, sqX = 0, sqY = 0;  ///< largest solid square (side 4..32, power of 2) and where; 0: none
  struct Probe { int level, x, y; };
  std::vector<Probe> probes;     ///< further solid squares (level: side 4<<level) spread over the shape
  /// Runs of set bits, row | a << 16 | len << 32 (row `row` set over columns [a, a + len)), the
  /// key row's runs first: the CPU search tests 64 placements at a time against them.
  std::vector<std::uint64_t> runs;
};

/// Candidate key, smaller is better: bottom edge (y + h) first, then x, then template index.
/// Total order, so any search that finds the minimum over all valid candidates agrees.
inline std::uint64_t makeKey(int bottom, int x, int t) {
  return (std::uint64_t(std::uint32_t(bottom)) << 32) | (std::uint64_t(std::uint32_t(x)) << 8) | std::uint64_t(t);
}
constexpr std::uint64_t kNoKey = ~std::uint64_t(0);
inline int keyBottom(std::uint64_t k) { return int(k >> 32); }
inline int keyX(std::uint64_t k) { return int((k >> 8) & 0xFFFFFFu); }
inline int keyTemplate(std::uint64_t k) { return int(k & 0xFFu); }

/// Page occupancy: hlimit rows of `stride` words; bits at columns >= wlimit are set.
/// maxRun[y]: longest run of free texels in row y.
struct PageGrid {
  int wlimit = 0, hlimit = 0, stride = 0;
  std::vector<std::uint64_t> occ;
  std::vector<std::int32_t> maxRun;
  int usedW = 0, usedH = 0;
  /// freeSq[l]: bit (x, y) set when the square of side 4<<l at (x, y) is free (l = 0..3);
  /// rowSq[l]: the horizontal runs it is made of. A CPU pruning only.
  std::vector<std::uint64_t> freeSq[4], rowSq[4];
  /// sqWords[l]: per row of freeSq[l], (stride + 63) / 64 words whose bit w says word w of that
  /// row has a bit set (the search visits only those words).
  std::vector<std::uint64_t> sqWords[4];
};

/// One chart set prepared for the GPU placement loop (pack_cuda.cu). Charts are in packing
/// order; chart k's templates are tmpl[chartTmpl[k] .. chartTmpl[k+1]).
struct GpuTemplate {
  std::int32_t w = 0, h = 0, words = 0, keyRow = 0, keyOff = 0, keyLen = 0;
  std::int64_t testOff = 0, commitOff = 0;  ///< first word of the test / commit mask in `bits`
  std::int64_t runOff = 0;                  ///< the test mask's Mask::runs in GpuJob::runs
  std::int32_t nruns = 0;
  std::int32_t sq = 0, sqX = 0, sqY = 0;    ///< Mask::sq and where (0: no solid square)
  std::int32_t nprobes = 0;                 ///< Mask::probes (at most kGpuProbes)
  std::int32_t probe[6][3] = {};            ///< level, x, y
};
constexpr int kGpuProbes = 6;
/// Chart preparation on the GPU (pack_cuda.cu, cudaPrepare): the same templates as pack.cpp's
/// prepare() (raster, dilation, rotations, duplicates dropped, key run, solid squares and probes,
/// row runs), computed on the device for many charts at once; the templates stay there for
/// cudaPlace. The host gives each chart's frame and its triangles in that frame.
struct GpuPrepIn {
  int gutter = 2, nrot = 4;
  bool shared = false;
  std::vector<std::int32_t> w, h;        ///< per chart: raster size (w = 0: empty chart)
  std::vector<std::int32_t> degX, degY;  ///< per chart: the first vertex's texel (a chart with no texel owns it)
  std::vector<std::int64_t> tri;         ///< per chart + 1: its triangles are [tri[c], tri[c + 1])
  std::vector<double> p;                 ///< per triangle: 6 coordinates in the chart's frame (scaled)
  std::vector<std::int32_t> box;         ///< per triangle: x0, x1, y0, y1 (clamped texel bounding box)
};
struct GpuPrepOut {
  std::vector<std::uint64_t> texels, gross, own;  ///< per chart (Prepared's counts)
  std::vector<std::uint8_t> kept;                 ///< per chart 5: templates kept, then their rotations
  std::shared_ptr<void> dev;                      ///< device templates (chart c's at slots 4c..), runs, masks
};
/// Empty when done, else why not.
std::string cudaPrepare(const GpuPrepIn& in, GpuPrepOut& out);

struct GpuJob {
  int hlimit = 0;                         ///< page height limit (maxPageSize)
  /// Device-prepared (cudaPrepare): its output, chart k's templates at slots chartTmpl[2k] ..
  /// + chartTmpl[2k + 1] and boxArea = the sum of the charts' box areas; tmpl/bits/runs unused.
  std::shared_ptr<void> dev;
  double boxArea = 0;
  std::vector<std::int32_t> chartTmpl;    ///< n + 1 entries (host-prepared), 2n (device-prepared)
  std::vector<GpuTemplate> tmpl;
  std::vector<std::uint64_t> bits;
  std::vector<std::uint64_t> runs;        ///< test masks' row runs (Mask::runs), see GpuTemplate::runOff
  std::vector<std::int32_t> newPageW;     ///< width of a page opened for chart k
  // Results: per chart (packing order) its page and winning key; per page wlimit, usedW, usedH.
  std::vector<std::uint32_t> page;
  std::vector<std::uint64_t> key;
  std::vector<std::array<std::int32_t, 3>> pages;
};

/// Places every job's charts on the GPU: the whole loop (search, deterministic reduction,
/// commit, next chart) runs in one persistent kernel; jobs run concurrently on block groups.
/// Empty when done, else why not.
std::string cudaPlace(std::vector<GpuJob*>& jobs);

bool cudaDevicePresent();

}  // namespace citylod::pack::detail
