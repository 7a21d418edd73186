// Export: 3D Tiles 1.1 (tileset.json + one .glb per node) or 3D Tiles 1.0 (.b3dm).
//
// A node's glb: positions relative to the node's content centre (a glTF node translation
// carries the centre, so float positions keep millimetres over a city), converted from the
// dataset's Z-up frame to glTF's Y-up ((x, y, z) -> (x, z, -y)); one primitive per texture
// with an unlit material (KHR_materials_unlit); geometry compressed with
// KHR_draco_mesh_compression unless disabled; JPEG (default) or WebP (EXT_texture_webp) images.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "engine/core/diagnostics.h"
#include "engine/core/georef.h"
#include "engine/core/mesh.h"
#include "engine/core/node.h"

namespace citylod {

struct ExportOptions {
  std::string imageFormat = "jpeg";  ///< "jpeg" (source JPEGs passed through untouched), "webp"
  int jpegQuality = 90;              ///< 1..100, used when a texture must be re-encoded as JPEG
  int webpQuality = 90;              ///< 1..100
  bool draco = true;                 ///< KHR_draco_mesh_compression on every primitive
  int dracoPositionBits = 16;        ///< quantization bits of positions (per node box)
  int dracoTexcoordBits = 14;        ///< quantization bits of UVs
  int dracoSpeed = 5;                ///< Draco encoder speed 0 (best) .. 10 (fastest)
  bool b3dm = false;                 ///< write 3D Tiles 1.0 .b3dm instead of .glb
  /// Leaves re-atlased from their own textures when exported (the engine calls stages/lod
  /// rebakeLeaf; encodeNode does not read it).
  bool rebakeLeaves = false;
};

/// Encodes one node's mesh as a binary glTF (or b3dm, per options). Deterministic.
/// Errors (a texture that cannot be decoded/encoded, an empty mesh) go to `diagnostics`
/// and give an empty result.
std::vector<std::uint8_t> encodeNode(const Mesh& mesh, const ExportOptions& options, Diagnostics& diagnostics);

/// Empty when `options` are usable, else what is wrong (for the config parser and encodeNode).
std::string validateExportOptions(const ExportOptions& options);

/// The point a node's glb is centred on (its glTF node translation, in the dataset frame):
/// the centre of the mesh's bounds.
std::array<double, 3> contentCenter(const Mesh& mesh);

/// File name of a node's content inside the output folder, e.g. "tiles/L3/L3_0_5.glb".
std::string contentPath(const TileKey& key, const ExportOptions& options);

/// Builds tileset.json for `nodes` (any order; every node's ancestors must be present).
/// Nodes with triangles == 0 get no content. Bounding volumes are boxes in the dataset
/// frame (Z up) that hold the node's subtree; geometricError is taken from NodeInfo and
/// raised where needed so it never increases towards the leaves; the root carries
/// `georef.ecefFromLocal` as its transform. Boxes are padded by 5 mm plus half a Draco
/// quantization step of their largest extent, so quantized vertices stay inside. Several
/// top-level nodes get a synthetic empty root. asset.version is "1.1" ("1.0" when
/// options.b3dm, for viewers that predate 1.1). Returns the JSON text (pretty, deterministic).
std::string buildTilesetJson(const std::vector<NodeInfo>& nodes, const Georeference& georef,
                             const ExportOptions& options);

/// One tile of an explicit output tree (the merge pass's): the tile's info (key = its place,
/// content when triangles > 0, content at contentPath(key)) and its parent in the output tree,
/// which need not be key.parent() (a merged node's children are two levels below its key).
struct OutputTile {
  NodeInfo info;
  std::optional<TileKey> parent;  ///< none for a top tile
};

/// buildTilesetJson over an explicit tree; every parent named must be in `tiles`.
std::string buildTilesetJson(const std::vector<OutputTile>& tiles, const Georeference& georef,
                             const ExportOptions& options);

}  // namespace citylod
