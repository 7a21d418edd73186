// Checking that a JPEG decodes, without paying for a full decode.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace citylod {

/// Decodes `data` with libjpeg at 1/8 scale (every entropy-coded block is still read, so
/// corrupt or truncated scan data is found; the IDCT and colour conversion work on 1/64 of the
/// pixels). Returns an empty string when the image decodes with no warning, else what libjpeg
/// said ("Premature end of JPEG file", "Corrupt JPEG data: ...", "Bogus Huffman table
/// definition", ...). Reads only inside [data, data+size). Thread-safe. Also writes the header's
/// size to `width`/`height` (0 when the header cannot be read).
std::string checkJpegDecodes(const std::uint8_t* data, std::size_t size, std::uint32_t& width, std::uint32_t& height);

}  // namespace citylod
