// Small hand-built meshes and textures for the export and check tests.
#pragma once

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "engine/core/mesh.h"
#include "engine/core/node.h"

namespace citylod::testing {

/// A w x h image with a colour gradient (seeded), encoded by OpenCV (".jpg" or ".png").
inline Texture makeTexture(int w, int h, int seed, const char* ext = ".jpg") {
  cv::Mat img(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      img.at<cv::Vec3b>(y, x) = cv::Vec3b(std::uint8_t((x * 4 + seed * 40) & 255), std::uint8_t((y * 4) & 255),
                                          std::uint8_t((seed * 90 + x + y) & 255));
  Texture t;
  cv::imencode(ext, img, t.bytes);
  t.format = sniffImageFormat(t.bytes.data(), t.bytes.size());
  t.width = std::uint32_t(w);
  t.height = std::uint32_t(h);
  t.channels = 3;
  return t;
}

/// An n x n grid of quads (2 triangles each) over [x0, x0+size] x [y0, y0+size], with a
/// bumpy height around z0. Wedge vertices per quad, so every position carries one UV.
/// Quads alternate between `textures` textures column-wise; with `untexturedRow`, the
/// first row of quads is untextured (kNoTexture).
inline Mesh makeGrid(double x0, double y0, double z0, double size, int n, int textures = 2,
                     bool untexturedRow = true, const char* ext = ".jpg") {
  Mesh m;
  const double step = size / n;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const auto base = std::uint32_t(m.vertexCount());
      for (int k = 0; k < 4; ++k) {
        const int di = k & 1, dj = k >> 1;
        const double x = x0 + (i + di) * step, y = y0 + (j + dj) * step;
        m.positions.insert(m.positions.end(), {x, y, z0 + 3.0 * std::sin(0.3 * (i + di)) * std::cos(0.2 * (j + dj))});
        m.uvs.insert(m.uvs.end(), {float(di ? 0.9 : 0.1), float(dj ? 0.1 : 0.9)});
      }
      m.indices.insert(m.indices.end(), {base, base + 1, base + 3, base, base + 3, base + 2});
      const std::uint32_t tex = (untexturedRow && j == 0) || textures == 0 ? kNoTexture : std::uint32_t(i % textures);
      m.faceTexture.insert(m.faceTexture.end(), {tex, tex});
    }
  for (int t = 0; t < textures; ++t) m.textures.push_back(makeTexture(64, 32, t, ext));
  return m;
}

inline void writeFile(const std::filesystem::path& p, const std::vector<std::uint8_t>& bytes) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream o(p, std::ios::binary);
  o.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
}

inline void writeText(const std::filesystem::path& p, const std::string& text) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream o(p);
  o << text;
}

inline std::vector<std::uint8_t> readFile(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

inline std::string readText(const std::filesystem::path& p) {
  std::ifstream in(p);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

/// NodeInfo for a node whose mesh is `mesh` (bounds and counts filled in; subtreeBounds =
/// contentBounds, to be extended by the caller for inner nodes).
inline NodeInfo nodeFor(TileKey key, const Mesh& mesh, double geometricError, std::uint8_t childMask = 0) {
  NodeInfo n;
  n.key = key;
  n.geometricError = geometricError;
  n.contentBounds = mesh.bounds();
  n.subtreeBounds = n.contentBounds;
  n.triangles = mesh.triangleCount();
  n.textureCount = std::uint32_t(mesh.textures.size());
  n.childMask = childMask;
  return n;
}

}  // namespace citylod::testing
