// ContextCapture metadata.xml: the production's SRS and SRS origin, and the georeference
// (ENU-at-origin to ECEF) computed from them with PROJ.
#pragma once

#include <array>
#include <string>

#include "engine/core/diagnostics.h"
#include "engine/core/georef.h"

namespace citylod {

struct ProductionMetadata {
  std::string srs;                       ///< <SRS>: "EPSG:4547", a WKT, or "ENU:lat,lon"
  std::array<double, 3> srsOrigin{0, 0, 0};  ///< <SRSOrigin>, in the SRS's units
  bool hasOrigin = false;
};

/// Parses `path` (a ContextCapture metadata.xml). Problems go to `diagnostics` (naming the
/// file) and give false.
bool parseMetadataXml(const std::string& path, ProductionMetadata& out, Diagnostics& diagnostics);

/// Locates the SRS origin on the WGS84 ellipsoid. A WKT is used whole (its parameters are the
/// truth even where its AUTHORITY code disagrees; see ../shared/data/README.md traps), EPSG
/// codes through PROJ's database, "ENU:lat,lon" directly. Axis order is normalized to
/// longitude/easting first. Errors (unknown SRS) go to `diagnostics`; then !valid.
Georeference georeferenceFrom(const ProductionMetadata& metadata, const std::string& file,
                              Diagnostics& diagnostics);

/// The georeference the user gives (GeorefOptions: `--srs`, `--origin`), with metadata.xml
/// (`metadata` not null) or without. `origin` given: ENU at that point (an `srs` given too is
/// checked with PROJ and recorded). `srs` alone: with metadata.xml it replaces <SRS>, the
/// SRSOrigin stays; without, the dataset frame's origin is `srsOriginWithout` (in the SRS's
/// units: the caller's centre of the tiles). `srs` naming a file: its text is the SRS.
/// Errors go to `diagnostics` naming `where`; then !valid.
Georeference georeferenceFromOptions(const GeorefOptions& options, const ProductionMetadata* metadata,
                                     const std::array<double, 3>& srsOriginWithout, const std::string& where,
                                     Diagnostics& diagnostics);

/// Applies GeorefOptions::vertical and heightOffset to a valid georeference: the origin's
/// height gets the geoid undulation (egm96) and the offset, the root transform moves along the
/// origin's up axis by as much; both are recorded in `g`. False (an error naming `where`) for an
/// unknown datum, a missing geoid grid, or a height option on an input without georeference.
bool applyHeightOptions(Georeference& g, const GeorefOptions& options, const std::string& where,
                        Diagnostics& diagnostics);

/// EGM96 geoid undulation N (metres; ellipsoidal height = orthometric height + N) at a WGS84
/// point, from PROJ's vgridshift and the grid egm96_15.gtx (Debian's proj-data:
/// /usr/share/proj/egm96_15.gtx; else PROJ's search path, also as us_nga_egm96_15.tif).
/// False with `error` set when no grid can be used. `grid` gets the grid used.
bool egm96Undulation(double latitudeDeg, double longitudeDeg, double& undulation, std::string& error,
                     std::string* grid = nullptr);

}  // namespace citylod
