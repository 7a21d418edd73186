// Image header parsing (JPEG SOFn, PNG IHDR, WebP VP8/VP8L/VP8X), so a reader can describe a
// texture without decoding it.
#include "stages/ingest/tiles3d/image_header.h"

namespace citylod::tiles3d {

namespace {
std::uint32_t be16(const std::uint8_t* p) { return std::uint32_t(p[0]) << 8 | p[1]; }
std::uint32_t be32(const std::uint8_t* p) { return be16(p) << 16 | be16(p + 2); }
std::uint32_t le16(const std::uint8_t* p) { return std::uint32_t(p[1]) << 8 | p[0]; }
std::uint32_t le24(const std::uint8_t* p) { return std::uint32_t(p[2]) << 16 | le16(p); }

bool jpegHeader(const std::uint8_t* d, std::size_t n, Texture& t) {
  std::size_t i = 2;  // after SOI
  while (i + 4 <= n) {
    if (d[i] != 0xFF) return false;
    const std::uint8_t m = d[i + 1];
    if (m == 0xFF) {  // fill byte
      ++i;
      continue;
    }
    if (m == 0xD8 || m == 0x01 || (m >= 0xD0 && m <= 0xD7)) {  // markers without a length
      i += 2;
      continue;
    }
    if (m == 0xD9 || m == 0xDA) return false;  // EOI / SOS before any frame header
    const std::size_t len = be16(d + i + 2);
    if (len < 2 || i + 2 + len > n) return false;
    const bool sof = m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC;
    if (sof) {
      if (len < 8) return false;
      t.height = be16(d + i + 5);
      t.width = be16(d + i + 7);
      t.channels = d[i + 9];
      return t.width > 0 && t.height > 0 && (t.channels == 1 || t.channels == 3 || t.channels == 4);
    }
    i += 2 + len;
  }
  return false;
}

bool pngHeader(const std::uint8_t* d, std::size_t n, Texture& t) {
  if (n < 26 || be32(d + 8) != 13 || d[12] != 'I' || d[13] != 'H' || d[14] != 'D' || d[15] != 'R') return false;
  t.width = be32(d + 16);
  t.height = be32(d + 20);
  switch (d[25]) {
    case 0: t.channels = 1; break;
    case 2: case 3: t.channels = 3; break;
    case 4: case 6: t.channels = 4; break;  // grey+alpha decodes to RGBA like RGBA
    default: return false;
  }
  return t.width > 0 && t.height > 0;
}

bool webpHeader(const std::uint8_t* d, std::size_t n, Texture& t) {
  if (n < 30) return false;
  const std::uint8_t* c = d + 12;
  if (c[0] == 'V' && c[1] == 'P' && c[2] == '8' && c[3] == ' ') {
    if (d[23] != 0x9D || d[24] != 0x01 || d[25] != 0x2A) return false;
    t.width = le16(d + 26) & 0x3FFF;
    t.height = le16(d + 28) & 0x3FFF;
    t.channels = 3;
  } else if (c[0] == 'V' && c[1] == 'P' && c[2] == '8' && c[3] == 'L') {
    if (d[20] != 0x2F) return false;
    const std::uint32_t bits = le16(d + 21) | std::uint32_t(le16(d + 23)) << 16;
    t.width = (bits & 0x3FFF) + 1;
    t.height = ((bits >> 14) & 0x3FFF) + 1;
    t.channels = (bits >> 28) & 1 ? 4 : 3;
  } else if (c[0] == 'V' && c[1] == 'P' && c[2] == '8' && c[3] == 'X') {
    t.channels = d[20] & 0x10 ? 4 : 3;
    t.width = le24(d + 24) + 1;
    t.height = le24(d + 27) + 1;
  } else {
    return false;
  }
  return t.width > 0 && t.height > 0;
}
}  // namespace

bool readImageHeader(const std::uint8_t* data, std::size_t size, Texture& texture) {
  texture.format = sniffImageFormat(data, size);
  Texture t = texture;
  bool ok = false;
  switch (texture.format) {
    case ImageFormat::Jpeg: ok = jpegHeader(data, size, t); break;
    case ImageFormat::Png: ok = pngHeader(data, size, t); break;
    case ImageFormat::Webp: ok = webpHeader(data, size, t); break;
    default: break;
  }
  if (ok) {
    texture.width = t.width;
    texture.height = t.height;
    texture.channels = t.channels;
  }
  return ok;
}

}  // namespace citylod::tiles3d
