// libFuzzer: one ContextCapture .osgb file through osgb::readFile: OpenSceneGraph's deserializers
// (not instrumented) fed by our bounds-checked iterator (stages/ingest/osgb/osgb_stream.h), then
// our scene walk and embedded-JPEG mapping. See RESULTS.md for what it found.
#include <cstdlib>

#include "stages/ingest/osgb/osgb_file.h"
#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto p = citylod::fuzz::scratch() / "Tile_+000_+000.osgb";
  citylod::fuzz::writeFile(p, data, size);
  citylod::osgb::FileContent c;
  citylod::Diagnostics d;
  if (citylod::osgb::readFile(p.string(), c, d) && !c.mesh.validate().empty()) std::abort();
  (void)citylod::osgb::scanChildNames(std::string(reinterpret_cast<const char*>(data), size));
  return 0;
}
