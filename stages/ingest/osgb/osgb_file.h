// One ContextCapture .osgb file: its inline geometry, textures and child file names.
// Internal to the osgb reader (tests use it too).
//
// Textures: ContextCapture writes each osg::Image "inline file" (InputStream IMAGE_INLINE_FILE):
// <int32 writeHint><int32 decision = 1><uint32 size><size bytes of the original .jpg>. OSG
// decodes them into osg::Image; we want the original bytes. The embedded streams are found in
// file order (that layout, SOI at the start, EOI at the end) and matched to the decoded images
// in serialization order (pre-order, a node's StateSet before its children); the match is used
// only when the counts agree and every stream's SOF size equals its image's size. Otherwise the
// file's images are re-encoded (OpenCV JPEG, quality 95) and an info diagnostic says so.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "engine/core/diagnostics.h"
#include "engine/core/mesh.h"

namespace citylod::osgb {

struct FileContent {
  Mesh mesh;                            ///< inline geometry, dataset frame, glTF UVs (v flipped)
  std::vector<std::string> childFiles;  ///< external child names as written, unique, in order
  double pixelRange = 0;                ///< smallest range at which a child file takes over; 0: none
  std::array<double, 3> center{0, 0, 0};  ///< bounding sphere of the file's scene
  double radius = 0;
  std::size_t vertexArrayTotal = 0;     ///< sum of vertex array sizes (== mesh vertices)
  std::size_t imagesKept = 0;           ///< textures with the original embedded bytes
  std::size_t imagesReencoded = 0;      ///< textures re-encoded from the decoded image
};

struct ReadOptions {
  std::uint32_t maxTextureSize = 8192;  ///< pixels per side; larger is an error
  bool textures = true;                 ///< false: skip texture bytes (faceTexture still set)
};

/// Reads `path` whole. Returns false (and adds errors naming `path`) on any problem; `out` is
/// then partial and must not be used. Thread-safe.
bool readFile(const std::string& path, FileContent& out, Diagnostics& diagnostics,
              const ReadOptions& options = {});

/// Reads a file's bytes. False with an error diagnostic if it cannot be read.
bool readBytes(const std::string& path, std::string& bytes, Diagnostics& diagnostics);

/// Child file names (strings ending in ".osgb" stored with their uint32 length, as OSG's binary
/// format writes PagedLOD RangeDataList entries) without parsing the scene: for planning.
std::vector<std::string> scanChildNames(const std::string& bytes);

/// An embedded JPEG stream: offset and size in the file.
struct EmbeddedJpeg {
  std::size_t offset = 0, size = 0;
  std::uint32_t width = 0, height = 0;
  std::uint8_t channels = 0;
};
/// The embedded JPEG streams of an .osgb file, in file order.
std::vector<EmbeddedJpeg> findEmbeddedJpegs(const std::string& bytes);

/// Size and components from a JPEG's SOF segment; false if none found.
bool jpegInfo(const std::uint8_t* data, std::size_t size, std::uint32_t& width, std::uint32_t& height,
              std::uint8_t& channels);

}  // namespace citylod::osgb
