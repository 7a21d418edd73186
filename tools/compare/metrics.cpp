// PSNR and masked SSIM; see metrics.h. SSIM: Wang, Bovik, Sheikh, Simoncelli, "Image Quality
// Assessment: From Error Visibility to Structural Similarity", IEEE TIP 13(4), 2004 (the Gaussian
// 11x11, sigma 1.5 window and the constants K1 = 0.01, K2 = 0.03 of its reference code).
#include "tools/compare/metrics.h"

#include <cassert>
#include <cmath>
#include <limits>

#include <opencv2/imgproc.hpp>

namespace citylod::compare {

void PairStats::add(const PairStats& o) {
  refCovered += o.refCovered;
  candCovered += o.candCovered;
  bothCovered += o.bothCovered;
  squaredError += o.squaredError;
  ssimSum += o.ssimSum;
  ssimPixels += o.ssimPixels;
}

double PairStats::psnr() const {
  if (bothCovered == 0) return std::numeric_limits<double>::quiet_NaN();
  const double mse = squaredError / (3.0 * double(bothCovered));
  if (mse == 0) return std::numeric_limits<double>::infinity();
  return 10.0 * std::log10(255.0 * 255.0 / mse);
}

double PairStats::ssim() const {
  return ssimPixels ? ssimSum / double(ssimPixels) : std::numeric_limits<double>::quiet_NaN();
}

double PairStats::coverage() const { return refCovered ? double(bothCovered) / double(refCovered) : 1.0; }

double PairStats::extra() const {
  return refCovered ? double(candCovered - bothCovered) / double(refCovered) : (candCovered ? 1.0 : 0.0);
}

PairStats scorePair(const Render& ref, const Render& cand) {
  assert(ref.width == cand.width && ref.height == cand.height);
  PairStats s;
  const int w = ref.width, h = ref.height;
  cv::Mat m(h, w, CV_64F), x(h, w, CV_64F), y(h, w, CV_64F);
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) {
      const std::size_t p = std::size_t(r) * std::size_t(w) + std::size_t(c);
      const bool a = ref.covered[p] != 0, b = cand.covered[p] != 0;
      s.refCovered += a;
      s.candCovered += b;
      const std::uint8_t* pa = &ref.rgb[3 * p];
      const std::uint8_t* pb = &cand.rgb[3 * p];
      double ya = 0, yb = 0;
      if (a && b) {
        ++s.bothCovered;
        for (int k = 0; k < 3; ++k) {
          const double d = double(pa[k]) - double(pb[k]);
          s.squaredError += d * d;
        }
        ya = 0.299 * pa[0] + 0.587 * pa[1] + 0.114 * pa[2];
        yb = 0.299 * pb[0] + 0.587 * pb[1] + 0.114 * pb[2];
      }
      m.at<double>(r, c) = (a && b) ? 1.0 : 0.0;
      x.at<double>(r, c) = ya;
      y.at<double>(r, c) = yb;
    }
  if (s.bothCovered == 0) return s;
  const cv::Size win(11, 11);
  const double sigma = 1.5;
  const auto blur = [&](const cv::Mat& in) {
    cv::Mat o;
    cv::GaussianBlur(in, o, win, sigma, sigma, cv::BORDER_CONSTANT);
    return o;
  };
  // x and y are already zero outside the mask, so blur(x) = sum of weight * mask * x.
  const cv::Mat wm = blur(m), wx = blur(x), wy = blur(y), wxx = blur(x.mul(x)), wyy = blur(y.mul(y)), wxy = blur(x.mul(y));
  // Weight of a full window at an interior pixel (the Gaussian kernel sums to 1).
  const double c1 = (0.01 * 255) * (0.01 * 255), c2 = (0.03 * 255) * (0.03 * 255);
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) {
      if (m.at<double>(r, c) == 0) continue;
      const double W = wm.at<double>(r, c);
      if (W < 0.5) continue;
      const double mx = wx.at<double>(r, c) / W, my = wy.at<double>(r, c) / W;
      const double vx = std::max(0.0, wxx.at<double>(r, c) / W - mx * mx);
      const double vy = std::max(0.0, wyy.at<double>(r, c) / W - my * my);
      const double cxy = wxy.at<double>(r, c) / W - mx * my;
      const double ssim = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2));
      s.ssimSum += ssim;
      ++s.ssimPixels;
    }
  return s;
}

}  // namespace citylod::compare
