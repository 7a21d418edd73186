// Hand-built tiles for the colour tests: flat n x n grids of the unit square shifted by x0, one grey
// or colour texture per tile that shows a world-space pattern, so two tiles with the same gain are
// seamless by construction.
#pragma once

#include <cmath>
#include <opencv2/imgcodecs.hpp>

#include "engine/core/mesh.h"

namespace citylod::test {

inline double pattern(double x, double y) { return 110 + 20 * std::sin(2 * M_PI * x) * std::cos(2 * M_PI * 2 * y); }

/// Tile over [x0, x0+1] x [0, 1], z = 0. Texel value = clamp(gain * pattern + offset) per channel
/// (channel c also gets rgbShift[c]). `channels` 1 (grey) or 3.
inline Mesh flatTile(double x0, double gain, double offset = 0, int channels = 1, int n = 8, int size = 128,
                     std::array<double, 3> rgbShift = {0, 0, 0}) {
  Mesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const double u = double(i) / n, v = double(j) / n;
      m.positions.insert(m.positions.end(), {x0 + u, v, 0.0});
      // UVs run between the centres of the edge texels, so both tiles read the border exactly.
      m.uvs.insert(m.uvs.end(), {float((0.5 + u * (size - 1)) / size), float((0.5 + (1 - v) * (size - 1)) / size)});
    }
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const auto a = std::uint32_t(j * (n + 1) + i), b = a + 1, c = a + std::uint32_t(n + 1), d = c + 1;
      m.indices.insert(m.indices.end(), {a, b, d, a, d, c});
      m.faceTexture.insert(m.faceTexture.end(), {0u, 0u});
    }
  cv::Mat img(size, size, channels == 1 ? CV_8UC1 : CV_8UC3);
  for (int py = 0; py < size; ++py)
    for (int px = 0; px < size; ++px) {
      const double x = x0 + double(px) / (size - 1), y = 1 - double(py) / (size - 1);
      const double base = gain * pattern(x, y) + offset;
      for (int c = 0; c < channels; ++c)
        img.ptr<std::uint8_t>(py)[px * channels + c] =
            cv::saturate_cast<std::uint8_t>(base + rgbShift[std::size_t(channels == 1 ? 0 : 2 - c)]);
    }
  Texture t;
  cv::imencode(".png", img, t.bytes);
  t.format = ImageFormat::Png;
  t.width = t.height = std::uint32_t(size);
  t.channels = std::uint8_t(channels);
  m.textures.push_back(std::move(t));
  return m;
}

}  // namespace citylod::test
