// Walking a 3D Tiles tileset.json (1.0 and 1.1): the leaf contents, their transforms and
// bounds, and the frame the reader puts them in.
#pragma once

#include <string>
#include <vector>

#include "engine/core/diagnostics.h"
#include "engine/core/georef.h"
#include "engine/core/mesh.h"
#include "engine/core/mat4.h"

namespace citylod::tiles3d {

/// A tile bounding volume as written: box (12 numbers), region (6) or sphere (4).
struct BoundingVolume {
  enum class Kind { None, Box, Region, Sphere } kind = Kind::None;
  std::vector<double> values;
};

/// One input tile: a b3dm or glb content of a leaf tile.
struct Leaf {
  std::string name;             ///< content path relative to the root tileset's folder ("0123.b3dm")
  std::string path;             ///< absolute, normalized path of the content file
  Mat4 tilesetFromTile = kIdentity;  ///< tile transforms accumulated from the root (root tileset frame)
  Mat4 gltfUpFix = kYUpToZUp;   ///< glTF axes to tile axes, from asset.gltfUpAxis of the naming tileset
  BoundingVolume volume;        ///< the tile's boundingVolume (in its own tile frame; regions in EPSG:4979)
  Box3 bounds;                  ///< axis-aligned bounds of `volume` in the dataset frame
  int depth = 0;                ///< tile depth below the root tile (external tilesets included)
};

/// The parsed tileset and the dataset frame chosen for it.
struct Tileset {
  std::string tilesetPath;  ///< absolute path of the root tileset.json
  std::vector<Leaf> leaves;
  /// The dataset frame (Z up, metres). Georeferenced (ENU at an origin) when the root transform
  /// or the root bounding volume sits in ECEF; else the tileset's own frame, turned Z-up when
  /// the tiling shows its up axis is +Y (see DESIGN note in tiles3d_reader.cpp).
  Georeference georef;
  Mat4 datasetFromTileset = kIdentity;
  bool tilesetYUp = false;  ///< the local tileset frame was found to be Y-up and turned Z-up
  Diagnostics diagnostics;  ///< errors: the tileset as a whole is unusable
};

/// Parses the tileset at `path` (a tileset.json or a folder holding one), follows external
/// tilesets, and lists the leaf contents with transforms and dataset-frame bounds.
/// Never throws on bad input.
Tileset loadTileset(const std::string& path);

/// Axis-aligned bounds in the frame `frameFromTile` maps the tile's frame to; regions are
/// taken through `frameFromEcef`. Empty when the volume is missing or malformed.
Box3 volumeBounds(const BoundingVolume& v, const Mat4& frameFromTile, const Mat4& frameFromEcef);

/// WGS84 geodetic (degrees, metres) from ECEF metres, and back.
void ecefToGeodetic(const double* ecef, double& lonDeg, double& latDeg, double& height);
std::array<double, 3> geodeticToEcef(double lonRad, double latRad, double height);

}  // namespace citylod::tiles3d
