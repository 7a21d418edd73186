// libFuzzer: the strict GLB and b3dm container parsers (stages/gltf/glb.h).
#include <cstdlib>

#include "stages/gltf/glb.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  citylod::GlbView g;
  std::string error, warning;
  if (citylod::parseGlb(data, size, g, error, warning)) {
    if (g.bin != nullptr && (g.bin < data || g.bin + g.binSize > data + size)) std::abort();  // view inside input
  }
  citylod::B3dmView b;
  if (citylod::parseB3dm(data, size, b, error, warning)) {
    if (b.glbOffset + b.glbSize > size) std::abort();
    citylod::GlbView inner;
    (void)citylod::parseGlb(data + b.glbOffset, b.glbSize, inner, error, warning);
  }
  return 0;
}
