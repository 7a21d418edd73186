// Apply: rewrite a tile's textures with its correction. Each texture is rasterised in UV space
// (texel centres inside a triangle get the barycentric blend of its vertex offsets); texels no
// triangle covers take the offset of the nearest covered texel (OpenCV distance transform with
// pixel labels), so the bilinear filter and mipmaps never pull in an uncorrected gutter.
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "stages/colour/colour.h"
#include "stages/colour/internal.h"
#include "stages/colour/lab.h"

namespace citylod::colour {
namespace {

// Offsets per texel (3 floats) and whether a triangle covers it.
void rasterise(const Mesh& mesh, std::uint32_t tex, const std::vector<Lab>& vo, cv::Mat& off, cv::Mat& uncovered,
               cv::Mat& triId) {
  const int W = off.cols, H = off.rows;
  for (std::size_t t = 0; t < mesh.triangleCount(); ++t) {
    if (detail::faceTex(mesh, t) != tex) continue;
    std::array<double, 3> x{}, y{};
    std::array<std::uint32_t, 3> v{};
    for (int k = 0; k < 3; ++k) {
      v[std::size_t(k)] = mesh.indices[3 * t + std::size_t(k)];
      x[std::size_t(k)] = double(mesh.uvs[2 * std::size_t(v[std::size_t(k)])]) * W;
      y[std::size_t(k)] = double(mesh.uvs[2 * std::size_t(v[std::size_t(k)]) + 1]) * H;
    }
    const double det = (x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0]);
    if (std::abs(det) < 1e-12) continue;
    const int x0 = std::max(0, int(std::floor(std::min({x[0], x[1], x[2]}) - 0.5)));
    const int x1 = std::min(W - 1, int(std::ceil(std::max({x[0], x[1], x[2]}) - 0.5)));
    const int y0 = std::max(0, int(std::floor(std::min({y[0], y[1], y[2]}) - 0.5)));
    const int y1 = std::min(H - 1, int(std::ceil(std::max({y[0], y[1], y[2]}) - 0.5)));
    for (int py = y0; py <= y1; ++py)
      for (int px = x0; px <= x1; ++px) {
        const double cx = px + 0.5, cy = py + 0.5;
        const double b1 = ((cx - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (cy - y[0])) / det;
        const double b2 = ((x[1] - x[0]) * (cy - y[0]) - (cx - x[0]) * (y[1] - y[0])) / det;
        const double b0 = 1 - b1 - b2;
        constexpr double eps = -1e-9;
        if (b0 < eps || b1 < eps || b2 < eps) continue;
        float* o = off.ptr<float>(py) + 3 * px;
        for (std::size_t c = 0; c < 3; ++c)
          o[c] = float(b0 * vo[v[0]][c] + b1 * vo[v[1]][c] + b2 * vo[v[2]][c]);
        uncovered.at<std::uint8_t>(py, px) = 0;
        triId.at<int>(py, px) = int(t);
      }
  }
}

// Normalised convolution of the border residuals (Knutsson & Westin 1993): r = sum w r_i / sum w,
// faded by min(1, sum w) so it vanishes a few sigma away from the border.
void splat(const Mesh& mesh, std::uint32_t tex, const std::vector<Splat>& splats, double sigma, const cv::Mat& triId,
           cv::Mat& off) {
  if (splats.empty() || sigma <= 0) return;
  const int W = off.cols, H = off.rows;
  cv::Mat acc(H, W, CV_32FC3, cv::Scalar(0, 0, 0)), wsum(H, W, CV_32F, cv::Scalar(0));
  const int R = int(std::ceil(3 * sigma));
  const bool charts = mesh.faceChart.size() == mesh.triangleCount();
  bool any = false;
  for (const Splat& sp : splats) {
    if (sp.at.triangle >= mesh.triangleCount() || detail::faceTex(mesh, sp.at.triangle) != tex) continue;
    double u = 0, v = 0;
    for (std::size_t k = 0; k < 3; ++k) {
      const std::size_t vi = mesh.indices[3 * std::size_t(sp.at.triangle) + k];
      u += sp.at.bary[k] * mesh.uvs[2 * vi];
      v += sp.at.bary[k] * mesh.uvs[2 * vi + 1];
    }
    const double cx = u * W - 0.5, cy = v * H - 0.5;
    const int x0 = std::max(0, int(std::floor(cx)) - R), x1 = std::min(W - 1, int(std::ceil(cx)) + R);
    const int y0 = std::max(0, int(std::floor(cy)) - R), y1 = std::min(H - 1, int(std::ceil(cy)) + R);
    const std::uint32_t chart = charts ? mesh.faceChart[sp.at.triangle] : 0;
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        if (charts) {
          const int t = triId.at<int>(y, x);
          if (t >= 0 && mesh.faceChart[std::size_t(t)] != chart) continue;
        }
        const double d2 = (x - cx) * (x - cx) + (y - cy) * (y - cy);
        const float w = float(std::exp(-0.5 * d2 / (sigma * sigma)));
        if (w < 1e-4f) continue;
        cv::Vec3f& a = acc.at<cv::Vec3f>(y, x);
        for (int c = 0; c < 3; ++c) a[c] += w * sp.residual[std::size_t(c)];
        wsum.at<float>(y, x) += w;
        any = true;
      }
  }
  if (!any) return;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const float w = wsum.at<float>(y, x);
      if (w <= 0) continue;
      const float fade = std::min(1.f, w);
      const cv::Vec3f a = acc.at<cv::Vec3f>(y, x);
      cv::Vec3f& o = off.at<cv::Vec3f>(y, x);
      for (int c = 0; c < 3; ++c) o[c] += fade * a[c] / w;
    }
}

}  // namespace

Diagnostics applyCorrection(Mesh& mesh, const TileCorrection& corr, const ApplyOptions& options) {
  Diagnostics diag;
  if (corr.identity() || !mesh.hasUvs()) return diag;
  std::vector<Lab> vo = corr.vertexOffset;
  vo.resize(mesh.vertexCount(), Lab{0, 0, 0});
  // sRGB byte -> linear-free LUT of L* for grey, used for the grey fast path.
  std::array<float, 256> greyL{};
  for (int i = 0; i < 256; ++i) greyL[std::size_t(i)] = greyToL(float(i) / 255.f);

  for (std::uint32_t tex = 0; tex < mesh.textures.size(); ++tex) {
    Texture& t = mesh.textures[tex];
    cv::Mat img;
    try {
      img = cv::imdecode(cv::Mat(1, int(t.bytes.size()), CV_8U, t.bytes.data()), cv::IMREAD_UNCHANGED);
    } catch (const cv::Exception&) {
      img.release();
    }
    if (img.empty() || img.depth() != CV_8U || (img.channels() != 1 && img.channels() != 3 && img.channels() != 4)) {
      diag.warning("", "texture " + std::to_string(tex) + " not corrected: cannot decode it as 8-bit grey/RGB(A)");
      continue;
    }
    const int W = img.cols, H = img.rows, ch = img.channels();
    cv::Mat off(H, W, CV_32FC3, cv::Scalar(0, 0, 0));
    cv::Mat uncovered(H, W, CV_8U, cv::Scalar(255));
    cv::Mat triId(H, W, CV_32S, cv::Scalar(-1));
    rasterise(mesh, tex, vo, off, uncovered, triId);
    if (cv::countNonZero(uncovered) == W * H) off.setTo(cv::Scalar(0, 0, 0));
    else if (cv::countNonZero(uncovered) > 0) {
      cv::Mat dist, labels;
      cv::distanceTransform(uncovered, dist, labels, cv::DIST_L2, cv::DIST_MASK_5, cv::DIST_LABEL_PIXEL);
      // Labels number the zero (covered) pixels in scan order, starting at 1.
      std::vector<cv::Vec3f> byLabel(1);
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x)
          if (!uncovered.at<std::uint8_t>(y, x)) byLabel.push_back(off.at<cv::Vec3f>(y, x));
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x)
          if (uncovered.at<std::uint8_t>(y, x)) {
            const int l = labels.at<int>(y, x);
            if (l > 0 && std::size_t(l) < byLabel.size()) off.at<cv::Vec3f>(y, x) = byLabel[std::size_t(l)];
          }
    }
    splat(mesh, tex, corr.splats, options.splatSigma, triId, off);
    const GainOffset& g = corr.lowFrequency;
    tbb::parallel_for(0, H, [&](int y) {
      std::uint8_t* row = img.ptr<std::uint8_t>(y);
      const float* o = off.ptr<float>(y);
      for (int x = 0; x < W; ++x) {
        std::uint8_t* px = row + std::size_t(x) * std::size_t(ch);
        if (ch == 1) {
          const float L = float(g.gain[0] * (greyL[px[0]] - 50.0) + 50.0 + g.offset[0]) + o[3 * x];
          px[0] = std::uint8_t(std::lround(lToGrey(L) * 255.f));
        } else {
          Lab lab = g.apply(srgbToLab(px[2] / 255.f, px[1] / 255.f, px[0] / 255.f));
          for (std::size_t c = 0; c < 3; ++c) lab[c] += o[3 * x + int(c)];
          const auto rgb = labToSrgb(lab);
          px[0] = std::uint8_t(std::lround(rgb[2] * 255.f));
          px[1] = std::uint8_t(std::lround(rgb[1] * 255.f));
          px[2] = std::uint8_t(std::lround(rgb[0] * 255.f));
        }
      }
    });
    std::vector<std::uint8_t> bytes;
    const bool png = t.format == ImageFormat::Png;
    try {
      const bool ok = png ? cv::imencode(".png", img, bytes)
                          : cv::imencode(".jpg", img, bytes, {cv::IMWRITE_JPEG_QUALITY, options.jpegQuality});
      if (!ok) throw cv::Exception();
    } catch (const cv::Exception&) {
      diag.error("", "texture " + std::to_string(tex) + ": re-encoding failed");
      continue;
    }
    t.bytes = std::move(bytes);
    t.format = png ? ImageFormat::Png : ImageFormat::Jpeg;
    t.width = std::uint32_t(W);
    t.height = std::uint32_t(H);
    t.channels = std::uint8_t(ch);
  }
  return diag;
}

}  // namespace citylod::colour
