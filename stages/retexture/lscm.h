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

/// Scales (and mirrors, where most of its UV area is negative) a map so that its UV area equals
/// the surface area of its non-degenerate triangles, as lscm() and arap() leave theirs. False
/// when the map has no area.
bool normalizeMap(const std::vector<std::array<double, 3>>& positions,
                  const std::vector<std::array<std::uint32_t, 3>>& triangles, std::vector<std::array<double, 2>>& uv);

/// As-rigid-as-possible refinement (Liu, Zhang, Xu, Gotsman, Gortler 2008, "A local/global
/// approach to mesh parameterization") of a chart's map `uv` (e.g. LSCM's): `iterations`
/// local/global rounds a pass with cotangent weights (clamped positive), each triangle's
/// weighted by mean area / its area (in [1, 1000]: the stretch bound is per triangle, so
/// slivers must count). It spreads the area distortion a conformal map leaves on a bumpy
/// chart, which is what the stretch check rejects. With `bound` > 0, up to `passes` passes:
/// after a pass whose worst triangle stretches over `bound`, the triangles over 3/4 of it weigh
/// (stretch / (3/4 bound))^2 more (at most 100x a pass) and the next pass starts from its map;
/// the pass with the least worst stretch is returned; passes stop early when the third still
/// folds a triangle. Rescaled to UV area = surface area and
/// mirrored like lscm(). Returns false (uv unchanged) when the solve failed or no pass gave a
/// finite map.
bool arap(const std::vector<std::array<double, 3>>& positions,
          const std::vector<std::array<std::uint32_t, 3>>& triangles, std::vector<std::array<double, 2>>& uv,
          int iterations = 10, double bound = 0, int passes = 1);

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
