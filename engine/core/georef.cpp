#include "engine/core/georef.h"

#include <cmath>
#include <locale>
#include <sstream>

namespace citylod {

bool parseOriginLatLonH(const std::string& text, std::array<double, 3>& out) {
  std::string t = text;
  for (auto& c : t)
    if (c == ',' || c == ';') c = ' ';
  std::istringstream in(t);
  in.imbue(std::locale::classic());
  double v[3] = {0, 0, 0};
  int n = 0;
  double x;
  while (in >> x) {
    if (n == 3) return false;
    v[n++] = x;
  }
  if (!in.eof() || n < 2) return false;
  for (double d : v)
    if (!std::isfinite(d)) return false;
  if (std::abs(v[0]) > 90 || std::abs(v[1]) > 180) return false;
  out = {v[0], v[1], v[2]};
  return true;
}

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
