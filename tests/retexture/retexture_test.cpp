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

/// Two triangles per quad of an (h+1) x (h+1) vertex grid starting at vertex `base`, texture 0.
void addQuadFaces(Mesh& m, std::uint32_t base, int h) {
  for (int j = 0; j < h; ++j)
    for (int i = 0; i < h; ++i) {
      const std::uint32_t a = base + std::uint32_t(j * (h + 1) + i), b = a + 1, c = a + std::uint32_t(h + 1), d = c + 1;
      m.indices.insert(m.indices.end(), {a, b, d, a, d, c});
      m.faceTexture.insert(m.faceTexture.end(), {0, 0});
    }
}

/// Appends `img` (kTex x kTex BGR) to the mesh's textures as a PNG.
void attachPng(Mesh& m, const cv::Mat& img) {
  std::vector<unsigned char> buf;
  cv::imencode(".png", img, buf);
  Texture t;
  t.format = ImageFormat::Png;
  t.width = t.height = kTex;
  t.channels = 3;
  t.bytes.assign(buf.begin(), buf.end());
  m.textures.push_back(std::move(t));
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
    addQuadFaces(m, base, h);
  }
  attachPng(m, img);
  return m;
}

/// One UV chart folded along x = kSide/2: u depends on |x - kSide/2| only, so the left half maps
/// mirrored onto the right half's texels (a UV map that is not injective; the surface colour is
/// mirror-symmetric, consistent with its texture).
Mesh foldedGrid(int n) {
  Mesh m;
  cv::Mat img(kTex, kTex, CV_8UC3, cv::Scalar(0, 0, 0));
  const double span = 1 - 2 * kPad;
  for (int py = 0; py < kTex; ++py)
    for (int px = 0; px < kTex; ++px) {
      const double lx = ((px + 0.5) / kTex - kPad) / span, ly = 1 - ((py + 0.5) / kTex - kPad) / span;
      if (lx < -0.01 || lx > 1.01 || ly < -0.01 || ly > 1.01) continue;
      img.at<cv::Vec3b>(py, px) = colourAt(kSide / 2 + lx * kSide / 2, ly * kSide);
    }
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const double x = i * kSide / n, y = j * kSide / n;
      m.positions.insert(m.positions.end(), {x, y, height(x, y)});
      m.uvs.insert(m.uvs.end(), {float(kPad + std::abs(x - kSide / 2) / (kSide / 2) * span), float(kPad + (1 - y / kSide) * span)});
    }
  addQuadFaces(m, 0, n);
  attachPng(m, img);
  return m;
}

/// How far chart `chart`'s atlas layout is from keeping the x/y axes of the surface: the
/// least-squares affine map (x, y) -> page texels of its vertices, then the smaller of its
/// off-diagonal and diagonal weights over the larger (0 = the chart's texel grid runs along x
/// and y, turned by right angles at most; ~1 = turned by 45 degrees).
double axisMisalignment(const Mesh& m, std::uint32_t chart) {
  double A[3][3] = {}, bu[3] = {}, bv[3] = {};
  for (std::size_t f = 0; f < m.triangleCount(); ++f) {
    if (m.faceChart[f] != chart) continue;
    const double W = m.textures[m.faceTexture[f]].width, H = m.textures[m.faceTexture[f]].height;
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t v = m.indices[3 * f + std::size_t(k)];
      const double r[3] = {m.positions[3 * v], m.positions[3 * v + 1], 1};
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) A[i][j] += r[i] * r[j];
        bu[i] += r[i] * m.uvs[2 * v] * W;
        bv[i] += r[i] * m.uvs[2 * v + 1] * H;
      }
    }
  }
  auto det3 = [](const double M[3][3]) {
    return M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1]) - M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0]) +
           M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0]);
  };
  const double d = det3(A);
  if (!(std::abs(d) > 0)) return 1;
  auto solve = [&](const double* b, int col) {  // Cramer
    double M[3][3];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) M[i][j] = j == col ? b[i] : A[i][j];
    return det3(M) / d;
  };
  const double ux = solve(bu, 0), uy = solve(bu, 1), vx = solve(bv, 0), vy = solve(bv, 1);
  const double diag = std::abs(ux) + std::abs(vy), off = std::abs(uy) + std::abs(vx);
  return std::min(diag, off) / std::max(diag, off);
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

// A texel-sized black/white checker (the finest detail a texture holds) rebaked at half its
// density: the area filter (RetextureOptions::bakeFootprintTaps, default 4) averages the two
// to two texels of the finer texture a new texel covers and gives a flat grey; one bilinear tap
// per texel (taps 1) lands at a different phase of the checker at every texel and aliases it
// into a pattern of its own.
TEST(Retexture, AreaFilteredBakeDoesNotAliasAFineChecker) {
  Mesh m;
  const int n = 16;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const double x = i * kSide / n, y = j * kSide / n;
      m.positions.insert(m.positions.end(), {x, y, 0.0});
      m.uvs.insert(m.uvs.end(), {float(0.02 + 0.96 * x / kSide), float(0.02 + 0.96 * (1 - y / kSide))});
    }
  addQuadFaces(m, 0, n);
  cv::Mat img(kTex, kTex, CV_8UC3);
  for (int py = 0; py < kTex; ++py)
    for (int px = 0; px < kTex; ++px) img.at<cv::Vec3b>(py, px) = ((px + py) % 2) ? cv::Vec3b(255, 255, 255) : cv::Vec3b(0, 0, 0);
  attachPng(m, img);
  auto bakeStats = [&](int taps, double& mean, double& sd) {
    RetextureOptions o;
    o.bakeFootprintTaps = taps;
    o.jpegQuality = 100;
    const RetextureResult r = retexture(m, m, o);
    ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
    EXPECT_NEAR(r.stats.texelsPerMetre, 0.5 * medianTexelDensity(m), 1e-9);
    // Texels of the page under the surface (their centres inside a triangle's UVs).
    const cv::Mat page = cv::imdecode(r.mesh.textures[0].bytes, cv::IMREAD_GRAYSCALE);
    const double W = page.cols, H = page.rows;
    double sum = 0, sum2 = 0, count = 0;
    for (std::size_t f = 0; f < r.mesh.triangleCount(); ++f) {
      const auto* I = &r.mesh.indices[3 * f];
      const float* a = &r.mesh.uvs[2 * I[0]];
      const float* b = &r.mesh.uvs[2 * I[1]];
      const float* c = &r.mesh.uvs[2 * I[2]];
      const double den = double(b[0] - a[0]) * (c[1] - a[1]) - double(c[0] - a[0]) * (b[1] - a[1]);
      if (std::abs(den) < 1e-12) continue;
      const int x0 = int(std::min({a[0], b[0], c[0]}) * W), x1 = int(std::max({a[0], b[0], c[0]}) * W);
      const int y0 = int(std::min({a[1], b[1], c[1]}) * H), y1 = int(std::max({a[1], b[1], c[1]}) * H);
      for (int y = std::max(0, y0); y <= std::min(page.rows - 1, y1); ++y)
        for (int x = std::max(0, x0); x <= std::min(page.cols - 1, x1); ++x) {
          const double u = (x + 0.5) / W, v = (y + 0.5) / H;
          const double l1 = ((u - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (v - a[1])) / den;
          const double l2 = ((b[0] - a[0]) * (v - a[1]) - (u - a[0]) * (b[1] - a[1])) / den;
          if (l1 < 0.05 || l2 < 0.05 || l1 + l2 > 0.95) continue;  // well inside: no gutter texels
          const double g = page.at<std::uint8_t>(y, x);
          sum += g;
          sum2 += g * g;
          ++count;
        }
    }
    ASSERT_GT(count, 1000);
    mean = sum / count;
    sd = std::sqrt(std::max(0.0, sum2 / count - mean * mean));
  };
  double meanArea = 0, sdArea = 0, meanPoint = 0, sdPoint = 0;
  bakeStats(4, meanArea, sdArea);
  bakeStats(1, meanPoint, sdPoint);
  std::printf("[area filter] half density of a 1-texel checker: taps 4 mean %.1f sd %.1f, taps 1 mean %.1f sd %.1f\n",
              meanArea, sdArea, meanPoint, sdPoint);
  EXPECT_NEAR(meanArea, 127.5, 6);
  EXPECT_LT(sdArea, 12) << "the area filter leaves a flat grey";
  EXPECT_GT(sdPoint, 2 * sdArea + 10) << "one bilinear tap per texel aliases the checker";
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

// Source-UV reuse: the quadrant charts of the synthetic grid map cleanly onto their source
// charts, so they keep the source UVs (scaled): their texel grid keeps the source's x/y axes,
// every check of the atlas still holds, and the rebake scores at least as well as LSCM given
// the same page texels.
TEST(Retexture, SourceUvReuseOnCleanCharts) {
  const Mesh source = texturedGrid(64);
  Mesh simplified = source;
  SimplifyOptions so;
  so.targetRatio = 0.25;
  so.ignoreSeams = true;
  simplifyMesh(simplified, so);
  for (const double scale : {1.0, 0.5}) {  // full and half the source density
    RetextureOptions on;
    on.texelsPerMetre = scale * medianTexelDensity(source);
    on.reuseSourceUv = true;
    on.bakeReusedFromSource = false;
    const RetextureResult ron = retexture(simplified, source, on);
    RetextureOptions off = on;  // LSCM at the same texel budget (at most the pages reuse needed)
    off.reuseSourceUv = false;
    off.maxTexels = ron.stats.texels;
    const RetextureResult roff = retexture(simplified, source, off);
    ASSERT_FALSE(ron.diagnostics.hasErrors()) << ron.diagnostics.summary();
    ASSERT_FALSE(roff.diagnostics.hasErrors()) << roff.diagnostics.summary();
    EXPECT_GT(ron.stats.reusedCharts, 0u);
    EXPECT_EQ(ron.stats.reusedCharts + ron.stats.lscmCharts, ron.stats.charts);
    EXPECT_EQ(roff.stats.reusedCharts, 0u);
    EXPECT_EQ(roff.stats.lscmCharts, roff.stats.charts);
    for (const RetextureResult* r : {&ron, &roff}) {
      EXPECT_EQ(r->mesh.validate(), "");
      EXPECT_EQ(r->mesh.triangleCount(), simplified.triangleCount());
      expectUvsInside(r->mesh);
      EXPECT_EQ(chartOverlaps(r->mesh), 0u) << "charts never overlap in the atlas";
    }
    // The largest chart (a quadrant): reused, its texel grid runs along x and y.
    std::vector<std::size_t> faces(ron.stats.charts, 0);
    for (std::uint32_t c : ron.mesh.faceChart) ++faces[c];
    const auto big = std::uint32_t(std::max_element(faces.begin(), faces.end()) - faces.begin());
    const double mis = axisMisalignment(ron.mesh, big);
    // Texels per metre per face within a factor 2 of the target with reuse too.
    const double W = ron.mesh.textures[0].width, H = ron.mesh.textures[0].height;
    double lo = 1e30, hi = 0;
    for (std::size_t f = 0; f < ron.mesh.triangleCount(); ++f) {
      if (ron.mesh.faceTexture[f] != 0) continue;
      const auto* I = &ron.mesh.indices[3 * f];
      const double* a = &ron.mesh.positions[3 * I[0]];
      const double* b = &ron.mesh.positions[3 * I[1]];
      const double* c = &ron.mesh.positions[3 * I[2]];
      const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
      const double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
      const double a3 = 0.5 * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
      const float* p = &ron.mesh.uvs[2 * I[0]];
      const float* q = &ron.mesh.uvs[2 * I[1]];
      const float* s = &ron.mesh.uvs[2 * I[2]];
      const double at = 0.5 * std::abs(double(q[0] - p[0]) * (s[1] - p[1]) - double(s[0] - p[0]) * (q[1] - p[1])) * W * H;
      if (a3 < 1e-6) continue;
      lo = std::min(lo, std::sqrt(at / a3));
      hi = std::max(hi, std::sqrt(at / a3));
    }
    const FidelityResult fon = measureTextureFidelity(ron.mesh, source, {100000, 7});
    const FidelityResult foff = measureTextureFidelity(roff.mesh, source, {100000, 7});
    ASSERT_FALSE(fon.diagnostics.hasErrors()) << fon.diagnostics.summary();
    ASSERT_FALSE(foff.diagnostics.hasErrors()) << foff.diagnostics.summary();
    std::printf("[reuse] density x%.1f: reuse %llu/%llu charts (%llu rejected), %llu texels, PSNR %.2f dB, %.3f s; "
                "LSCM %llu charts, %llu texels, PSNR %.2f dB, %.3f s; largest chart (%zu faces) misalignment reuse %.4f "
                "LSCM %.4f; per-face tx/m %.1f .. %.1f (target %.1f)\n",
                scale, (unsigned long long)ron.stats.reusedCharts, (unsigned long long)ron.stats.charts,
                (unsigned long long)ron.stats.reuseRejected, (unsigned long long)ron.stats.texels, fon.psnr, ron.stats.seconds,
                (unsigned long long)roff.stats.charts, (unsigned long long)roff.stats.texels, foff.psnr, roff.stats.seconds,
                faces[big], mis, axisMisalignment(roff.mesh, 0), lo, hi, ron.stats.texelsPerMetre);
    EXPECT_LT(mis, 0.02) << "a reused chart keeps the source texel grid's axes";
    EXPECT_GT(lo, ron.stats.texelsPerMetre / 2);
    EXPECT_LT(hi, ron.stats.texelsPerMetre * 2);
    EXPECT_LE(roff.stats.texels, ron.stats.texels);
    EXPECT_GE(fon.psnr, foff.psnr) << "reuse rebakes at least as faithfully as LSCM at the same texel budget";

    // Baking the reused charts from the source texture directly (no surface queries): the same
    // layout, most of their texels taken directly, and the rebake still faithful.
    RetextureOptions dir = on;
    dir.bakeReusedFromSource = true;
    const RetextureResult rd = retexture(simplified, source, dir);
    ASSERT_FALSE(rd.diagnostics.hasErrors()) << rd.diagnostics.summary();
    EXPECT_EQ(rd.mesh.uvs, ron.mesh.uvs);
    EXPECT_EQ(chartOverlaps(rd.mesh), 0u);
    EXPECT_GT(rd.stats.directTexels, rd.stats.bakedTexels / 2);
    EXPECT_EQ(ron.stats.directTexels, 0u);
    const FidelityResult fd = measureTextureFidelity(rd.mesh, source, {100000, 7});
    std::printf("[reuse] density x%.1f, reused charts baked from the source: %llu/%llu texels direct, PSNR %.2f dB\n", scale,
                (unsigned long long)rd.stats.directTexels, (unsigned long long)rd.stats.bakedTexels, fd.psnr);
    EXPECT_GT(fd.psnr, scale == 1.0 ? 35 : 28);

    // Deterministic, and independent of the thread count, with reuse on too.
    RetextureResult one;
    {
      tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 1);
      one = retexture(simplified, source, on);
    }
    EXPECT_EQ(one.mesh.uvs, ron.mesh.uvs);
    EXPECT_EQ(one.mesh.indices, ron.mesh.indices);
    ASSERT_EQ(one.mesh.textures.size(), ron.mesh.textures.size());
    for (std::size_t p = 0; p < one.mesh.textures.size(); ++p) EXPECT_EQ(one.mesh.textures[p].bytes, ron.mesh.textures[p].bytes);
  }
}

// A source chart whose UV map folds (both halves of the surface read the same texels): the
// projected UVs flip on one half, so reuse is rejected and the chart falls back to LSCM.
TEST(Retexture, SourceUvReuseRejectedWhereTheSourceChartFolds) {
  const Mesh source = foldedGrid(48);
  std::vector<std::uint32_t> ids;
  ASSERT_EQ(computeUvCharts(source, ids), 1u) << "one (folded) source chart";
  Mesh simplified = source;
  SimplifyOptions so;
  so.targetRatio = 0.3;
  so.ignoreSeams = true;
  simplifyMesh(simplified, so);
  RetextureOptions o;
  o.texelsPerMetre = medianTexelDensity(source);
  o.reuseSourceUv = true;
  const RetextureResult r = retexture(simplified, source, o);
  ASSERT_FALSE(r.diagnostics.hasErrors()) << r.diagnostics.summary();
  EXPECT_EQ(r.mesh.validate(), "");
  expectUvsInside(r.mesh);
  EXPECT_EQ(chartOverlaps(r.mesh), 0u);
  const FidelityResult fid = measureTextureFidelity(r.mesh, source, {100000, 7});
  ASSERT_FALSE(fid.diagnostics.hasErrors()) << fid.diagnostics.summary();
  std::printf("[reuse] folded source: %llu charts, %llu reused, %llu rejected, PSNR %.2f dB\n",
              (unsigned long long)r.stats.charts, (unsigned long long)r.stats.reusedCharts,
              (unsigned long long)r.stats.reuseRejected, fid.psnr);
  EXPECT_GE(r.stats.reuseRejected, 1u);
  EXPECT_EQ(r.stats.reusedCharts, 0u) << "the folded chart is not reused";
  EXPECT_EQ(r.stats.lscmCharts, r.stats.charts);
  EXPECT_GT(fid.psnr, 35) << "the LSCM fallback rebakes the surface";
}

// Source-UV reuse on one real ContextCapture tile (production5) at the default density: many
// charts reuse their source UVs, the atlas checks still hold, and the rebake scores within a
// tenth of a dB of LSCM's.
TEST(Retexture, RealTileSourceUvReuse) {
  const std::string prod = std::string(CITYLOD_DATA_DIR) + "/cc-osgb-production5";
  if (!std::filesystem::exists(prod + "/metadata.xml")) GTEST_SKIP() << "no " << prod;
  const IngestPlan plan = planOsgb(prod, IngestOptions{});
  const SourceRecord* src = nullptr;
  for (const auto& s : plan.sources)
    if (s.name == "Tile_+000_+013") src = &s;
  ASSERT_NE(src, nullptr);
  const IngestResult in = readOsgbTile(*src, plan, IngestOptions{});
  ASSERT_FALSE(in.diagnostics.hasErrors()) << in.diagnostics.summary();
  const Mesh& finer = in.mesh;
  Mesh simplified = finer;
  weldExact(simplified);
  SimplifyOptions so;
  so.targetRatio = 0.25;
  so.ignoreSeams = true;
  simplifyMesh(simplified, so);
  RetextureOptions off, on;
  off.reuseSourceUv = false;
  on.reuseSourceUv = true;
  auto t0 = std::chrono::steady_clock::now();
  const RetextureResult rOff = retexture(simplified, finer, off);
  const double tOff = seconds(t0);
  t0 = std::chrono::steady_clock::now();
  const RetextureResult rOn = retexture(simplified, finer, on);
  const double tOn = seconds(t0);
  ASSERT_FALSE(rOff.diagnostics.hasErrors()) << rOff.diagnostics.summary();
  ASSERT_FALSE(rOn.diagnostics.hasErrors()) << rOn.diagnostics.summary();
  EXPECT_EQ(rOn.mesh.validate(), "");
  expectUvsInside(rOn.mesh);
  EXPECT_EQ(chartOverlaps(rOn.mesh), 0u) << "charts never overlap with reuse on";
  EXPECT_GT(rOn.stats.reusedCharts, 0u);
  EXPECT_EQ(rOff.stats.reusedCharts, 0u);
  const FidelityOptions fo{100000, 3};
  const FidelityResult fOn = measureTextureFidelity(rOn.mesh, finer, fo), fOff = measureTextureFidelity(rOff.mesh, finer, fo);
  ASSERT_FALSE(fOn.diagnostics.hasErrors()) << fOn.diagnostics.summary();
  std::printf("[real] source-UV reuse: %llu/%llu charts reused (%llu of %zu faces, %llu rejected), %llu texels, PSNR %.2f dB, "
              "%.2f s; LSCM only: %llu charts, %llu texels, PSNR %.2f dB, %.2f s\n",
              (unsigned long long)rOn.stats.reusedCharts, (unsigned long long)rOn.stats.charts,
              (unsigned long long)rOn.stats.reusedFaces, simplified.triangleCount(), (unsigned long long)rOn.stats.reuseRejected,
              (unsigned long long)rOn.stats.texels, fOn.psnr, tOn, (unsigned long long)rOff.stats.charts,
              (unsigned long long)rOff.stats.texels, fOff.psnr, tOff);
  EXPECT_GT(fOn.psnr, fOff.psnr - 0.1);
}
