// The retexture speed-ups (issue 19, build time) give the same bytes as the plain versions they
// replaced: pushPull's loops, the padding fill's coverage mask (EdgeBand spans instead of a
// closestOnTriangle test per texel) and its byte-level push-pull, anyWithin against closest.
// The references below are the code as it was before (kept here only to compare against).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <random>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "stages/ingest/osgb/osgb_reader.h"
#include "stages/retexture/surface_query.h"

using namespace citylod;

namespace {

// pushPull as it was: one texel at a time.
void referencePushPull(std::vector<float>& rgb, std::vector<float>& w, int W, int H) {
  if (W <= 1 && H <= 1) return;
  const int w2 = (W + 1) / 2, h2 = (H + 1) / 2;
  std::vector<float> crgb(std::size_t(w2) * std::size_t(h2) * 3, 0.f), cw(std::size_t(w2) * std::size_t(h2), 0.f);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const std::size_t i = std::size_t(y) * std::size_t(W) + std::size_t(x);
      const std::size_t j = std::size_t(y / 2) * std::size_t(w2) + std::size_t(x / 2);
      cw[j] += w[i];
      for (int k = 0; k < 3; ++k) crgb[3 * j + std::size_t(k)] += rgb[3 * i + std::size_t(k)] * w[i];
    }
  for (std::size_t j = 0; j < cw.size(); ++j)
    if (cw[j] > 0) {
      for (int k = 0; k < 3; ++k) crgb[3 * j + std::size_t(k)] /= cw[j];
      cw[j] = std::min(1.f, cw[j]);
    }
  referencePushPull(crgb, cw, w2, h2);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const std::size_t i = std::size_t(y) * std::size_t(W) + std::size_t(x);
      if (w[i] >= 1) continue;
      const double cx = (x + 0.5) / 2 - 0.5, cy = (y + 0.5) / 2 - 0.5;
      const int xa = std::clamp(int(std::floor(cx)), 0, w2 - 1), ya = std::clamp(int(std::floor(cy)), 0, h2 - 1);
      const int xb = std::min(xa + 1, w2 - 1), yb = std::min(ya + 1, h2 - 1);
      const float ax = float(std::clamp(cx - std::floor(cx), 0.0, 1.0)), ay = float(std::clamp(cy - std::floor(cy), 0.0, 1.0));
      const float a = 1 - w[i];
      for (int k = 0; k < 3; ++k) {
        auto at = [&](int xx, int yy) { return crgb[3 * (std::size_t(yy) * std::size_t(w2) + std::size_t(xx)) + std::size_t(k)]; };
        const float c = (at(xa, ya) * (1 - ax) + at(xb, ya) * ax) * (1 - ay) + (at(xa, yb) * (1 - ax) + at(xb, yb) * ax) * ay;
        rgb[3 * i + std::size_t(k)] = rgb[3 * i + std::size_t(k)] * w[i] + a * c;
      }
      w[i] = 1;
    }
}

// TextureSampler's padding fill as it was: the exact distance test on every texel of every
// face's box, float copy, pushPull, lround.
std::vector<cv::Mat> referenceFill(const Mesh& mesh, double keepRadius) {
  std::vector<cv::Mat> images(mesh.textures.size());
  for (std::size_t t = 0; t < mesh.textures.size(); ++t) {
    const auto& tex = mesh.textures[t];
    images[t] = cv::imdecode(cv::Mat(1, int(tex.bytes.size()), CV_8U, const_cast<std::uint8_t*>(tex.bytes.data())), cv::IMREAD_COLOR);
    cv::Mat& img = images[t];
    const int W = img.cols, H = img.rows;
    std::vector<float> w(std::size_t(W) * std::size_t(H), 0.f);
    bool any = false;
    for (std::size_t f = 0; f < mesh.triangleCount(); ++f) {
      if (mesh.faceTexture[f] != t) continue;
      any = true;
      double P[3][3];
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t v = mesh.indices[3 * f + std::size_t(k)];
        P[k][0] = double(mesh.uvs[2 * std::size_t(v)]) * W;
        P[k][1] = double(mesh.uvs[2 * std::size_t(v) + 1]) * H;
        P[k][2] = 0;
      }
      const double pad = std::ceil(keepRadius);
      const int x0 = std::max(0, int(std::floor(std::min({P[0][0], P[1][0], P[2][0]}) - pad)));
      const int x1 = std::min(W - 1, int(std::ceil(std::max({P[0][0], P[1][0], P[2][0]}) + pad)));
      const int y0 = std::max(0, int(std::floor(std::min({P[0][1], P[1][1], P[2][1]}) - pad)));
      const int y1 = std::min(H - 1, int(std::ceil(std::max({P[0][1], P[1][1], P[2][1]}) + pad)));
      if (double(x1 - x0) * double(y1 - y0) > 16e6) continue;
      for (int y = y0; y <= y1; ++y)
        for (int x = x0; x <= x1; ++x) {
          float& wt = w[std::size_t(y) * std::size_t(W) + std::size_t(x)];
          if (wt > 0) continue;
          const double p[3] = {x + 0.5, y + 0.5, 0};
          const auto b = retex::closestOnTriangle(p, P[0], P[1], P[2]);
          const double qx = (1 - b[0] - b[1]) * P[0][0] + b[0] * P[1][0] + b[1] * P[2][0] - p[0];
          const double qy = (1 - b[0] - b[1]) * P[0][1] + b[0] * P[1][1] + b[1] * P[2][1] - p[1];
          if (qx * qx + qy * qy < keepRadius * keepRadius) wt = 1;
        }
    }
    if (!any) continue;
    std::vector<float> rgb(3 * w.size());
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x)
        for (int k = 0; k < 3; ++k)
          rgb[3 * (std::size_t(y) * std::size_t(W) + std::size_t(x)) + std::size_t(k)] = float(img.ptr<std::uint8_t>(y)[3 * x + k]);
    std::vector<float> keep = w;
    referencePushPull(rgb, w, W, H);
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const std::size_t i = std::size_t(y) * std::size_t(W) + std::size_t(x);
        if (keep[i] > 0) continue;
        for (int k = 0; k < 3; ++k)
          img.ptr<std::uint8_t>(y)[3 * x + k] = cv::saturate_cast<std::uint8_t>(std::lround(rgb[3 * i + std::size_t(k)]));
      }
  }
  return images;
}

bool sameImage(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0;
}

// Random triangles of all shapes (slivers, degenerate, large, tiny, off the texture) on a noise
// texture of odd size.
Mesh randomChartSoup(std::uint32_t seed, int W, int H, int faces) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-0.05, 1.05), s(0, 1);
  Mesh m;
  for (int f = 0; f < faces; ++f) {
    const double cx = u(rng), cy = u(rng);
    const double size = std::pow(10.0, -3 + 2.5 * s(rng));  // 0.001 .. 0.3 of the texture
    const int kind = int(rng() % 5);
    for (int k = 0; k < 3; ++k) {
      double x = cx + size * (s(rng) - 0.5), y = cy + size * (s(rng) - 0.5);
      if (kind == 0 && k == 2) {  // collinear
        x = 2 * m.uvs[m.uvs.size() - 2] - m.uvs[m.uvs.size() - 4];
        y = 2 * m.uvs[m.uvs.size() - 1] - m.uvs[m.uvs.size() - 3];
      }
      if (kind == 1 && k == 2) {  // sliver
        x = m.uvs[m.uvs.size() - 2] + 1e-4 * s(rng);
        y = m.uvs[m.uvs.size() - 1] + size * 3;
      }
      if (kind == 2 && k == 1) {  // on texel centres
        x = (std::floor(cx * W) + 0.5) / W;
        y = (std::floor(cy * H) + 0.5) / H;
      }
      m.positions.insert(m.positions.end(), {x, y, 0});
      m.uvs.push_back(float(x));
      m.uvs.push_back(float(y));
      m.indices.push_back(std::uint32_t(m.indices.size()));
    }
    m.faceTexture.push_back(0);
  }
  cv::Mat img(H, W, CV_8UC3);
  cv::randu(img, cv::Scalar(0, 0, 0), cv::Scalar(256, 256, 256));
  std::vector<unsigned char> buf;
  cv::imencode(".png", img, buf);
  Texture t;
  t.format = ImageFormat::Png;
  t.width = std::uint32_t(W);
  t.height = std::uint32_t(H);
  t.channels = 3;
  t.bytes.assign(buf.begin(), buf.end());
  m.textures.push_back(std::move(t));
  return m;
}

}  // namespace

TEST(RetextureSpeedup, PushPullEqualsThePerTexelVersion) {
  std::mt19937 rng(5);
  for (const auto& [W, H] : std::vector<std::pair<int, int>>{{1, 1}, {1, 7}, {2, 2}, {3, 5}, {17, 9}, {64, 33}, {257, 130}}) {
    std::vector<float> rgb(std::size_t(W) * std::size_t(H) * 3), w(std::size_t(W) * std::size_t(H));
    for (auto& c : rgb) c = float(rng() % 25600) / 100.f;
    for (auto& x : w) x = rng() % 3 == 0 ? 1.f : (rng() % 4 == 0 ? float(rng() % 100) / 100.f : 0.f);
    std::vector<float> rgb2 = rgb, w2 = w;
    retex::pushPull(rgb, w, W, H);
    referencePushPull(rgb2, w2, W, H);
    ASSERT_EQ(rgb.size(), rgb2.size());
    for (std::size_t i = 0; i < rgb.size(); ++i) ASSERT_EQ(rgb[i], rgb2[i]) << W << "x" << H << " at " << i;
    EXPECT_EQ(w, w2);
  }
}

TEST(RetextureSpeedup, RoundToByteEqualsLround) {
  for (float x : {-1e9f, -1.f, -0.5f, -0.49f, -0.f, 0.f, 0.49999997f, 0.5f, 0.50000006f, 1.5f, 2.5f, 127.5f, 254.49998f, 254.5f,
                  255.f, 255.5f, 1e9f, std::nanf("")})
    EXPECT_EQ(retex::roundToByte(x), cv::saturate_cast<std::uint8_t>(std::lround(x))) << x;
  for (int i = -1000; i < 27000; ++i) {
    const float x = float(i) / 100.f;
    ASSERT_EQ(retex::roundToByte(x), cv::saturate_cast<std::uint8_t>(std::lround(x))) << x;
    const float y = std::nextafter(x, 1e9f), z = std::nextafter(x, -1e9f);
    ASSERT_EQ(retex::roundToByte(y), cv::saturate_cast<std::uint8_t>(std::lround(y))) << y;
    ASSERT_EQ(retex::roundToByte(z), cv::saturate_cast<std::uint8_t>(std::lround(z))) << z;
  }
}

TEST(RetextureSpeedup, PaddingFillEqualsTheExactMaskOnRandomTriangles) {
  for (std::uint32_t seed = 1; seed <= 6; ++seed)
    for (const double keep : {0.3, 0.7071}) {
      const Mesh m = randomChartSoup(seed, 97 + int(seed) * 31, 61 + int(seed) * 17, 400);
      Diagnostics d;
      const retex::TextureSampler sampler(m, d, /*fillPadding=*/true, keep);
      ASSERT_FALSE(d.hasErrors());
      const std::vector<cv::Mat> ref = referenceFill(m, keep);
      EXPECT_TRUE(sameImage(sampler.images()[0], ref[0])) << "seed " << seed << ", keep radius " << keep;
    }
}

TEST(RetextureSpeedup, PaddingFillEqualsTheExactMaskOnARealTile) {
  const std::string prod = std::string(CITYLOD_DATA_DIR) + "/cc-osgb-production5";
  if (!std::filesystem::exists(prod + "/metadata.xml")) GTEST_SKIP() << "no " << prod;
  const IngestPlan plan = planOsgb(prod, IngestOptions{});
  const SourceRecord* src = nullptr;
  for (const auto& s : plan.sources)
    if (s.name == "Tile_+000_+013") src = &s;
  ASSERT_NE(src, nullptr);
  IngestOptions io;
  io.fillPadding = false;
  const IngestResult in = readOsgbTile(*src, plan, io);
  ASSERT_FALSE(in.diagnostics.hasErrors()) << in.diagnostics.summary();
  for (const double keep : {0.3, 0.7071}) {  // ingest's padding fill, retexture's sampler
    Diagnostics d;
    const retex::TextureSampler sampler(in.mesh, d, true, keep);
    ASSERT_FALSE(d.hasErrors());
    const std::vector<cv::Mat> ref = referenceFill(in.mesh, keep);
    ASSERT_EQ(ref.size(), sampler.images().size());
    for (std::size_t t = 0; t < ref.size(); ++t)
      EXPECT_TRUE(sameImage(sampler.images()[t], ref[t])) << "texture " << t << ", keep radius " << keep;
  }
}

TEST(RetextureSpeedup, AnyWithinAgreesWithClosest) {
  const Mesh m = randomChartSoup(3, 64, 64, 300);  // triangles in the z = 0 plane
  Mesh bumpy = m;
  for (std::size_t v = 0; v < bumpy.vertexCount(); ++v) bumpy.positions[3 * v + 2] = 0.01 * std::sin(37.0 * double(v));
  const retex::SurfaceIndex index(bumpy);
  ASSERT_TRUE(index.ok());
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-0.2, 1.2);
  int inside = 0;
  for (int i = 0; i < 3000; ++i) {
    const std::array<double, 3> p{u(rng), u(rng), 0.2 * (u(rng) - 0.5)};
    const retex::SurfaceHit h = index.closest(p, std::numeric_limits<double>::infinity());
    ASSERT_TRUE(h.found());
    EXPECT_EQ(index.distanceToFace(p, h.face), h.distance);
    EXPECT_EQ(index.anyWithin(p, h.distance * 0.999), kNoTexture) << "nothing closer than the closest";
    const std::uint32_t f = index.anyWithin(p, h.distance * 1.001 + 1e-9);
    ASSERT_NE(f, kNoTexture);
    EXPECT_LT(index.distanceToFace(p, f), h.distance * 1.001 + 1e-9);
    inside += h.distance < 0.05;
  }
  EXPECT_GT(inside, 100);
}
