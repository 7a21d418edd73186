// libFuzzer: the JPEG paths of ingest: the header readers (no decode) and the 1/8-scale decode
// check (libjpeg). Whatever the header reader accepts must have a sane size.
#include <cstdlib>

#include "stages/ingest/jpeg_check.h"
#include "stages/ingest/tiles3d/image_header.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  citylod::Texture t;
  if (citylod::tiles3d::readImageHeader(data, size, t) && (t.width == 0 || t.height == 0)) std::abort();
  std::uint32_t w = 0, h = 0;
  (void)citylod::checkJpegDecodes(data, size, w, h);
  return 0;
}
