// Image metrics of the fidelity comparison: PSNR and SSIM over the pixels both renders cover.
#pragma once

#include <cstddef>

#include "tools/compare/raster.h"

namespace citylod::compare {

/// Sums of one reference/candidate pair, poolable over many views (add them up, then finish).
struct PairStats {
  std::size_t refCovered = 0;    ///< pixels the reference covers
  std::size_t candCovered = 0;   ///< pixels the candidate covers
  std::size_t bothCovered = 0;   ///< pixels both cover (where PSNR and SSIM are measured)
  double squaredError = 0;       ///< sum over both-covered pixels and R, G, B of (ref - cand)^2
  double ssimSum = 0;            ///< sum of the SSIM map over the pixels counted in ssimPixels
  std::size_t ssimPixels = 0;    ///< both-covered pixels whose window is at least half covered

  void add(const PairStats& o);
  /// 10 log10(255^2 / MSE) over RGB of both-covered pixels; +infinity when identical, NaN when none.
  double psnr() const;
  /// Mean SSIM; NaN when no pixel qualifies.
  double ssim() const;
  /// bothCovered / refCovered (1 when the reference covers nothing).
  double coverage() const;
  /// Pixels only the candidate covers, / refCovered.
  double extra() const;
};

/// SSIM (Wang, Bovik, Sheikh, Simoncelli 2004) on luma Y = 0.299 R + 0.587 G + 0.114 B, 11x11
/// Gaussian window (sigma 1.5), C1 = (0.01*255)^2, C2 = (0.03*255)^2. Masked: only pixels covered
/// by both renders enter a window's statistics (weights renormalized) and the SSIM map is averaged
/// over both-covered pixels whose window weight is at least half of a full window's.
/// Both renders must have the same size.
PairStats scorePair(const Render& reference, const Render& candidate);

}  // namespace citylod::compare
