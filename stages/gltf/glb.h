// GLB and b3dm containers: writing them byte-exactly and parsing them strictly.
//
// GLB (glTF 2.0 binary, section 4.4 of the glTF spec): 12-byte header ("glTF", version 2, total
// length), a JSON chunk padded with spaces to 4 bytes, an optional BIN chunk padded with zeros.
// b3dm (3D Tiles 1.0 Batched 3D Model): 28-byte header, feature table JSON/binary, batch table
// JSON/binary, then the GLB; every section starts and ends on an 8-byte boundary.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace citylod {

/// Assembles a GLB. The JSON chunk is padded with spaces so that the whole GLB length is a
/// multiple of 8 (so it can sit in a b3dm unchanged); the BIN chunk (omitted when `bin` is
/// empty) is zero-padded to 4 bytes. `json` must be the glTF JSON text.
std::vector<std::uint8_t> writeGlb(const std::string& json, const std::vector<std::uint8_t>& bin);

/// A parsed GLB: the JSON text and a view of the BIN chunk payload (into the parsed bytes).
struct GlbView {
  std::string json;
  const std::uint8_t* bin = nullptr;  ///< null when the GLB has no BIN chunk
  std::size_t binSize = 0;            ///< chunk length as declared (padding included)
};

/// Parses a GLB strictly: magic, version 2, declared length equal to `size`, first chunk JSON,
/// chunk lengths multiples of 4 and inside the file, at most one BIN chunk right after the
/// JSON chunk (unknown chunk types after it are skipped, as the spec allows).
/// Returns false with `error` set when the layout is broken.
bool parseGlb(const std::uint8_t* data, std::size_t size, GlbView& out, std::string& error);

/// Same, but chunk lengths that are not multiples of 4 (older writers produced them; viewers
/// accept them) are reported in `warning` instead of failing; every other check still fails.
bool parseGlb(const std::uint8_t* data, std::size_t size, GlbView& out, std::string& error, std::string& warning);

/// Wraps a GLB in a b3dm with feature table {"BATCH_LENGTH":0} and no batch table.
std::vector<std::uint8_t> wrapB3dm(const std::vector<std::uint8_t>& glb);

/// A parsed b3dm: its feature table JSON and the embedded GLB's byte range.
struct B3dmView {
  std::string featureTableJson;
  std::string batchTableJson;
  std::size_t glbOffset = 0;
  std::size_t glbSize = 0;
};

/// Parses a b3dm header strictly: magic "b3dm", version 1, byteLength equal to `size`, the
/// section lengths adding up inside the file. Misaligned sections (not on 8 bytes) are
/// reported in `warning` (older writers produced them; viewers accept them).
bool parseB3dm(const std::uint8_t* data, std::size_t size, B3dmView& out, std::string& error,
               std::string& warning);

}  // namespace citylod
