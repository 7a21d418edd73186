// libFuzzer: an OBJ tile (plan + read, through stages/ingest/ingest.h) with a fixed MTL and
// texture next to it. A tile that reads must be a valid mesh.
#include <cstdlib>

#include "stages/ingest/ingest.h"
#include "fuzz_util.h"

namespace {
const std::uint8_t kJpeg[] = {
#include "tiny_jpeg.inc"
};
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto dir = citylod::fuzz::scratch() / "obj" / "Tile_+000_+000";
  static const bool once = [&] {
    const std::string mtl = "newmtl m\nmap_Kd t.jpg\n";
    citylod::fuzz::writeFile(dir / "m.mtl", reinterpret_cast<const std::uint8_t*>(mtl.data()), mtl.size());
    citylod::fuzz::writeFile(dir / "t.jpg", kJpeg, sizeof kJpeg);
    return true;
  }();
  (void)once;
  citylod::fuzz::writeFile(dir / "Tile_+000_+000.obj", data, size);
  citylod::IngestOptions o;
  o.format = "obj";
  const citylod::IngestPlan plan = citylod::planInput(dir.parent_path().string(), o);
  for (const auto& s : plan.sources) {
    const citylod::IngestResult r = citylod::readTile(s, plan, o);
    if (!r.diagnostics.hasErrors() && !r.mesh.validate().empty()) std::abort();
  }
  return 0;
}
