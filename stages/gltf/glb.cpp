// GLB / b3dm containers (glTF 2.0 spec section 4.4 "GLB File Format Specification";
// 3D Tiles 1.0 "Batched 3D Model").
#include "stages/gltf/glb.h"

#include <cstring>

namespace citylod {
namespace {

constexpr std::uint32_t kGlbMagic = 0x46546C67;   // "glTF"
constexpr std::uint32_t kChunkJson = 0x4E4F534A;  // "JSON"
constexpr std::uint32_t kChunkBin = 0x004E4942;   // "BIN\0"

void putU32(std::vector<std::uint8_t>& out, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(std::uint8_t((v >> (8 * i)) & 0xFF));
}

std::uint32_t getU32(const std::uint8_t* p) {
  return std::uint32_t(p[0]) | (std::uint32_t(p[1]) << 8) | (std::uint32_t(p[2]) << 16) |
         (std::uint32_t(p[3]) << 24);
}

}  // namespace

std::vector<std::uint8_t> writeGlb(const std::string& json, const std::vector<std::uint8_t>& bin) {
  const std::size_t binPadded = (bin.size() + 3) & ~std::size_t(3);
  std::size_t jsonPadded = (json.size() + 3) & ~std::size_t(3);
  std::size_t total = 12 + 8 + jsonPadded + (bin.empty() ? 0 : 8 + binPadded);
  if (total % 8) {  // both parts are multiples of 4, so 4 more spaces make it a multiple of 8
    jsonPadded += 4;
    total += 4;
  }
  std::vector<std::uint8_t> out;
  out.reserve(total);
  putU32(out, kGlbMagic);
  putU32(out, 2);
  putU32(out, std::uint32_t(total));
  putU32(out, std::uint32_t(jsonPadded));
  putU32(out, kChunkJson);
  out.insert(out.end(), json.begin(), json.end());
  out.resize(out.size() + (jsonPadded - json.size()), ' ');
  if (!bin.empty()) {
    putU32(out, std::uint32_t(binPadded));
    putU32(out, kChunkBin);
    out.insert(out.end(), bin.begin(), bin.end());
    out.resize(out.size() + (binPadded - bin.size()), 0);
  }
  return out;
}

bool parseGlb(const std::uint8_t* data, std::size_t size, GlbView& out, std::string& error) {
  std::string warning;
  if (!parseGlb(data, size, out, error, warning)) return false;
  if (warning.empty()) return true;
  out = GlbView{};
  error = warning;
  return false;
}

bool parseGlb(const std::uint8_t* data, std::size_t size, GlbView& out, std::string& error, std::string& warning) {
  out = GlbView{};
  warning.clear();
  if (size < 20) {
    error = "GLB shorter than its 12-byte header and one chunk header (" + std::to_string(size) + " bytes)";
    return false;
  }
  if (getU32(data) != kGlbMagic) {
    error = "GLB magic is not 'glTF'";
    return false;
  }
  if (getU32(data + 4) != 2) {
    error = "GLB version is " + std::to_string(getU32(data + 4)) + ", expected 2";
    return false;
  }
  const std::uint32_t length = getU32(data + 8);
  if (length != size) {
    error = "GLB header length " + std::to_string(length) + " differs from the file size " + std::to_string(size);
    return false;
  }
  std::size_t pos = 12;
  int chunkIndex = 0;
  while (pos < size) {
    if (size - pos < 8) {
      error = "GLB chunk header truncated at byte " + std::to_string(pos);
      return false;
    }
    const std::uint32_t chunkLength = getU32(data + pos);
    const std::uint32_t chunkType = getU32(data + pos + 4);
    pos += 8;
    if (chunkLength > size - pos) {
      error = "GLB chunk " + std::to_string(chunkIndex) + " length " + std::to_string(chunkLength) +
              " runs past the end of the file";
      return false;
    }
    if (chunkLength % 4 && warning.empty())
      warning = "GLB chunk " + std::to_string(chunkIndex) + " length " + std::to_string(chunkLength) +
                " is not a multiple of 4";
    if (chunkIndex == 0) {
      if (chunkType != kChunkJson) {
        error = "first GLB chunk is not JSON";
        return false;
      }
      out.json.assign(reinterpret_cast<const char*>(data + pos), chunkLength);
    } else if (chunkType == kChunkJson) {
      error = "GLB has a second JSON chunk";
      return false;
    } else if (chunkType == kChunkBin) {
      if (chunkIndex != 1) {
        error = "GLB BIN chunk is not the second chunk";
        return false;
      }
      out.bin = data + pos;
      out.binSize = chunkLength;
    }
    pos += chunkLength;
    ++chunkIndex;
  }
  return true;
}

std::vector<std::uint8_t> wrapB3dm(const std::vector<std::uint8_t>& glb) {
  std::string ft = R"({"BATCH_LENGTH":0})";
  while ((28 + ft.size()) % 8) ft.push_back(' ');
  const std::size_t glbPadded = (glb.size() + 7) & ~std::size_t(7);
  const std::size_t total = 28 + ft.size() + glbPadded;
  std::vector<std::uint8_t> out;
  out.reserve(total);
  putU32(out, 0x6D643362);  // "b3dm"
  putU32(out, 1);
  putU32(out, std::uint32_t(total));
  putU32(out, std::uint32_t(ft.size()));
  putU32(out, 0);
  putU32(out, 0);
  putU32(out, 0);
  out.insert(out.end(), ft.begin(), ft.end());
  out.insert(out.end(), glb.begin(), glb.end());
  out.resize(total, 0);
  return out;
}

bool parseB3dm(const std::uint8_t* data, std::size_t size, B3dmView& out, std::string& error,
               std::string& warning) {
  out = B3dmView{};
  warning.clear();
  if (size < 28) {
    error = "b3dm shorter than its 28-byte header (" + std::to_string(size) + " bytes)";
    return false;
  }
  if (std::memcmp(data, "b3dm", 4) != 0) {
    error = "b3dm magic is not 'b3dm'";
    return false;
  }
  if (getU32(data + 4) != 1) {
    error = "b3dm version is " + std::to_string(getU32(data + 4)) + ", expected 1";
    return false;
  }
  const std::uint64_t byteLength = getU32(data + 8);
  if (byteLength != size) {
    error = "b3dm byteLength " + std::to_string(byteLength) + " differs from the file size " + std::to_string(size);
    return false;
  }
  const std::uint64_t ftJson = getU32(data + 12), ftBin = getU32(data + 16);
  const std::uint64_t btJson = getU32(data + 20), btBin = getU32(data + 24);
  const std::uint64_t glbOffset = 28 + ftJson + ftBin + btJson + btBin;
  if (glbOffset > size) {
    error = "b3dm feature/batch table lengths (" + std::to_string(glbOffset - 28) + " bytes) run past the end of the file";
    return false;
  }
  {  // every section starts and ends on 8 bytes (3D Tiles 1.0 b3dm "Padding"): name the ones that do not
    std::string off;
    auto note = [&](const std::string& what) { off += (off.empty() ? "" : ", ") + what; };
    const std::uint64_t ends[4] = {28 + ftJson, 28 + ftJson + ftBin, 28 + ftJson + ftBin + btJson, glbOffset};
    const char* names[4] = {"feature table JSON", "feature table binary", "batch table JSON", "batch table binary"};
    for (int i = 0; i < 4; ++i)
      if (ends[i] % 8 && (i == 0 || ends[i] != ends[i - 1]))
        note(std::string(names[i]) + " ends at byte " + std::to_string(ends[i]));
    if (size % 8) note("byteLength " + std::to_string(size) + " is not a multiple of 8");
    if (!off.empty()) warning = "b3dm sections do not start and end on 8-byte boundaries (" + off + ")";
  }
  out.featureTableJson.assign(reinterpret_cast<const char*>(data + 28), ftJson);
  out.batchTableJson.assign(reinterpret_cast<const char*>(data + 28 + ftJson + ftBin), btJson);
  out.glbOffset = std::size_t(glbOffset);
  out.glbSize = std::size_t(size - glbOffset);
  if (out.glbSize >= 12) {
    // The GLB may be followed by padding; its own header says how long it is.
    const std::uint32_t glbLength = getU32(data + glbOffset + 8);
    if (glbLength <= out.glbSize && out.glbSize - glbLength < 8) out.glbSize = glbLength;
  }
  return true;
}

}  // namespace citylod
