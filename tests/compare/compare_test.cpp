// The fidelity metric: the rasterizer and the PSNR/SSIM/coverage scores of `citylod compare`.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <tbb/global_control.h>

#include "tools/compare/compare.h"

using namespace citylod;
using namespace citylod::compare;

namespace {

// A 20 m x 20 m bumpy height field of n x n quads, UVs spanning the texture once (v down).
Mesh terrain(int n = 32) {
  Mesh m;
  const double s = 20.0 / n;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const double x = i * s, y = j * s;
      m.positions.insert(m.positions.end(), {x, y, 1.5 * std::sin(x * 0.4) * std::cos(y * 0.3)});
      m.uvs.insert(m.uvs.end(), {float(x / 20.0), float(1.0 - y / 20.0)});
    }
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const std::uint32_t a = std::uint32_t(j * (n + 1) + i), b = a + 1, c = a + std::uint32_t(n + 1), d = c + 1;
      m.indices.insert(m.indices.end(), {a, b, d, a, d, c});
      m.faceTexture.insert(m.faceTexture.end(), {0, 0});
    }
  return m;
}

// A 512x512 texture with detail at every scale (noise + stripes), blurred by `sigma` (0: none).
Texture texture(double sigma) {
  cv::Mat img(512, 512, CV_8UC3);
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> u(0, 255);
  for (int y = 0; y < 512; ++y)
    for (int x = 0; x < 512; ++x)
      img.at<cv::Vec3b>(y, x) = cv::Vec3b(std::uint8_t(u(rng)), std::uint8_t(((x / 16 + y / 16) % 2) * 200 + 20),
                                          std::uint8_t((x * 255) / 511));
  cv::GaussianBlur(img, img, cv::Size(5, 5), 1.0);  // the "original" has fine but not pixel-noise detail
  if (sigma > 0) cv::GaussianBlur(img, img, cv::Size(0, 0), sigma);
  std::vector<std::uint8_t> png;
  cv::imencode(".png", img, png);
  Texture t;
  t.format = ImageFormat::Png;
  t.width = t.height = 512;
  t.channels = 3;
  t.bytes = std::move(png);
  return t;
}

Scene sceneOf(Mesh m, double sigma) {
  m.textures.push_back(texture(sigma));
  Scene s;
  addMesh(s, m, kIdentity);
  return s;
}

// `mesh` with image `img` (PNG) as its texture 0, in a scene of its own.
Scene sceneWithImage(Mesh mesh, const cv::Mat& img) {
  Texture t;
  cv::imencode(".png", img, t.bytes);
  t.format = ImageFormat::Png;
  mesh.textures.push_back(t);
  Scene s;
  addMesh(s, mesh, kIdentity);
  return s;
}

// A px x px camera looking straight down at the middle of the 20 m square from `height` metres.
Camera overhead(int px, double height) {
  Camera c;
  c.width = c.height = px;
  c.target = {10, 10, 0};
  c.eye = {10, 10, height};
  c.up = {0, 1, 0};
  return c;
}

CompareOptions smallViews() {
  CompareOptions o;
  o.width = o.height = 96;
  o.maxTargets = 2;
  o.azimuths = 4;
  return o;
}

PairStats scoreAll(const Scene& ref, const Scene& cand, double distance) {
  PairStats s;
  for (const Camera& c : viewpoints(ref, distance, smallViews())) s.add(scorePair(render(ref, c), render(cand, c)));
  return s;
}

}  // namespace

TEST(Compare, IdenticalPairScoresIdentical) {
  const Scene a = sceneOf(terrain(), 0), b = sceneOf(terrain(), 0);
  const PairStats s = scoreAll(a, b, 15);
  ASSERT_GT(s.bothCovered, 10000u) << "the views must see the terrain";
  EXPECT_TRUE(std::isinf(s.psnr())) << "identical scenes render identically: PSNR " << s.psnr();
  EXPECT_NEAR(s.ssim(), 1.0, 1e-9);
  EXPECT_DOUBLE_EQ(s.coverage(), 1.0);
  EXPECT_DOUBLE_EQ(s.extra(), 0.0);
}

TEST(Compare, BlurredTextureScoresLowerTheMoreItIsBlurred) {
  const Scene ref = sceneOf(terrain(), 0), soft = sceneOf(terrain(), 1.0), blurred = sceneOf(terrain(), 3.0);
  // Close enough that texture detail is resolved (about 1 texel per pixel).
  const PairStats s1 = scoreAll(ref, soft, 4), s3 = scoreAll(ref, blurred, 4);
  ASSERT_TRUE(std::isfinite(s1.psnr()));
  EXPECT_LT(s1.psnr(), 45.0) << "a blurred texture must not score as identical";
  EXPECT_LT(s1.ssim(), 0.99);
  EXPECT_GT(s1.psnr(), s3.psnr()) << "more blur, lower PSNR";
  EXPECT_GT(s1.ssim(), s3.ssim()) << "more blur, lower SSIM";
  EXPECT_DOUBLE_EQ(s3.coverage(), 1.0) << "same geometry, same coverage";
}

TEST(Compare, MissingGeometryLowersCoverage) {
  Mesh holey = terrain();
  // Drop the triangles of the left half (x < 10 m).
  Mesh kept = holey;
  kept.indices.clear();
  kept.faceTexture.clear();
  for (std::size_t f = 0; f < holey.triangleCount(); ++f)
    if (holey.positions[3 * holey.indices[3 * f]] >= 10.0 - 1e-9) {
      kept.indices.insert(kept.indices.end(), holey.indices.begin() + std::ptrdiff_t(3 * f),
                          holey.indices.begin() + std::ptrdiff_t(3 * f + 3));
      kept.faceTexture.push_back(0);
    }
  const Scene ref = sceneOf(terrain(), 0), cand = sceneOf(kept, 0);
  const PairStats s = scoreAll(ref, cand, 30);
  EXPECT_LT(s.coverage(), 0.8) << "half the terrain is gone";
  EXPECT_GT(s.coverage(), 0.2);
  EXPECT_DOUBLE_EQ(s.extra(), 0.0);
  // What remains is the same surface: identical where both cover.
  EXPECT_GT(s.psnr(), 60.0);
}

TEST(Compare, MinifiedTextureIsAveragedNotAliased) {
  // A one-texel checkerboard seen from far: mip-mapping gives its mean grey, not black/white noise.
  cv::Mat img(1024, 1024, CV_8UC3);
  for (int y = 0; y < 1024; ++y)
    for (int x = 0; x < 1024; ++x) img.at<cv::Vec3b>(y, x) = (x + y) % 2 ? cv::Vec3b(255, 255, 255) : cv::Vec3b(0, 0, 0);
  Mesh m = terrain(4);
  for (std::size_t i = 2; i < m.positions.size(); i += 3) m.positions[i] = 0;  // flat
  const Scene s = sceneWithImage(m, img);
  const Render r = render(s, overhead(64, 60));
  ASSERT_GT(r.coveredCount(), 200u);
  double worst = 0;
  for (std::size_t p = 0; p < r.covered.size(); ++p)
    if (r.covered[p]) worst = std::max(worst, std::abs(double(r.rgb[3 * p]) - 127.5));
  EXPECT_LT(worst, 20.0) << "every covered pixel is close to the checkerboard's mean";
}

// A chart-soup atlas: a flat white 20 m square cut into 8 x 8 charts, each 16 x 16 texels in
// the middle of its own 32 x 32 cell, the rest of the texture black padding. Seen from where a
// pixel covers most of a chart, one sample per pixel takes a mip level whose texels average the
// charts with their padding (grey); 4 x 4 supersampling drops the level by two, and the surface
// comes out white as it is.
TEST(Compare, SupersamplingKeepsMipLevelsOfAChartSoupFromDecidingTheColour) {
  cv::Mat img(256, 256, CV_8UC3, cv::Scalar(0, 0, 0));
  Mesh m;
  const double q = 20.0 / 8;
  for (int j = 0; j < 8; ++j)
    for (int i = 0; i < 8; ++i) {
      img(cv::Rect(32 * i + 8, 32 * j + 8, 16, 16)).setTo(cv::Scalar(255, 255, 255));
      const std::uint32_t base = std::uint32_t(m.vertexCount());
      for (int c = 0; c < 4; ++c) {
        const int dx = c & 1, dy = c >> 1;
        m.positions.insert(m.positions.end(), {(i + dx) * q, (j + dy) * q, 0.0});
        m.uvs.insert(m.uvs.end(), {float((32 * i + 8 + 16 * dx) / 256.0), float((32 * j + 8 + 16 * dy) / 256.0)});
      }
      m.indices.insert(m.indices.end(), {base, base + 1, base + 3, base, base + 3, base + 2});
      m.faceTexture.insert(m.faceTexture.end(), {0, 0});
    }
  const Scene s = sceneWithImage(m, img);
  const Camera c = overhead(128, 180);  // about 1.6 m per pixel: 10 chart texels
  auto mean = [](const Render& r) {
    double sum = 0;
    for (std::size_t p = 0; p < r.covered.size(); ++p)
      if (r.covered[p]) sum += r.rgb[3 * p];
    return sum / double(std::max<std::size_t>(1, r.coveredCount()));
  };
  const Render one = render(s, c), same = renderSupersampled(s, c, 1), four = renderSupersampled(s, c, 4);
  EXPECT_EQ(same.rgb, one.rgb) << "1 sample per pixel is render()";
  EXPECT_EQ(same.covered, one.covered);
  ASSERT_GT(one.coveredCount(), 100u);
  EXPECT_EQ(four.width, c.width);
  EXPECT_NEAR(double(four.coveredCount()), double(one.coveredCount()), 0.1 * double(one.coveredCount()));
  std::printf("[supersample] mean of the white surface: 1 sample %.1f, 4x4 samples %.1f\n", mean(one), mean(four));
  EXPECT_LT(mean(one), 180) << "one sample per pixel: the mip level mixes in the padding";
  EXPECT_GT(mean(four), 220) << "supersampled: the surface as it is";
}

TEST(Compare, RenderIsTheSameForAnyThreadCount) {
  const Scene s = sceneOf(terrain(), 0);
  const auto cams = viewpoints(s, 15, smallViews());
  ASSERT_FALSE(cams.empty());
  Render one;
  {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 1);
    one = render(s, cams[1]);
  }
  const Render many = render(s, cams[1]);
  EXPECT_EQ(one.rgb, many.rgb);
  EXPECT_EQ(one.covered, many.covered);
}

TEST(Compare, TilesetLevelsAgainstTheirLeaves) {
  // The Mars 3D Tiles set (b3dm, 5 levels) against its own leaves: the leaf level is the
  // reference itself, coarser levels score lower.
  const std::string ts = std::string(CITYLOD_DATA_DIR) + "/mars-jpl-landform-3dtiles/tileset.json";
  if (!std::filesystem::exists(ts)) GTEST_SKIP() << "no " << ts;
  CompareOptions o = smallViews();
  o.maxTargets = 2;
  o.azimuths = 2;
  const CompareReport r = runCompare(ts, ts, o);
  ASSERT_LT(r.exitCode, 2) << r.diagnostics.summary();
  ASSERT_GE(r.rows.size(), 3u);
  const LevelScore& leaf = r.rows.back();
  const LevelScore& root = r.rows.front();
  EXPECT_TRUE(std::isinf(leaf.stats.psnr())) << "the finest level is the reference: PSNR " << leaf.stats.psnr();
  EXPECT_NEAR(leaf.stats.coverage(), 1.0, 1e-12);
  EXPECT_TRUE(std::isfinite(root.stats.psnr()));
  EXPECT_LT(root.stats.ssim(), leaf.stats.ssim());
  EXPECT_GT(root.geometryBytes + root.textureBytes, 0u);
  EXPECT_GT(leaf.textureBytes, 0u) << "b3dm images are counted as texture bytes";
  EXPECT_LT(root.geometryBytes + root.textureBytes, leaf.geometryBytes + leaf.textureBytes);
}

TEST(Compare, WholeTilesetAtAnSseFollowsTheRefinementRule) {
  const std::string ts = std::string(CITYLOD_DATA_DIR) + "/mars-jpl-landform-3dtiles/tileset.json";
  if (!std::filesystem::exists(ts)) GTEST_SKIP() << "no " << ts;
  CompareOptions o = smallViews();
  o.maxTargets = 1;
  o.azimuths = 2;
  o.levels = {0};
  // An SSE nothing reaches: the root alone is drawn, so the row scores as level 0 does.
  o.tilesetSse = 1e12;
  const CompareReport coarse = runCompare(ts, ts, o);
  ASSERT_EQ(coarse.rows.size(), 2u) << coarse.diagnostics.summary();
  EXPECT_EQ(coarse.rows[1].stats.squaredError, coarse.rows[0].stats.squaredError);
  EXPECT_EQ(coarse.rows[1].stats.bothCovered, coarse.rows[0].stats.bothCovered);
  EXPECT_EQ(coarse.rows[1].nodes, coarse.rows[0].nodes);
  EXPECT_TRUE(std::isfinite(coarse.rows[1].stats.psnr()));
  // An SSE everything exceeds: refined down to the leaves, which are the reference.
  o.tilesetSse = 1e-9;
  const CompareReport fine = runCompare(ts, ts, o);
  ASSERT_EQ(fine.rows.size(), 2u);
  EXPECT_TRUE(std::isinf(fine.rows[1].stats.psnr())) << fine.rows[1].stats.psnr();
  EXPECT_GT(fine.rows[1].nodes, coarse.rows[1].nodes);
}

TEST(Compare, CliWritesTheJsonReport) {
  const std::string ts = std::string(CITYLOD_DATA_DIR) + "/mars-jpl-landform-3dtiles/tileset.json";
  if (!std::filesystem::exists(ts)) GTEST_SKIP() << "no " << ts;
  const std::filesystem::path dir = std::filesystem::path(CITYLOD_TEST_TMP) / "compare_cli";
  std::filesystem::create_directories(dir);
  const std::string json = (dir / "report.json").string();
  std::filesystem::remove(json);
  const std::string cmd = std::string(CITYLOD_BIN_DIR) + "/citylod compare '" + ts + "' '" + ts + "' --levels 0 " +
                          "--view-errors 2.5 --width 64 --height 64 --targets 1 --azimuths 1 --json '" + json + "' > /dev/null";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  std::ifstream in(json);
  const nlohmann::json j = nlohmann::json::parse(in);
  ASSERT_EQ(j["levels"].size(), 1u);
  EXPECT_EQ(j["levels"][0]["level"], 0);
  EXPECT_EQ(j["levels"][0]["viewError"], 2.5);
  EXPECT_EQ(j["levels"][0]["viewCount"], 2) << "one target: nadir + one azimuth";
  EXPECT_GT(j["levels"][0]["bytes"].get<double>(), 0);
  // A bad level is a usage error.
  const std::string bad = std::string(CITYLOD_BIN_DIR) + "/citylod compare '" + ts + "' '" + ts + "' --levels 99 > /dev/null 2>&1";
  EXPECT_EQ(WEXITSTATUS(std::system(bad.c_str())), 2);
}
