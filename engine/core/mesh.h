// Shared value types: a textured triangle mesh and its encoded textures.
//
// Conventions (every reader converts to these, every writer converts from them):
//  - Positions are metres in the dataset frame: a local, right-handed, Z-up frame whose
//    origin is the production's SRS origin (see georef.h). Doubles, so absolute projected
//    coordinates survive until a reader subtracts an origin.
//  - UVs follow glTF: u to the right, v downwards, (0,0) is the top-left corner of the
//    image as stored. Readers of OSG/OBJ/PLY (v up) flip v.
//  - Vertices are wedges: a position that carries two UVs is two vertices.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

namespace citylod {

/// Encoding of a texture blob.
enum class ImageFormat : std::uint8_t { Unknown = 0, Jpeg = 1, Png = 2, Webp = 3 };

/// Guesses the encoding from the first bytes (magic numbers). Unknown if none matches.
ImageFormat sniffImageFormat(const std::uint8_t* data, std::size_t size);

/// MIME type of a format ("image/jpeg", ...); empty for Unknown.
const char* mimeType(ImageFormat format);

/// One encoded texture image. Kept as the source bytes until a stage changes it.
struct Texture {
  ImageFormat format = ImageFormat::Unknown;
  std::uint32_t width = 0;     ///< pixels; 0 when not known yet
  std::uint32_t height = 0;    ///< pixels; 0 when not known yet
  std::uint8_t channels = 0;   ///< 1 (grey), 3 (RGB), 4 (RGBA); 0 when not known yet
  std::vector<std::uint8_t> bytes;  ///< encoded file content (JPEG/PNG/WebP)

  /// Bytes the decoded image occupies in memory (width*height*max(channels,3)).
  std::size_t decodedBytes() const {
    return std::size_t(width) * height * (channels < 3 ? 3u : channels);
  }
};

/// Axis-aligned box in the dataset frame. Empty when min > max.
struct Box3 {
  std::array<double, 3> min{std::numeric_limits<double>::max(), std::numeric_limits<double>::max(),
                            std::numeric_limits<double>::max()};
  std::array<double, 3> max{std::numeric_limits<double>::lowest(), std::numeric_limits<double>::lowest(),
                            std::numeric_limits<double>::lowest()};

  bool empty() const { return min[0] > max[0]; }
  void extend(const double* p) {
    for (int i = 0; i < 3; ++i) {
      if (p[i] < min[i]) min[i] = p[i];
      if (p[i] > max[i]) max[i] = p[i];
    }
  }
  void extend(const Box3& b) {
    if (b.empty()) return;
    extend(b.min.data());
    extend(b.max.data());
  }
  std::array<double, 3> center() const {
    return {(min[0] + max[0]) * 0.5, (min[1] + max[1]) * 0.5, (min[2] + max[2]) * 0.5};
  }
};

constexpr std::uint32_t kNoTexture = std::numeric_limits<std::uint32_t>::max();

/// A textured triangle mesh (one tile or one LOD node).
struct Mesh {
  std::vector<double> positions;        ///< 3 per vertex, metres, dataset frame (Z up)
  std::vector<float> uvs;               ///< 2 per vertex (glTF convention), or empty
  std::vector<std::uint32_t> indices;   ///< 3 per triangle, counter-clockwise front faces
  std::vector<std::uint32_t> faceTexture;  ///< 1 per triangle: index into textures, or kNoTexture
  std::vector<std::uint32_t> faceChart;    ///< 1 per triangle: texture chart id, or empty
  std::vector<Texture> textures;
  /// Whether a viewer must draw both sides of every face (glTF `material.doubleSided`), as the
  /// source's own viewer does: OSG draws both sides unless a CullFace is on, a glTF/3D Tiles
  /// material says so itself, OBJ/PLY follow `ingest.double_sided`. ContextCapture's façades are
  /// partly wound inwards, so culling back faces makes them vanish. false: back faces culled.
  bool doubleSided = true;
  /// Whether every texture's padding (the texels no face reads) already holds the pull-push fill
  /// of its charts (`ingest.fill_padding`, the rebuilt atlases): a retexture reading this mesh
  /// need not fill it again (RetextureOptions::fillSourcePadding). false: not known.
  bool texturesFilled = false;

  std::size_t vertexCount() const { return positions.size() / 3; }
  std::size_t triangleCount() const { return indices.size() / 3; }
  bool hasUvs() const { return !uvs.empty(); }

  /// Bounds of all vertex positions.
  Box3 bounds() const;

  /// Bytes held by the arrays and encoded textures (what the store keeps).
  std::size_t storedBytes() const;

  /// Bytes needed in memory while a stage works on it with decoded textures.
  std::size_t workingBytes() const;

  /// Appends `other`, offsetting its indices and texture ids. Textures are moved in. The result
  /// is double-sided when either part with faces is (drawing both sides never hides what a
  /// source shows).
  void append(Mesh&& other);

  /// Checks the invariants (array sizes agree, indices in range, texture ids in range).
  /// Returns an empty string when valid, else what is wrong.
  std::string validate() const;
};

}  // namespace citylod
