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

}  // namespace citylod
