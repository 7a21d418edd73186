// Reading one 3D Tiles content (b3dm 1.0 or glb) into a Mesh in the dataset frame.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "engine/core/diagnostics.h"
#include "engine/core/mesh.h"
#include "stages/ingest/ingest.h"
#include "engine/core/mat4.h"

namespace citylod::tiles3d {

/// Where a content's glTF lands: vertex_dataset = datasetFromTile * T(RTC_CENTER) * gltfUpFix *
/// nodeWorld * vertex_gltf (the order of the 3D Tiles spec and cesium-native).
struct ContentPlacement {
  Mat4 datasetFromTile = kIdentity;
  Mat4 gltfUpFix = kYUpToZUp;
};

/// Reads a b3dm or glb file (told apart by magic). Appends problems to `diags`, naming `path`.
/// Returns false on any error; `mesh` is then unspecified.
bool readContentFile(const std::string& path, const ContentPlacement& placement, const IngestOptions& options,
                     Mesh& mesh, Diagnostics& diags);

/// Same on bytes in memory; `name` names the source in diagnostics, `baseDir` resolves
/// external glTF buffers/images.
bool readContent(const std::uint8_t* data, std::size_t size, const std::string& name, const std::string& baseDir,
                 const ContentPlacement& placement, const IngestOptions& options, Mesh& mesh, Diagnostics& diags);

/// A URI with its %XX escapes decoded (invalid escapes are kept as they are).
std::string percentDecode(const std::string& s);

}  // namespace citylod::tiles3d
