#include "engine/core/mesh.h"

#include <cmath>
#include <cstring>

namespace citylod {

ImageFormat sniffImageFormat(const std::uint8_t* d, std::size_t n) {
  if (n >= 3 && d[0] == 0xFF && d[1] == 0xD8 && d[2] == 0xFF) return ImageFormat::Jpeg;
  if (n >= 8 && std::memcmp(d, "\x89PNG\r\n\x1a\n", 8) == 0) return ImageFormat::Png;
  if (n >= 12 && std::memcmp(d, "RIFF", 4) == 0 && std::memcmp(d + 8, "WEBP", 4) == 0) return ImageFormat::Webp;
  return ImageFormat::Unknown;
}

const char* mimeType(ImageFormat f) {
  switch (f) {
    case ImageFormat::Jpeg: return "image/jpeg";
    case ImageFormat::Png: return "image/png";
    case ImageFormat::Webp: return "image/webp";
    default: return "";
  }
}

Box3 Mesh::bounds() const {
  Box3 b;
  for (std::size_t i = 0; i + 2 < positions.size(); i += 3) b.extend(&positions[i]);
  return b;
}

std::size_t Mesh::storedBytes() const {
  std::size_t n = positions.size() * sizeof(double) + uvs.size() * sizeof(float) +
                  (indices.size() + faceTexture.size() + faceChart.size()) * sizeof(std::uint32_t);
  for (const auto& t : textures) n += t.bytes.size();
  return n;
}

std::size_t Mesh::workingBytes() const {
  std::size_t n = storedBytes();
  for (const auto& t : textures) n += t.decodedBytes();
  return n;
}

void Mesh::append(Mesh&& o) {
  const auto vbase = std::uint32_t(vertexCount());
  const auto tbase = std::uint32_t(textures.size());
  const bool hadUvs = hasUvs() || vertexCount() == 0;
  const std::size_t oldVerts = vertexCount();
  positions.insert(positions.end(), o.positions.begin(), o.positions.end());
  if (o.hasUvs() || hasUvs()) {
    if (!hadUvs) uvs.resize(oldVerts * 2, 0.f);
    if (o.hasUvs())
      uvs.insert(uvs.end(), o.uvs.begin(), o.uvs.end());
    else
      uvs.resize(vertexCount() * 2, 0.f);
  }
  const std::size_t oldTris = triangleCount();
  if (oldTris == 0) {
    doubleSided = o.doubleSided;
    texturesFilled = o.texturesFilled;
  } else if (o.triangleCount() > 0) {
    doubleSided = doubleSided || o.doubleSided;
    texturesFilled = texturesFilled && o.texturesFilled;
  }
  for (auto i : o.indices) indices.push_back(i + vbase);
  faceTexture.resize(oldTris, kNoTexture);
  if (o.faceTexture.empty())
    faceTexture.resize(triangleCount(), kNoTexture);
  else
    for (auto t : o.faceTexture) faceTexture.push_back(t == kNoTexture ? kNoTexture : t + tbase);
  if (!faceChart.empty() || !o.faceChart.empty()) {
    faceChart.resize(oldTris, 0);
    if (o.faceChart.empty())
      faceChart.resize(triangleCount(), 0);
    else
      faceChart.insert(faceChart.end(), o.faceChart.begin(), o.faceChart.end());
  }
  for (auto& t : o.textures) textures.push_back(std::move(t));
  o = Mesh{};
}

std::string Mesh::validate() const {
  if (positions.size() % 3) return "positions array is not a multiple of 3";
  if (indices.size() % 3) return "index array is not a multiple of 3";
  const std::size_t nv = vertexCount(), nt = triangleCount();
  if (!uvs.empty() && uvs.size() != nv * 2) return "uv array does not match the vertex count";
  if (!faceTexture.empty() && faceTexture.size() != nt) return "per-face texture ids do not match the triangle count";
  if (!faceChart.empty() && faceChart.size() != nt) return "per-face chart ids do not match the triangle count";
  for (auto i : indices)
    if (i >= nv) return "vertex index " + std::to_string(i) + " out of range (" + std::to_string(nv) + " vertices)";
  for (auto t : faceTexture)
    if (t != kNoTexture && t >= textures.size()) return "texture id " + std::to_string(t) + " out of range";
  for (double p : positions)
    if (!std::isfinite(p)) return "non-finite vertex coordinate";
  for (float u : uvs)
    if (!std::isfinite(u)) return "non-finite texture coordinate";
  return {};
}

}  // namespace citylod
