// Georeferencing of a production: where its local Z-up frame sits on the Earth.
#pragma once

#include <array>
#include <string>

namespace citylod {

/// The dataset frame is east-north-up metres around `origin` (the SRS origin), so the
/// 3D Tiles root transform is the ENU-at-origin to ECEF (WGS84) matrix. Projected CRSs
/// (e.g. Gauss-Krüger) are treated as locally ENU around the origin; over a city the
/// projection's scale factor and grid convergence stay below what LOD levels resolve.
struct Georeference {
  bool valid = false;        ///< false: local coordinates only, identity root transform
  std::string srs;           ///< the SRS as given (EPSG:xxxx, WKT, ENU:lat,lon)
  double longitudeDeg = 0;   ///< WGS84 longitude of the dataset frame's origin
  double latitudeDeg = 0;    ///< WGS84 latitude of the origin
  double height = 0;         ///< ellipsoidal height of the origin, metres
  /// Column-major 4x4: dataset frame (ENU metres) to ECEF metres. Identity when !valid.
  std::array<double, 16> ecefFromLocal{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
};

/// ENU-at-(lon, lat, h) to ECEF, column-major 4x4, WGS84 ellipsoid.
std::array<double, 16> enuToEcef(double longitudeDeg, double latitudeDeg, double height);

}  // namespace citylod
