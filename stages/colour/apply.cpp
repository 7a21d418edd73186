// Apply: rewrite a tile's textures with its correction. Each texture is rasterised in UV space
// (texel centres inside a triangle get the barycentric blend of its vertex offsets); texels no
// triangle covers take the offset of the nearest covered texel (OpenCV distance transform with
// pixel labels), so the bilinear filter and mipmaps never pull in an uncorrected gutter.
#include <tbb/parallel_for.h>

#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

#include <algorithm>
#include <cmath>
#include <csetjmp>
#include <cstdio>  // before jpeglib.h (FILE)
#include <cstdlib>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <jpeglib.h>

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

// Border band solve: per-texel offsets near the border samples such that the bilinear read of the
// corrected texture at every sample point carries exactly the sample's target (the half difference
// to the other side), least squares with a membrane term between 4-neighbour texels of the band and
// texels outside it held at 0, so the correction fades out over `band` texels. A deconvolution,
// where the splats above are a blur: texel-scale differences between the two tiles' source images
// are matched at the border instead of averaged away. `off` holds the rasterised field already; the
// data term fits what it still lacks at each sample (read bilinearly, as the sampler does).
void solveBand(const Mesh& mesh, std::uint32_t tex, const TileCorrection& corr, const ApplyOptions& options,
               const cv::Mat& triId, cv::Mat& off) {
  const int W = off.cols, H = off.rows;
  const bool charts = mesh.faceChart.size() == mesh.triangleCount();
  auto chartOf = [&](int x, int y) -> std::int64_t {
    if (!charts) return 0;
    const int t = triId.at<int>(y, x);
    return t < 0 ? -1 : std::int64_t(mesh.faceChart[std::size_t(t)]);
  };
  struct Row {
    std::array<int, 4> texel;  // y * W + x
    std::array<float, 4> w;
    Lab r;
  };
  std::vector<Row> rows;
  cv::Mat idx(H, W, CV_32S, cv::Scalar(-1));
  std::vector<int> texels;  // unknowns, y * W + x
  auto addUnknown = [&](int x, int y) {
    int& i = idx.at<int>(y, x);
    if (i < 0) i = int(texels.size()), texels.push_back(y * W + x);
  };
  for (const Splat& sp : corr.splats) {
    if (sp.at.triangle >= mesh.triangleCount() || detail::faceTex(mesh, sp.at.triangle) != tex) continue;
    double u = 0, v = 0;
    Lab fit{0, 0, 0};
    for (std::size_t k = 0; k < 3; ++k) {
      const std::size_t vi = mesh.indices[3 * std::size_t(sp.at.triangle) + k];
      u += sp.at.bary[k] * mesh.uvs[2 * vi];
      v += sp.at.bary[k] * mesh.uvs[2 * vi + 1];
      if (vi < corr.vertexOffset.size())
        for (std::size_t c = 0; c < 3; ++c) fit[c] += sp.at.bary[k] * corr.vertexOffset[vi][c];
    }
    const double x = std::clamp(u * W - 0.5, 0.0, double(W - 1)), y = std::clamp(v * H - 0.5, 0.0, double(H - 1));
    const int x0 = int(x), y0 = int(y), x1 = std::min(x0 + 1, W - 1), y1 = std::min(y0 + 1, H - 1);
    const float fx = float(x - x0), fy = float(y - y0);
    Row r;
    r.texel = {y0 * W + x0, y0 * W + x1, y1 * W + x0, y1 * W + x1};
    r.w = {(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy};
    for (std::size_t c = 0; c < 3; ++c) {
      // The target (field fit + residual) minus what the rasterised field already puts there.
      float have = 0;
      for (std::size_t k = 0; k < 4; ++k) have += r.w[k] * off.ptr<float>(r.texel[k] / W)[3 * (r.texel[k] % W) + int(c)];
      r.r[c] = fit[c] + sp.residual[c] - have;
    }
    rows.push_back(r);
  }
  if (rows.empty()) return;
  for (const Row& r : rows)
    for (int t : r.texel) addUnknown(t % W, t / W);
  // Grow the band by `band` texels (4-neighbours within the same chart) for the fade-out.
  const int band = std::max(0, options.bandTexels);
  std::size_t begin = 0;
  for (int ring = 0; ring < band; ++ring) {
    const std::size_t end = texels.size();
    for (std::size_t i = begin; i < end; ++i) {
      const int x = texels[i] % W, y = texels[i] / W;
      const std::int64_t ch = chartOf(x, y);
      const int nx[4] = {x - 1, x + 1, x, x}, ny[4] = {y, y, y - 1, y + 1};
      for (int k = 0; k < 4; ++k)
        if (nx[k] >= 0 && nx[k] < W && ny[k] >= 0 && ny[k] < H && (ch < 0 || chartOf(nx[k], ny[k]) == ch ||
                                                                  chartOf(nx[k], ny[k]) < 0))
          addUnknown(nx[k], ny[k]);
    }
    begin = end;
  }
  const auto n = Eigen::Index(texels.size());
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(texels.size() * 5 + rows.size() * 16);
  const double ws = 1.0, eps = options.bandScreening, wd = options.bandDataWeight;
  for (std::size_t i = 0; i < texels.size(); ++i) {
    const int x = texels[i] % W, y = texels[i] / W;
    const std::int64_t ch = chartOf(x, y);
    double diag = eps;
    const int nx[4] = {x - 1, x + 1, x, x}, ny[4] = {y, y, y - 1, y + 1};
    for (int k = 0; k < 4; ++k) {
      if (nx[k] < 0 || nx[k] >= W || ny[k] < 0 || ny[k] >= H) continue;
      const std::int64_t nc = chartOf(nx[k], ny[k]);
      if (ch >= 0 && nc >= 0 && nc != ch) continue;  // another chart: not a neighbour on the surface
      diag += ws;  // a neighbour outside the band is held at 0: the fade-out
      const int j = idx.at<int>(ny[k], nx[k]);
      if (j >= 0) trip.emplace_back(Eigen::Index(i), j, -ws);
    }
    trip.emplace_back(Eigen::Index(i), Eigen::Index(i), diag);
  }
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(n, 3);
  for (const Row& r : rows)
    for (std::size_t a = 0; a < 4; ++a) {
      const int ia = idx.at<int>(r.texel[a] / W, r.texel[a] % W);
      for (std::size_t b = 0; b < 4; ++b)
        trip.emplace_back(ia, idx.at<int>(r.texel[b] / W, r.texel[b] % W), wd * r.w[a] * r.w[b]);
      for (std::size_t c = 0; c < 3; ++c) rhs(ia, Eigen::Index(c)) += wd * r.w[a] * r.r[c];
    }
  Eigen::SparseMatrix<double> A(n, n);
  A.setFromTriplets(trip.begin(), trip.end());
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> solver(A);
  if (solver.info() != Eigen::Success) return;
  const Eigen::MatrixXd f = solver.solve(rhs);
  for (std::size_t i = 0; i < texels.size(); ++i) {
    float* o = off.ptr<float>(texels[i] / W) + 3 * (texels[i] % W);
    for (std::size_t c = 0; c < 3; ++c) o[c] += float(f(Eigen::Index(i), Eigen::Index(c)));
  }
}

// JPEG encoding through libjpeg(-turbo) with a chosen chroma sampling (OpenCV 4.6's imencode
// always subsamples chroma 2x2). 8-bit grey, BGR or BGRA (alpha dropped, as imencode does).
struct JpegError {
  jpeg_error_mgr mgr;
  std::jmp_buf jump;
};
bool encodeJpeg(const cv::Mat& in, int quality, bool chroma444, std::vector<std::uint8_t>& out) {
  cv::Mat img = in;
  if (img.channels() == 4) cv::cvtColor(in, img, cv::COLOR_BGRA2BGR);
  if (img.depth() != CV_8U || (img.channels() != 1 && img.channels() != 3)) return false;
  jpeg_compress_struct cinfo{};
  JpegError err{};
  cinfo.err = jpeg_std_error(&err.mgr);
  err.mgr.error_exit = [](j_common_ptr c) { std::longjmp(reinterpret_cast<JpegError*>(c->err)->jump, 1); };
  unsigned char* buffer = nullptr;
  unsigned long size = 0;
  if (setjmp(err.jump)) {
    jpeg_destroy_compress(&cinfo);
    std::free(buffer);
    return false;
  }
  jpeg_create_compress(&cinfo);
  jpeg_mem_dest(&cinfo, &buffer, &size);
  cinfo.image_width = JDIMENSION(img.cols);
  cinfo.image_height = JDIMENSION(img.rows);
  cinfo.input_components = img.channels();
  cinfo.in_color_space = img.channels() == 1 ? JCS_GRAYSCALE : JCS_EXT_BGR;
  jpeg_set_defaults(&cinfo);
  jpeg_set_quality(&cinfo, quality, TRUE);
  if (chroma444 && img.channels() == 3)
    for (int c = 0; c < 3; ++c) cinfo.comp_info[c].h_samp_factor = cinfo.comp_info[c].v_samp_factor = 1;
  jpeg_start_compress(&cinfo, TRUE);
  while (cinfo.next_scanline < cinfo.image_height) {
    JSAMPROW row = const_cast<JSAMPROW>(img.ptr<std::uint8_t>(int(cinfo.next_scanline)));
    jpeg_write_scanlines(&cinfo, &row, 1);
  }
  jpeg_finish_compress(&cinfo);
  jpeg_destroy_compress(&cinfo);
  out.assign(buffer, buffer + size);
  std::free(buffer);
  return true;
}

}  // namespace

Diagnostics applyCorrection(Mesh& mesh, const TileCorrection& corr, const ApplyOptions& options) {
  Diagnostics diag;
  if (corr.identity() || !mesh.hasUvs()) return diag;
  std::vector<Lab> vo = corr.vertexOffset;
  vo.resize(mesh.vertexCount(), Lab{0, 0, 0});
  // sRGB byte -> linear-free LUT of L* for grey, used for the grey fast path.
  // Part 1 of the low-frequency correction (per sRGB channel, GainOffset::applyRgb) as LUTs.
  const GainOffset& g = corr.lowFrequency;
  std::array<std::array<float, 256>, 3> rgbLut{};
  for (std::size_t c = 0; c < 3; ++c)
    for (int i = 0; i < 256; ++i) rgbLut[c][std::size_t(i)] = g.applyRgb(c, float(i) / 255.f);
  std::array<float, 256> greyL{};
  for (int i = 0; i < 256; ++i) greyL[std::size_t(i)] = greyToL(rgbLut[1][std::size_t(i)]);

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
    if (options.bandTexels >= 0) solveBand(mesh, tex, corr, options, triId, off);
    else splat(mesh, tex, corr.splats, options.splatSigma, triId, off);
    tbb::parallel_for(0, H, [&](int y) {
      std::uint8_t* row = img.ptr<std::uint8_t>(y);
      const float* o = off.ptr<float>(y);
      for (int x = 0; x < W; ++x) {
        std::uint8_t* px = row + std::size_t(x) * std::size_t(ch);
        if (ch == 1) {
          const float L = float(g.gain[0] * (greyL[px[0]] - 50.0) + 50.0 + g.offset[0]) + o[3 * x];
          px[0] = std::uint8_t(std::lround(lToGrey(L) * 255.f));
        } else {
          Lab lab = srgbToLab(rgbLut[0][px[2]], rgbLut[1][px[1]], rgbLut[2][px[0]]);
          for (std::size_t c = 0; c < 3; ++c) lab[c] = float(g.gain[c] * (lab[c] - (c ? 0.0 : 50.0)) + (c ? 0.0 : 50.0) + g.offset[c]);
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
                   : options.jpegChroma444 ? encodeJpeg(img, options.jpegQuality, true, bytes)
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
