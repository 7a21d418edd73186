// Helpers shared by the PLY and OBJ readers: loading a texture file as is (format and size from
// its header, no decode), and building wedge vertices (one per distinct position+uv pair).
//
// Header-only so each reader library stays self-contained; it belongs in stages/ingest/ once
// the common library owns such helpers.
#pragma once

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <unordered_map>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "engine/core/diagnostics.h"
#include "engine/core/mesh.h"
#include "stages/ingest/jpeg_check.h"

namespace citylod::ingest_detail {

/// Reads a whole file into `out`. False (out untouched) when it cannot be opened or read.
inline bool readWholeFile(const std::string& path, std::vector<std::uint8_t>& out) {
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) return false;
  const std::streamoff size = f.tellg();
  if (size < 0) return false;
  std::vector<std::uint8_t> buf(static_cast<std::size_t>(size));
  f.seekg(0);
  if (size > 0 && !f.read(reinterpret_cast<char*>(buf.data()), size)) return false;
  out = std::move(buf);
  return true;
}

/// Width, height and channels from a JPEG's SOF or a PNG's IHDR, without decoding. WebP and
/// anything unusual falls back to cv::imdecode. False when the header cannot be read.
inline bool readImageHeader(const std::vector<std::uint8_t>& b, ImageFormat format, std::uint32_t& width,
                            std::uint32_t& height, std::uint8_t& channels) {
  const std::size_t n = b.size();
  if (format == ImageFormat::Jpeg) {
    std::size_t p = 2;
    while (p + 1 < n) {
      if (b[p] != 0xFF) return false;  // markers must follow each other
      while (p < n && b[p] == 0xFF) ++p;
      if (p >= n) return false;
      const std::uint8_t m = b[p++];
      if (m == 0x01 || (m >= 0xD0 && m <= 0xD7)) continue;  // no length field
      if (m == 0xD9 || m == 0xDA) return false;              // EOI / scan before any SOF
      if (p + 2 > n) return false;
      const std::size_t len = std::size_t(b[p]) << 8 | b[p + 1];
      if (len < 2) return false;
      const bool sof = m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC;
      if (sof) {
        if (p + 8 > n) return false;
        height = std::uint32_t(b[p + 3]) << 8 | b[p + 4];
        width = std::uint32_t(b[p + 5]) << 8 | b[p + 6];
        channels = b[p + 7];
        return width > 0 && height > 0 && (channels == 1 || channels == 3 || channels == 4);
      }
      p += len;
    }
    return false;
  }
  if (format == ImageFormat::Png) {
    if (n < 26 || std::memcmp(&b[12], "IHDR", 4) != 0) return false;
    auto be32 = [&](std::size_t o) {
      return std::uint32_t(b[o]) << 24 | std::uint32_t(b[o + 1]) << 16 | std::uint32_t(b[o + 2]) << 8 | b[o + 3];
    };
    width = be32(16);
    height = be32(20);
    switch (b[25]) {
      case 0: channels = 1; break;
      case 2: case 3: channels = 3; break;
      case 4: case 6: channels = 4; break;
      default: return false;
    }
    return width > 0 && height > 0;
  }
  try {
    const cv::Mat img = cv::imdecode(b, cv::IMREAD_UNCHANGED);
    if (img.empty()) return false;
    width = std::uint32_t(img.cols);
    height = std::uint32_t(img.rows);
    channels = std::uint8_t(img.channels());
    return true;
  } catch (const cv::Exception&) {
    return false;
  }
}

/// Loads the texture file `path` as is into `out`. Problems (missing, unknown format, header
/// unreadable, larger than maxSize) become errors naming `path`; returns false then.
inline bool loadTextureFile(const std::string& path, std::uint32_t maxSize, Texture& out, Diagnostics& diag) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    diag.error(path, "texture file not found");
    return false;
  }
  Texture t;
  if (!readWholeFile(path, t.bytes)) {
    diag.error(path, "cannot read texture file");
    return false;
  }
  t.format = sniffImageFormat(t.bytes.data(), t.bytes.size());
  if (t.format == ImageFormat::Unknown) {
    diag.error(path, "texture is not a JPEG, PNG or WebP image");
    return false;
  }
  if (!readImageHeader(t.bytes, t.format, t.width, t.height, t.channels)) {
    diag.error(path, std::string("cannot read the image size from the ") + mimeType(t.format) + " header");
    return false;
  }
  if (t.width > maxSize || t.height > maxSize) {
    diag.error(path, "texture is " + std::to_string(t.width) + "x" + std::to_string(t.height) +
                         " pixels, larger than maxTextureSize " + std::to_string(maxSize));
    return false;
  }
  if (t.format == ImageFormat::Jpeg) {
    std::uint32_t w = 0, h = 0;
    if (const std::string why = checkJpegDecodes(t.bytes.data(), t.bytes.size(), w, h); !why.empty()) {
      diag.error(path, "JPEG cannot be decoded cleanly: " + why);
      return false;
    }
  }
  out = std::move(t);
  return true;
}

/// Builds wedge vertices: one vertex per distinct (position, uv) pair, compared bit for bit.
class WedgeBuilder {
 public:
  explicit WedgeBuilder(Mesh& mesh) : mesh_(mesh) {}

  /// Index of the vertex with this position and uv (glTF convention), appended if new.
  std::uint32_t add(const double* p, float u, float v) {
    Key k{{std::bit_cast<std::uint64_t>(p[0]), std::bit_cast<std::uint64_t>(p[1]), std::bit_cast<std::uint64_t>(p[2])},
          {std::bit_cast<std::uint32_t>(u), std::bit_cast<std::uint32_t>(v)}};
    auto [it, inserted] = map_.try_emplace(k, std::uint32_t(mesh_.vertexCount()));
    if (inserted) {
      mesh_.positions.insert(mesh_.positions.end(), p, p + 3);
      mesh_.uvs.push_back(u);
      mesh_.uvs.push_back(v);
    }
    return it->second;
  }

  void reserve(std::size_t vertices) {
    map_.reserve(vertices);
    mesh_.positions.reserve(vertices * 3);
    mesh_.uvs.reserve(vertices * 2);
  }

 private:
  struct Key {
    std::uint64_t p[3];
    std::uint32_t t[2];
    bool operator==(const Key& o) const {
      return p[0] == o.p[0] && p[1] == o.p[1] && p[2] == o.p[2] && t[0] == o.t[0] && t[1] == o.t[1];
    }
  };
  struct KeyHash {
    std::size_t operator()(const Key& k) const {
      std::uint64_t h = 0x9E3779B97F4A7C15ull;
      auto mix = [&](std::uint64_t x) {
        h ^= x + 0x9E3779B97F4A7C15ull + (h << 6) + (h >> 2);
        h *= 0xBF58476D1CE4E5B9ull;
      };
      mix(k.p[0]); mix(k.p[1]); mix(k.p[2]);
      mix(std::uint64_t(k.t[0]) << 32 | k.t[1]);
      return std::size_t(h ^ (h >> 31));
    }
  };
  Mesh& mesh_;
  std::unordered_map<Key, std::uint32_t, KeyHash> map_;
};

}  // namespace citylod::ingest_detail
