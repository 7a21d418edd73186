// Georeferencing of a production: where its local Z-up frame sits on the Earth.
#pragma once

#include <array>
#include <optional>
#include <string>

namespace citylod {

/// The dataset frame is east-north-up metres around `origin` (the SRS origin), so the
/// 3D Tiles root transform is the ENU-at-origin to ECEF (WGS84) matrix. Projected CRSs
/// (e.g. Gauss-Krüger) are treated as locally ENU around the origin; over a city the
/// projection's scale factor and grid convergence stay below what LOD levels resolve.
struct Georeference {
  bool valid = false;        ///< false: local coordinates only, identity root transform
  std::string srs;           ///< the SRS as given (EPSG:xxxx, WKT, ENU:lat,lon)
  std::string source;        ///< where it came from: "metadata.xml", "options", "tileset", "" (none)
  double longitudeDeg = 0;   ///< WGS84 longitude of the dataset frame's origin
  double latitudeDeg = 0;    ///< WGS84 latitude of the origin
  double height = 0;         ///< ellipsoidal height of the origin, metres (after the vertical corrections below)
  std::array<double, 3> srsOrigin{0, 0, 0};  ///< the dataset frame's origin in the SRS's units (SRSOrigin)
  /// Heights (GeorefOptions): the datum the input's heights are on ("ellipsoidal" or "egm96"),
  /// the geoid undulation N added at the origin (egm96: ellipsoidal = orthometric + N; 0 for
  /// ellipsoidal) and the user's height offset, both already in `height` and `ecefFromLocal`.
  std::string verticalDatum = "ellipsoidal";
  double geoidUndulation = 0;
  double heightOffset = 0;
  /// Column-major 4x4: dataset frame (ENU metres) to ECEF metres. Identity when !valid.
  std::array<double, 16> ecefFromLocal{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
};

/// The georeference the user gives (command line `--srs`, `--origin`; config `georef.*`).
/// Every field changes every output, so all of them enter the ingest phase's hash.
struct GeorefOptions {
  /// `georef.srs` / `--srs`: "EPSG:n", a WKT (or PROJ string), or the path of a file holding one
  /// (read when the input is planned). With metadata.xml it replaces the file's <SRS> (the
  /// SRSOrigin stays); without, the input's coordinates are in this SRS: the dataset frame's
  /// origin is then `origin` when given, else the centre of the tiles' bounds.
  std::string srs;
  /// `georef.origin` / `--origin LAT,LON,H`: WGS84 latitude, longitude (degrees) and height
  /// (metres, on `vertical`) of the input's (0, 0, 0): the frame is ENU there. Replaces
  /// metadata.xml's SRSOrigin when given.
  std::optional<std::array<double, 3>> origin;
  double heightOffset = 0;  ///< `georef.height_offset`: metres added to every height
  /// `georef.vertical`: the datum of the input's heights: "ellipsoidal" (WGS84 ellipsoid, as
  /// 3D Tiles wants) or "egm96" (orthometric on EGM96: the undulation at the origin is added,
  /// from PROJ and the grid egm96_15.gtx of Debian's proj-data).
  std::string vertical = "ellipsoidal";

  bool givesPlacement() const { return !srs.empty() || origin.has_value(); }
};

/// Parses "LAT,LON,H" (or "LAT,LON": H = 0; commas and/or spaces) into {lat, lon, h}. False on
/// anything else or out-of-range values.
bool parseOriginLatLonH(const std::string& text, std::array<double, 3>& out);

/// ENU-at-(lon, lat, h) to ECEF, column-major 4x4, WGS84 ellipsoid.
std::array<double, 16> enuToEcef(double longitudeDeg, double latitudeDeg, double height);

}  // namespace citylod
