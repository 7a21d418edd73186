// libFuzzer: tileset.json parsing and walking (tiles3d::loadTileset), contents not read.
#include "stages/ingest/tiles3d/tileset.h"
#include "fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto p = citylod::fuzz::scratch() / "tileset.json";
  citylod::fuzz::writeFile(p, data, size);
  const citylod::tiles3d::Tileset t = citylod::tiles3d::loadTileset(p.string());
  (void)t;
  return 0;
}
