// Width, height and channel count of an encoded image, read from its header only.
#pragma once

#include <cstddef>
#include <cstdint>

#include "engine/core/mesh.h"

namespace citylod::tiles3d {

/// Fills format (sniffed), width, height and channels of `texture` from the header of
/// `data` without decoding it. Returns false (texture fields left as sniffed) when the
/// format is unknown or the header is truncated or malformed. Reads only inside [data, data+size).
bool readImageHeader(const std::uint8_t* data, std::size_t size, Texture& texture);

}  // namespace citylod::tiles3d
