// libFuzzer: a PLY tile (plan + read) with a small texture next to it.
#include <cstdlib>

#include "stages/ingest/ingest.h"
#include "fuzz_util.h"

namespace {
const std::uint8_t kJpeg[] = {
#include "tiny_jpeg.inc"
};
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto dir = citylod::fuzz::scratch() / "ply";
  static const bool once = [&] {
    for (const char* n : {"t.jpg", "Tile_+1990_+2690_0.jpg"}) citylod::fuzz::writeFile(dir / n, kJpeg, sizeof kJpeg);
    return true;
  }();
  (void)once;
  citylod::fuzz::writeFile(dir / "tile.ply", data, size);
  citylod::IngestOptions o;
  o.format = "ply";
  const citylod::IngestPlan plan = citylod::planInput((dir / "tile.ply").string(), o);
  for (const auto& s : plan.sources) {
    const citylod::IngestResult r = citylod::readTile(s, plan, o);
    if (!r.diagnostics.hasErrors() && !r.mesh.validate().empty()) std::abort();
  }
  return 0;
}
