// libFuzzer: the MTL of an OBJ tile (fixed OBJ and texture, fuzzed material library).
#include <cstdlib>

#include "stages/ingest/ingest.h"
#include "fuzz_util.h"

namespace {
const std::uint8_t kJpeg[] = {
#include "tiny_jpeg.inc"
};
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto dir = citylod::fuzz::scratch() / "mtl" / "Tile_+000_+000";
  static const bool once = [&] {
    const std::string obj = "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nusemtl m\nf 1/1 2/2 3/3\n";
    citylod::fuzz::writeFile(dir / "Tile_+000_+000.obj", reinterpret_cast<const std::uint8_t*>(obj.data()), obj.size());
    citylod::fuzz::writeFile(dir / "t.jpg", kJpeg, sizeof kJpeg);
    return true;
  }();
  (void)once;
  citylod::fuzz::writeFile(dir / "m.mtl", data, size);
  citylod::IngestOptions o;
  o.format = "obj";
  const citylod::IngestPlan plan = citylod::planInput(dir.parent_path().string(), o);
  for (const auto& s : plan.sources) {
    const citylod::IngestResult r = citylod::readTile(s, plan, o);
    if (!r.diagnostics.hasErrors() && !r.mesh.validate().empty()) std::abort();
  }
  return 0;
}
