// Step 5 of retexture(): fill and encode the pages, assemble the output mesh (steps.h).
#include <algorithm>
#include <cmath>

#include <opencv2/imgcodecs.hpp>
#include <tbb/parallel_for.h>

#include "stages/retexture/steps.h"

namespace citylod::retex::steps {

std::vector<Texture> fillPages(BakedPages& baked, const pack::PackResult& packed, int jpegQuality) {
  const std::size_t nPages = packed.pageSizes.size();
  auto& rgb = baked.rgb;
  auto& wgt = baked.wgt;
  std::vector<Texture> textures(nPages);
  tbb::parallel_for(std::size_t(0), nPages, [&](std::size_t p) {
    const int W = packed.pageSizes[p][0], H = packed.pageSizes[p][1];
    retex::pushPull(rgb[p], wgt[p], W, H);
    cv::Mat img(H, W, CV_8UC3);
    for (int y = 0; y < H; ++y) {
      auto* row = img.ptr<std::uint8_t>(y);
      for (int x = 0; x < W; ++x) {
        const std::size_t i = std::size_t(y) * std::size_t(W) + std::size_t(x);
        for (int k = 0; k < 3; ++k)
          row[3 * x + k] = retex::roundToByte(rgb[p][3 * i + std::size_t(2 - k)]);
      }
    }
    rgb[p] = {};
    wgt[p] = {};
    std::vector<unsigned char> buf;
    cv::imencode(".jpg", img, buf, {cv::IMWRITE_JPEG_QUALITY, std::clamp(jpegQuality, 1, 100)});
    Texture& tex = textures[p];
    tex.format = ImageFormat::Jpeg;
    tex.width = std::uint32_t(W);
    tex.height = std::uint32_t(H);
    tex.channels = 3;
    tex.bytes.assign(buf.begin(), buf.end());
  });
  return textures;
}

Mesh outputMesh(const Mesh& simplified, const std::vector<Chart>& charts, const Layout& layout,
                std::vector<Texture> pages) {
  const Mesh& S = simplified;
  const std::size_t nf = S.triangleCount();
  const pack::PackResult& packed = layout.packed;
  const auto& pageUv = layout.pageUv;
  Mesh out;
  out.doubleSided = S.doubleSided;
  out.texturesFilled = true;  // fillPages: push-pull over every page
  out.textures = std::move(pages);
  out.indices.resize(3 * nf);
  out.faceTexture.resize(nf);
  out.faceChart.resize(nf);
  for (std::size_t ci = 0; ci < charts.size(); ++ci) {
    const Chart& c = charts[ci];
    const std::uint32_t base = std::uint32_t(out.vertexCount());
    const auto& ps = packed.pageSizes[packed.placements[ci].page];
    // A representative simplified vertex per welded id of this chart.
    for (std::size_t k = 0; k < c.faces.size(); ++k)
      for (int j = 0; j < 3; ++j) out.indices[3 * std::size_t(c.faces[k]) + std::size_t(j)] = base + c.tris[k][std::size_t(j)];
    std::vector<std::uint32_t> rep(c.verts.size(), kNoTexture);
    for (std::size_t k = 0; k < c.faces.size(); ++k)
      for (int j = 0; j < 3; ++j) {
        auto& rp = rep[c.tris[k][std::size_t(j)]];
        if (rp == kNoTexture) rp = S.indices[3 * std::size_t(c.faces[k]) + std::size_t(j)];
      }
    for (std::size_t v = 0; v < c.verts.size(); ++v) {
      for (int k = 0; k < 3; ++k) out.positions.push_back(S.positions[3 * std::size_t(rep[v]) + std::size_t(k)]);
      out.uvs.push_back(std::clamp(pageUv[ci][v][0] / float(ps[0]), 0.f, 1.f));
      out.uvs.push_back(std::clamp(pageUv[ci][v][1] / float(ps[1]), 0.f, 1.f));
    }
    for (std::uint32_t f : c.faces) {
      out.faceTexture[f] = packed.placements[ci].page;
      out.faceChart[f] = std::uint32_t(ci);
    }
  }
  return out;
}

}  // namespace citylod::retex::steps
