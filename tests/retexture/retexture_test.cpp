// Texture reconstruction ("texture: rebuild") on a synthetic textured grid with four UV charts
// and on one real ContextCapture tile (production5), against the downscale baseline.
#include "stages/retexture/retexture.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include <tbb/global_control.h>

#include "stages/ingest/osgb/osgb_reader.h"
#include "stages/simplify/simplify.h"

using namespace citylod;

namespace {

constexpr double kSide = 8.0;  // metres
constexpr int kTex = 512;      // texels per texture side
constexpr double kPad = 0.02;  // UV padding around each quadrant chart (black)

double height(double x, double y) { return 0.4 * std::sin(0.9 * x) * std::cos(0.7 * y); }

/// Colour of the synthetic surface at (x, y): soft checker of 1 m squares in red, gradients in
/// green and blue.
cv::Vec3b colourAt(double x, double y) {
  const double c = 0.5 + 0.5 * std::tanh(3 * std::sin(M_PI * x) * std::sin(M_PI * y));
  return cv::Vec3b(cv::saturate_cast<uchar>(255 * y / kSide), cv::saturate_cast<uchar>(255 * x / kSide),
                   cv::saturate_cast<uchar>(40 + 200 * c));  // BGR
}

/// Quadrant q of the square [0,8]^2 maps to texture cell (q%2, q/2) with padding.
void uvOf(double x, double y, int q, float& u, float& v) {
  const double lx = (x - (q % 2) * kSide / 2) / (kSide / 2), ly = (y - (q / 2) * kSide / 2) / (kSide / 2);
  u = float((q % 2) * 0.5 + kPad + lx * (0.5 - 2 * kPad));
  v = float((q / 2) * 0.5 + kPad + (1 - ly) * (0.5 - 2 * kPad));
}

/// An n x n quad grid over a bumpy height field, four UV charts (quadrants) in one texture.
Mesh texturedGrid(int n) {
  Mesh m;
  cv::Mat img(kTex, kTex, CV_8UC3, cv::Scalar(0, 0, 0));
  for (int py = 0; py < kTex; ++py)
    for (int px = 0; px < kTex; ++px) {
      const double u = (px + 0.5) / kTex, v = (py + 0.5) / kTex;
      const int qx = u < 0.5 ? 0 : 1, qy = v < 0.5 ? 0 : 1;
      const double lx = (u - qx * 0.5 - kPad) / (0.5 - 2 * kPad), ly = 1 - (v - qy * 0.5 - kPad) / (0.5 - 2 * kPad);
      if (lx < -0.01 || lx > 1.01 || ly < -0.01 || ly > 1.01) continue;
      img.at<cv::Vec3b>(py, px) = colourAt((qx + lx) * kSide / 2, (qy + ly) * kSide / 2);
    }
  const int h = n / 2;
  for (int q = 0; q < 4; ++q) {
    const std::uint32_t base = std::uint32_t(m.vertexCount());
    for (int j = 0; j <= h; ++j)
      for (int i = 0; i <= h; ++i) {
        const double x = ((q % 2) * h + i) * kSide / n, y = ((q / 2) * h + j) * kSide / n;
        m.positions.insert(m.positions.end(), {x, y, height(x, y)});
        float u, v;
        uvOf(x, y, q, u, v);
        m.uvs.insert(m.uvs.end(), {u, v});
      }
    for (int j = 0; j < h; ++j)
      for (int i = 0; i < h; ++i) {
        const std::uint32_t a = base + std::uint32_t(j * (h + 1) + i), b = a + 1, c = a + std::uint32_t(h + 1), d = c + 1;
        m.indices.insert(m.indices.end(), {a, b, d, a, d, c});
        m.faceTexture.insert(m.faceTexture.end(), {0, 0});
      }
  }
  std::vector<unsigned char> buf;
  cv::imencode(".png", img, buf);
  Texture t;
  t.format = ImageFormat::Png;
  t.width = t.height = kTex;
  t.channels = 3;
  t.bytes.assign(buf.begin(), buf.end());
  m.textures.push_back(std::move(t));
  return m;
}

/// Texel centres covered by triangles of two different charts (page texels, output UVs).
std::size_t chartOverlaps(const Mesh& m) {
  std::size_t overlaps = 0;
  for (std::size_t p = 0; p < m.textures.size(); ++p) {
    const int W = int(m.textures[p].width), H = int(m.textures[p].height);
    std::vector<std::uint32_t> owner(std::size_t(W) * std::size_t(H), kNoTexture);
    for (std::size_t f = 0; f < m.triangleCount(); ++f) {
      if (m.faceTexture[f] != p) continue;
      double P[3][2];
      for (int k = 0; k < 3; ++k) {
        P[k][0] = double(m.uvs[2 * m.indices[3 * f + std::size_t(k)]]) * W;
        P[k][1] = double(m.uvs[2 * m.indices[3 * f + std::size_t(k)] + 1]) * H;
      }
      const double area = (P[1][0] - P[0][0]) * (P[2][1] - P[0][1]) - (P[2][0] - P[0][0]) * (P[1][1] - P[0][1]);
      if (area == 0) continue;
      const double s = area > 0 ? 1 : -1;
      const int x0 = std::max(0, int(std::floor(std::min({P[0][0], P[1][0], P[2][0]}))));
      const int x1 = std::min(W - 1, int(std::ceil(std::max({P[0][0], P[1][0], P[2][0]}))));
      const int y0 = std::max(0, int(std::floor(std::min({P[0][1], P[1][1], P[2][1]}))));
      const int y1 = std::min(H - 1, int(std::ceil(std::max({P[0][1], P[1][1], P[2][1]}))));
      for (int y = y0; y <= y1; ++y)
        for (int x = x0; x <= x1; ++x) {
          const double px = x + 0.5, py = y + 0.5;
          bool in = true;
          for (int e = 0; e < 3; ++e) {
            const double* a = P[e];
            const double* b = P[(e + 1) % 3];
            if (s * ((b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])) <= 0) in = false;
          }
          if (!in) continue;
          auto& o = owner[std::size_t(y) * std::size_t(W) + std::size_t(x)];
          if (o != kNoTexture && o != m.faceChart[f]) ++overlaps;
          o = m.faceChart[f];
        }
    }
  }
  return overlaps;
}

void expectUvsInside(const Mesh& m) {
  for (float u : m.uvs) {
    ASSERT_GE(u, 0.f);
    ASSERT_LE(u, 1.f);
  }
}

double seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

TEST(Retexture, UvChartsOfTheSyntheticGrid) {
  const Mesh m = texturedGrid(32);
  std::vector<std::uint32_t> charts;
  EXPECT_EQ(computeUvCharts(m, charts), 4u) << "four quadrant charts";
  EXPECT_NEAR(medianTexelDensity(m), (0.5 - 2 * kPad) * kTex / (kSide / 2), 3.0) << "~59 texels per metre";
}

TEST(Retexture, FidelityOfIdenticalAndBlurredCopies) {
  const Mesh m = texturedGrid(32);
  const FidelityResult same = measureTextureFidelity(m, m, {20000, 1});
  ASSERT_FALSE(same.diagnostics.hasErrors()) << same.diagnostics.summary();
  EXPECT_GT(same.psnr, 60) << "identical pair";
  Mesh blurred = m;
  cv::Mat img = cv::imdecode(m.textures[0].bytes, cv::IMREAD_COLOR), out;
  cv::GaussianBlur(img, out, cv::Size(0, 0), 3.0);
  std::vector<unsigned char> buf;
  cv::imencode(".png", out, buf);
  blurred.textures[0].bytes.assign(buf.begin(), buf.end());
  const FidelityResult blur = measureTextureFidelity(blurred, m, {20000, 1});
  std::printf("[fidelity] identical %.1f dB, blurred (sigma 3 texels) %.2f dB\n", same.psnr, blur.psnr);
  EXPECT_LT(blur.psnr, same.psnr - 10);
}

TEST(Retexture, SyntheticGridSimplifiedAndRebuilt) {
  const Mesh source = texturedGrid(64);  // 8192 triangles
  Mesh simplified = source;
  SimplifyOptions so;
  so.targetRatio = 0.25;
  so.ignoreSeams = true;
  simplifyMesh(simplified, so);
  ASSERT_GT(simplified.triangleCount(), 0u);
  RetextureOptions o;
  o.texelsPerMetre = medianTexelDensity(source);  // full density: should come back nearly exact
  const auto t0 = std::chrono::steady_clock::now();
  const RetextureResult r = retexture(simplified, source, o);
  const double dt = seconds(t0);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.validate(), "");
  EXPECT_EQ(r.mesh.triangleCount(), simplified.triangleCount());
  expectUvsInside(r.mesh);
  EXPECT_EQ(chartOverlaps(r.mesh), 0u) << "charts never overlap in the atlas";
  const FidelityResult fid = measureTextureFidelity(r.mesh, source, {100000, 7});
  ASSERT_FALSE(fid.diagnostics.hasErrors()) << fid.diagnostics.summary();
  std::printf("[synthetic] %zu -> %zu tris, %llu charts (%llu source, %llu split), %llu pages, %llu texels, util %.2f, "
              "%.1f tx/m, fallbacks %llu/%llu, PSNR %.2f dB, %.2f s (bake %.2f s)\n",
              source.triangleCount(), simplified.triangleCount(), (unsigned long long)r.stats.charts,
              (unsigned long long)r.stats.sourceCharts, (unsigned long long)r.stats.splitCharts,
              (unsigned long long)r.stats.pages, (unsigned long long)r.stats.texels, r.stats.utilization,
              r.stats.texelsPerMetre, (unsigned long long)r.stats.closestPointFallbacks,
              (unsigned long long)r.stats.bakedTexels, fid.psnr, dt, r.stats.bakeSeconds);
  EXPECT_GT(fid.psnr, 35) << "full-density rebake of the checker comes back above 35 dB";

  // Half density (the default) still scores well, and the run is deterministic.
  RetextureOptions half;
  const RetextureResult a = retexture(simplified, source, half), b = retexture(simplified, source, half);
  EXPECT_NEAR(a.stats.texelsPerMetre, 0.5 * medianTexelDensity(source), 1e-9);
  ASSERT_EQ(a.mesh.textures.size(), b.mesh.textures.size());
  EXPECT_EQ(a.mesh.uvs, b.mesh.uvs);
  EXPECT_EQ(a.mesh.indices, b.mesh.indices);
  for (std::size_t p = 0; p < a.mesh.textures.size(); ++p) EXPECT_EQ(a.mesh.textures[p].bytes, b.mesh.textures[p].bytes);
  const FidelityResult fh = measureTextureFidelity(a.mesh, source, {100000, 7});
  std::printf("[synthetic] half density: %llu texels, PSNR %.2f dB\n", (unsigned long long)a.stats.texels, fh.psnr);
  EXPECT_GT(fh.psnr, 28);
  EXPECT_EQ(chartOverlaps(a.mesh), 0u);

  // Gutters and empty texels are filled: the synthetic colours never go below 40 in red, so a
  // black texel anywhere on the page would be an unfilled one.
  for (const auto& t : a.mesh.textures) {
    const cv::Mat img = cv::imdecode(t.bytes, cv::IMREAD_COLOR);
    std::vector<cv::Mat> ch;
    cv::split(img, ch);
    double lo = 0;
    cv::minMaxLoc(ch[2], &lo);
    EXPECT_GT(lo, 20) << "no black (unfilled) texel on the page";
  }

  // The output does not depend on the thread count.
  RetextureResult one;
  {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 1);
    one = retexture(simplified, source, half);
  }
  EXPECT_EQ(one.mesh.uvs, a.mesh.uvs);
  ASSERT_EQ(one.mesh.textures.size(), a.mesh.textures.size());
  for (std::size_t p = 0; p < a.mesh.textures.size(); ++p) EXPECT_EQ(one.mesh.textures[p].bytes, a.mesh.textures[p].bytes);
}

TEST(Retexture, ChartsFollowTheSourceAndDensityIsConsistent) {
  const Mesh source = texturedGrid(32);
  Mesh simplified = source;
  SimplifyOptions so;
  so.targetRatio = 0.3;
  so.ignoreSeams = true;
  simplifyMesh(simplified, so);
  RetextureOptions o;
  o.mergeBelowFaces = 0;  // pure source charts
  const RetextureResult r = retexture(simplified, source, o);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  // One chart per source quadrant, plus a few where a face straddling a quadrant border voted
  // for a chart it is not edge-connected to.
  EXPECT_GE(r.stats.charts, 4u);
  EXPECT_LE(r.stats.charts, 10u);
  EXPECT_EQ(chartOverlaps(r.mesh), 0u);
  // Texels per metre per face within a factor 2 of the chosen density (LSCM charts are
  // area-normalized, and stretch is bounded by maxChartDistortion).
  const double W = r.mesh.textures[0].width, H = r.mesh.textures[0].height;
  double lo = 1e30, hi = 0;
  for (std::size_t f = 0; f < r.mesh.triangleCount(); ++f) {
    const auto* I = &r.mesh.indices[3 * f];
    const double* a = &r.mesh.positions[3 * I[0]];
    const double* b = &r.mesh.positions[3 * I[1]];
    const double* c = &r.mesh.positions[3 * I[2]];
    const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    const double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    const double a3 = 0.5 * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    const float* p = &r.mesh.uvs[2 * I[0]];
    const float* q = &r.mesh.uvs[2 * I[1]];
    const float* s = &r.mesh.uvs[2 * I[2]];
    const double at = 0.5 * std::abs(double(q[0] - p[0]) * (s[1] - p[1]) - double(s[0] - p[0]) * (q[1] - p[1])) * W * H;
    if (a3 < 1e-6) continue;
    const double d = std::sqrt(at / a3);
    lo = std::min(lo, d);
    hi = std::max(hi, d);
  }
  std::printf("[density] per-face texels/metre %.1f .. %.1f (target %.1f)\n", lo, hi, r.stats.texelsPerMetre);
  EXPECT_GT(lo, r.stats.texelsPerMetre / 2);
  EXPECT_LT(hi, r.stats.texelsPerMetre * 2);
}

// One production5 tile: 25% with ignoreSeams + rebuild, against the downscale baseline
// (children's atlases halved, seams kept) at the same texel budget.
TEST(Retexture, RealTileRebuildVersusDownscale) {
  const std::string prod = std::string(CITYLOD_DATA_DIR) + "/cc-osgb-production5";
  if (!std::filesystem::exists(prod + "/metadata.xml")) GTEST_SKIP() << "no " << prod;
  const IngestPlan plan = planOsgb(prod, IngestOptions{});
  const SourceRecord* src = nullptr;
  for (const auto& s : plan.sources)
    if (s.name == "Tile_+000_+013") src = &s;
  ASSERT_NE(src, nullptr);
  auto t0 = std::chrono::steady_clock::now();
  const IngestResult in = readOsgbTile(*src, plan, IngestOptions{});
  ASSERT_FALSE(in.diagnostics.hasErrors()) << in.diagnostics.summary();
  const Mesh& finer = in.mesh;
  std::printf("[real] read %zu tris, %zu textures in %.2f s\n", finer.triangleCount(), finer.textures.size(), seconds(t0));

  // Downscale baseline: textures halved (UVs unchanged), seams kept, same error bound as
  // buildParent (0.005 of a 200 m parent node).
  t0 = std::chrono::steady_clock::now();
  Mesh down = finer;
  std::uint64_t downTexels = 0;
  for (auto& t : down.textures) {
    cv::Mat img = cv::imdecode(t.bytes, cv::IMREAD_COLOR), half;
    cv::resize(img, half, cv::Size(std::max(4, img.cols / 2), std::max(4, img.rows / 2)), 0, 0, cv::INTER_AREA);
    std::vector<unsigned char> buf;
    cv::imencode(".jpg", half, buf, {cv::IMWRITE_JPEG_QUALITY, 90});
    t.bytes.assign(buf.begin(), buf.end());
    t.width = std::uint32_t(half.cols);
    t.height = std::uint32_t(half.rows);
    downTexels += std::uint64_t(half.cols) * std::uint64_t(half.rows);
  }
  weldExact(down);
  SimplifyOptions ds;
  ds.targetRatio = 0.25;
  ds.maxError = 1.0;
  simplifyMesh(down, ds);
  const double tDown = seconds(t0);

  t0 = std::chrono::steady_clock::now();
  Mesh simplified = finer;
  weldExact(simplified);
  SimplifyOptions so;
  so.targetRatio = 0.25;
  so.ignoreSeams = true;
  simplifyMesh(simplified, so);
  const double tSimp = seconds(t0);
  RetextureOptions o;
  {
    Mesh sized = finer;  // texture sizes may be unknown in the records: decode headers
    for (auto& t : sized.textures) {
      const cv::Mat img = cv::imdecode(t.bytes, cv::IMREAD_COLOR);
      t.width = std::uint32_t(img.cols);
      t.height = std::uint32_t(img.rows);
    }
    o.texelsPerMetre = medianTexelDensity(sized);  // start at the finer density ...
  }
  o.maxTexels = downTexels;  // ... and let the baseline's texel budget cap it
  const RetextureResult r = retexture(simplified, finer, o);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.validate(), "");
  expectUvsInside(r.mesh);
  EXPECT_LE(r.stats.texels, downTexels);
  EXPECT_EQ(chartOverlaps(r.mesh), 0u);

  const FidelityOptions fo{100000, 3};
  const FidelityResult fr = measureTextureFidelity(r.mesh, finer, fo), fd = measureTextureFidelity(down, finer, fo);
  std::size_t bytesR = 0, bytesD = 0;
  for (const auto& t : r.mesh.textures) bytesR += t.bytes.size();
  for (const auto& t : down.textures) bytesD += t.bytes.size();
  std::printf("[real] finer: %zu tris, median %.1f tx/m, %llu source charts\n", finer.triangleCount(),
              r.stats.finerTexelsPerMetre, (unsigned long long)r.stats.sourceCharts);
  std::printf("[real] downscale: %zu tris, %llu texels, %zu JPEG bytes, PSNR %.2f dB (mean dist %.3f m), %.2f s\n",
              down.triangleCount(), (unsigned long long)downTexels, bytesD, fd.psnr, fd.meanDistance, tDown);
  std::printf("[real] rebuild:   %zu tris, %llu texels, %zu JPEG bytes, PSNR %.2f dB (mean dist %.3f m), simplify %.2f s, "
              "retexture %.2f s (bake %.2f s, %llu texels baked, %llu closest-point fallbacks), %llu charts (%llu split), "
              "%llu pages, util %.2f, %.1f tx/m\n",
              r.mesh.triangleCount(), (unsigned long long)r.stats.texels, bytesR, fr.psnr, fr.meanDistance, tSimp,
              r.stats.seconds, r.stats.bakeSeconds, (unsigned long long)r.stats.bakedTexels,
              (unsigned long long)r.stats.closestPointFallbacks, (unsigned long long)r.stats.charts,
              (unsigned long long)r.stats.splitCharts, (unsigned long long)r.stats.pages, r.stats.utilization,
              r.stats.texelsPerMetre);
  EXPECT_GT(fr.psnr, 20);

  // Same geometry as the baseline (its seam-kept mesh), rebuilt at the same texel budget:
  // isolates the texture from the simplification.
  t0 = std::chrono::steady_clock::now();
  const RetextureResult same = retexture(down, finer, o);
  const double tSame = seconds(t0);
  ASSERT_FALSE(same.diagnostics.hasErrors()) << same.diagnostics.summary();
  EXPECT_EQ(chartOverlaps(same.mesh), 0u);
  const FidelityResult fs = measureTextureFidelity(same.mesh, finer, fo);
  std::size_t bytesS = 0;
  for (const auto& t : same.mesh.textures) bytesS += t.bytes.size();
  std::printf("[real] rebuild on the downscale geometry: %zu tris, %llu texels, %zu JPEG bytes, PSNR %.2f dB, %.2f s, "
              "%llu charts, util %.2f, %.1f tx/m\n",
              same.mesh.triangleCount(), (unsigned long long)same.stats.texels, bytesS, fs.psnr, tSame,
              (unsigned long long)same.stats.charts, same.stats.utilization, same.stats.texelsPerMetre);
}
