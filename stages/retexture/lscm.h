// Least Squares Conformal Maps (Lévy, Petitjean, Ray, Maillot 2002, "Least squares conformal
// maps for automatic texture atlas generation"), for one chart.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

namespace citylod::retex {

/// Parameterizes a chart: `positions` (metres, chart-local vertex ids), `triangles` indexing
/// them. Pins the two vertices farthest apart along the chart's longest box axis and solves the
/// conformal energy in least squares (Eigen, normal equations, sparse Cholesky). The result is
/// scaled so that the total UV area equals the total surface area (UV in metres) and mirrored
/// if needed so most triangles keep their orientation. Returns false when the solve failed or
/// the chart has no area.
bool lscm(const std::vector<std::array<double, 3>>& positions,
          const std::vector<std::array<std::uint32_t, 3>>& triangles, std::vector<std::array<double, 2>>& uv);

/// Quality of a parameterization (UV in metres, area-normalized as lscm() leaves it).
struct ParamQuality {
  std::size_t flipped = 0;   ///< triangles of non-positive UV area (zero-area 3D triangles ignored)
  double maxStretch = 1;     ///< max over triangles of max(sigma_max, 1/sigma_min)
  /// With a bound > 0: the triangles (indices into `triangles`) flipped or stretched above it.
  std::vector<std::uint32_t> bad;
};
ParamQuality paramQuality(const std::vector<std::array<double, 3>>& positions,
                          const std::vector<std::array<std::uint32_t, 3>>& triangles,
                          const std::vector<std::array<double, 2>>& uv, double bound = 0);

}  // namespace citylod::retex
