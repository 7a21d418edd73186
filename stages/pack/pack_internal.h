// Internals shared by the CPU packer (pack.cpp) and its CUDA twin (pack_cuda.cu).
// Not part of the public interface.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace citylod::pack::detail {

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
  std::vector<std::uint8_t> sqRowAny[4];  ///< whether row y of freeSq[l] has any bit
};

/// The GPU candidate search. One instance per packCharts call (not shared between threads).
class CudaSearch {
 public:
  CudaSearch();
  ~CudaSearch();
  CudaSearch(const CudaSearch&) = delete;
  CudaSearch& operator=(const CudaSearch&) = delete;
  /// Empty when usable, else why not.
  std::string init();
  /// Registers page `index` (== number of pages added before) and uploads it whole.
  bool addPage(const PageGrid& page);
  /// Uploads rows [y0, y0+n) of page `index` (occupancy and maxRun).
  bool updateRows(int index, const PageGrid& page, int y0, int n);
  /// Minimum key over all valid (template, y, x) on page `index`; kNoKey when none fits.
  std::uint64_t findBest(int index, const PageGrid& page, const Mask* masks, int count);
  std::string error() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

bool cudaDevicePresent();

}  // namespace citylod::pack::detail
