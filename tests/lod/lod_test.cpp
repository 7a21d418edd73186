// The parent builder (texture: downscale) on hand-built children.
#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "stages/lod/lod.h"

using namespace citylod;

namespace {

// A child: an n x n grid over [x0, x0+size] x [y0, y0+size] (z = gentle bumps), one texture
// of a solid colour, UVs spanning the texture.
std::pair<NodeInfo, Mesh> child(const TileKey& key, const QuadtreeFrame& f, int n, cv::Scalar colour, double err) {
  const auto fp = f.footprint(key);
  Mesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const double x = fp[0] + (fp[2] - fp[0]) * i / n, y = fp[1] + (fp[3] - fp[1]) * j / n;
      m.positions.insert(m.positions.end(), {x, y, 0.01 * std::sin(x) * std::cos(y)});
      m.uvs.push_back(float(i) / float(n));
      m.uvs.push_back(1.f - float(j) / float(n));
    }
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const std::uint32_t a = std::uint32_t(j * (n + 1) + i), b = a + 1, c = a + std::uint32_t(n + 1), d = c + 1;
      m.indices.insert(m.indices.end(), {a, b, d, a, d, c});
      m.faceTexture.insert(m.faceTexture.end(), {0, 0});
    }
  cv::Mat img(64, 64, CV_8UC3, colour);
  std::vector<unsigned char> buf;
  cv::imencode(".jpg", img, buf, {cv::IMWRITE_JPEG_QUALITY, 95});
  Texture t;
  t.format = ImageFormat::Jpeg;
  t.width = t.height = 64;
  t.channels = 3;
  t.bytes.assign(buf.begin(), buf.end());
  m.textures.push_back(t);
  NodeInfo info;
  info.key = key;
  info.geometricError = err;
  info.contentBounds = m.bounds();
  info.subtreeBounds = info.contentBounds;
  info.triangles = m.triangleCount();
  info.sourceTriangles = info.triangles;
  info.texels = 64 * 64;
  return {info, m};
}

QuadtreeFrame frame() {
  QuadtreeFrame f;
  f.originX = 0;
  f.originY = 0;
  f.rootSize = 400;
  f.leafLevel = 2;
  return f;
}

}  // namespace

TEST(Lod, ParentSimplifiesKeepsFootprintBorderAndRaisesError) {
  const QuadtreeFrame f = frame();
  const TileKey parent{1, 0, 0};
  std::vector<std::pair<NodeInfo, Mesh>> kids;
  kids.push_back(child(parent.child(0), f, 16, {0, 0, 255}, 0.0));   // red (BGR)
  kids.push_back(child(parent.child(1), f, 16, {0, 255, 0}, 0.2));   // green
  const std::size_t inTris = kids[0].second.triangleCount() + kids[1].second.triangleCount();
  LodOptions o;
  o.texture = "downscale";
  LodResult r = buildParent(parent, kids, f, o);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.validate(), "");
  EXPECT_LT(r.mesh.triangleCount(), inTris / 2) << "a flat grid simplifies well";
  EXPECT_GE(r.info.geometricError, 0.2) << "never below a child's error";
  EXPECT_EQ(r.info.childMask, 0b11);
  EXPECT_EQ(r.info.triangles, r.mesh.triangleCount());
  // Every output UV inside the page.
  for (float u : r.mesh.uvs) {
    EXPECT_GE(u, 0.f);
    EXPECT_LE(u, 1.f);
  }
  // The parent's footprint sides keep every input border vertex: the corners of each child
  // grid on the parent's outline (x = 0 / 200, y = 0 / 200) are still there, exactly.
  auto has = [&](double x, double y) {
    for (std::size_t v = 0; v < r.mesh.vertexCount(); ++v)
      if (r.mesh.positions[3 * v] == x && r.mesh.positions[3 * v + 1] == y) return true;
    return false;
  };
  for (int i = 0; i <= 16; ++i) {
    const double t = 100.0 * i / 16;
    EXPECT_TRUE(has(t, 0.0)) << "south side vertex x=" << t;
    EXPECT_TRUE(has(0.0, t)) << "west side vertex y=" << t;
    EXPECT_TRUE(has(100.0 + t, 0.0)) << "south side of child 1, x=" << 100 + t;
  }
}

namespace {
LodOptions mode(const char* texture) {
  LodOptions o;
  o.texture = texture;
  return o;
}
}  // namespace

class LodModes : public ::testing::TestWithParam<const char*> {};

TEST_P(LodModes, AtlasKeepsEachChildsColourUnderItsFaces) {
  const QuadtreeFrame f = frame();
  const TileKey parent{1, 0, 0};
  std::vector<std::pair<NodeInfo, Mesh>> kids;
  kids.push_back(child(parent.child(0), f, 8, {0, 0, 255}, 0.0));
  kids.push_back(child(parent.child(3), f, 8, {255, 0, 0}, 0.0));
  LodResult r = buildParent(parent, kids, f, mode(GetParam()));
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  ASSERT_FALSE(r.mesh.textures.empty());
  EXPECT_EQ(r.mesh.validate(), "");
  EXPECT_GE(r.info.geometricError, 0.0);
  std::vector<cv::Mat> pages;
  for (const auto& t : r.mesh.textures)
    pages.push_back(cv::imdecode(cv::Mat(1, int(t.bytes.size()), CV_8U, const_cast<std::uint8_t*>(t.bytes.data())),
                                 cv::IMREAD_COLOR));
  // Sample each face's centroid UV: faces west of x=100 are red, the others blue.
  int checked = 0;
  for (std::size_t fi = 0; fi < r.mesh.triangleCount(); ++fi) {
    double cx = 0, u = 0, v = 0;
    for (int c = 0; c < 3; ++c) {
      const auto vi = r.mesh.indices[3 * fi + c];
      cx += r.mesh.positions[3 * vi] / 3;
      u += r.mesh.uvs[2 * vi] / 3.0;
      v += r.mesh.uvs[2 * vi + 1] / 3.0;
    }
    const cv::Mat& p = pages[r.mesh.faceTexture[fi]];
    const cv::Vec3b px = p.at<cv::Vec3b>(int(v * p.rows), int(u * p.cols));
    if (cx < 100) {
      EXPECT_GT(px[2], 200) << "red child at face " << fi;
    } else {
      EXPECT_GT(px[0], 200) << "blue child at face " << fi;
    }
    ++checked;
  }
  EXPECT_GT(checked, 0);
}

TEST(Lod, ParentTexelsAreAQuarterOfTheChildren) {
  const QuadtreeFrame f = frame();
  const TileKey parent{1, 1, 1};
  std::vector<std::pair<NodeInfo, Mesh>> kids;
  for (int i = 0; i < 4; ++i) kids.push_back(child(parent.child(i), f, 4, {128, 128, 128}, 0.0));
  LodResult r = buildParent(parent, kids, f, mode("downscale"));
  ASSERT_FALSE(r.diagnostics.hasErrors());
  // 4 children x 64^2 halved to 32^2 (+ 2-texel gutter each side): 4 x 36^2 of content.
  EXPECT_GE(r.info.texels, 4u * 36 * 36);
  EXPECT_LT(r.info.texels, 4u * 64 * 64 / 2) << "the parent holds far fewer texels than its children";
}

INSTANTIATE_TEST_SUITE_P(Texture, LodModes, ::testing::Values("downscale", "rebuild"));

TEST(Lod, RebuildReachesTheTargetWhereSeamsWouldStall) {
  // Children whose every face is its own UV chart (chart soup): keeping seams cannot simplify,
  // rebuilding can.
  const QuadtreeFrame f = frame();
  const TileKey parent{1, 0, 0};
  std::vector<std::pair<NodeInfo, Mesh>> kids;
  for (int i = 0; i < 2; ++i) {
    auto k = child(parent.child(i), f, 12, {90, 160, 40}, 0.0);
    Mesh soup;
    const Mesh& g = k.second;
    for (std::size_t t = 0; t < g.triangleCount(); ++t)
      for (int c = 0; c < 3; ++c) {
        const auto v = g.indices[3 * t + c];
        soup.positions.insert(soup.positions.end(), {g.positions[3 * v], g.positions[3 * v + 1], g.positions[3 * v + 2]});
        // Each face samples its own small square of the texture: a distinct chart.
        soup.uvs.push_back(float(double(t % 16) / 16.0 + 0.02 * c));
        soup.uvs.push_back(float(double(t / 16 % 16) / 16.0 + 0.02 * (c == 2)));
        soup.indices.push_back(std::uint32_t(soup.vertexCount() - 1));
      }
    soup.faceTexture.assign(soup.triangleCount(), 0);
    soup.textures = g.textures;
    k.second = std::move(soup);
    kids.push_back(std::move(k));
  }
  const double in = double(kids[0].second.triangleCount() + kids[1].second.triangleCount());
  LodResult down = buildParent(parent, kids, f, mode("downscale"));
  LodResult rebuilt = buildParent(parent, kids, f, mode("rebuild"));
  ASSERT_FALSE(down.diagnostics.hasErrors());
  ASSERT_FALSE(rebuilt.diagnostics.hasErrors()) << rebuilt.diagnostics.summary();
  EXPECT_GT(double(down.mesh.triangleCount()) / in, 0.9) << "chart soup stalls the seam-keeping simplifier";
  EXPECT_LT(double(rebuilt.mesh.triangleCount()) / in, 0.3) << "rebuild reaches the 25% target";
}
