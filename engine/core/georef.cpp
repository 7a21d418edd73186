#include "engine/core/georef.h"

#include <cmath>

namespace citylod {

std::array<double, 16> enuToEcef(double lonDeg, double latDeg, double h) {
  constexpr double a = 6378137.0;
  constexpr double f = 1.0 / 298.257223563;
  constexpr double e2 = f * (2 - f);
  const double lon = lonDeg * M_PI / 180.0, lat = latDeg * M_PI / 180.0;
  const double sl = std::sin(lon), cl = std::cos(lon), sp = std::sin(lat), cp = std::cos(lat);
  const double n = a / std::sqrt(1 - e2 * sp * sp);
  const double x = (n + h) * cp * cl, y = (n + h) * cp * sl, z = (n * (1 - e2) + h) * sp;
  // Columns: east, north, up, origin.
  return {-sl, cl, 0, 0,
          -sp * cl, -sp * sl, cp, 0,
          cp * cl, cp * sl, sp, 0,
          x, y, z, 1};
}

}  // namespace citylod
