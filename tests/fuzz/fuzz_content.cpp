// libFuzzer: one 3D Tiles content (b3dm or glb: containers, glTF JSON, accessors, Draco, images)
// through tiles3d::readContent. A content that reads must give a valid mesh.
#include <cstdlib>

#include "stages/ingest/tiles3d/content.h"
#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  citylod::Mesh mesh;
  citylod::Diagnostics d;
  citylod::IngestOptions o;
  o.maxTextureSize = 4096;
  if (citylod::tiles3d::readContent(data, size, "fuzz.b3dm", citylod::fuzz::scratch().string(), {}, o, mesh, d) &&
      !mesh.validate().empty())
    std::abort();
  return 0;
}
