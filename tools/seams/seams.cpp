// Seam report: CIEDE2000 across tile borders, and high-pass SSIM (Wang et al., "Image quality
// assessment: from error visibility to structural similarity", IEEE TIP 2004; Gaussian window
// 11x11, sigma 1.5) of each texture's L* detail against an original.
#include "tools/seams/seams.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "stages/colour/lab.h"
#include "stages/ingest/ingest.h"

namespace citylod::seams {
namespace {

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  const std::size_t k = std::min(v.size() - 1, std::size_t(std::ceil(q * double(v.size()))) - (q > 0 ? 1 : 0));
  std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(k), v.end());
  return v[k];
}

// Decoded texture as an L* float image; empty on failure.
cv::Mat decodeL(const Texture& t) {
  cv::Mat img;
  try {
    img = cv::imdecode(cv::Mat(1, int(t.bytes.size()), CV_8U, const_cast<std::uint8_t*>(t.bytes.data())), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception&) {
    return {};
  }
  if (img.empty() || img.depth() != CV_8U) return {};
  cv::Mat L(img.rows, img.cols, CV_32F);
  const int ch = img.channels();
  for (int y = 0; y < img.rows; ++y) {
    const std::uint8_t* p = img.ptr<std::uint8_t>(y);
    float* o = L.ptr<float>(y);
    for (int x = 0; x < img.cols; ++x) {
      const std::uint8_t* q = p + std::size_t(x) * std::size_t(ch);
      o[x] = ch < 3 ? colour::greyToL(q[0] / 255.f) : colour::srgbToLab(q[2] / 255.f, q[1] / 255.f, q[0] / 255.f)[0];
    }
  }
  return L;
}

}  // namespace

TileSet openTiles(const std::string& path, Diagnostics& diagnostics) {
  TileSet set;
  IngestOptions options;
  auto plan = std::make_shared<IngestPlan>(planInput(path, options));
  diagnostics.merge(plan->diagnostics);
  if (plan->diagnostics.hasErrors()) return set;
  for (const SourceRecord& s : plan->sources) set.names.push_back(s.name);
  set.read = [plan, options](std::uint32_t i) {
    IngestResult r = readTile(plan->sources[i], *plan, options);
    return std::move(r.mesh);
  };
  return set;
}

double highPassSsim(const Texture& original, const Texture& changed, double sigma, const Mesh* coverage,
                    std::uint32_t textureIndex) {
  const cv::Mat a = decodeL(original), b = decodeL(changed);
  if (a.empty() || b.empty() || a.size() != b.size()) return -1;
  cv::Mat ba, bb;
  cv::GaussianBlur(a, ba, cv::Size(0, 0), sigma);
  cv::GaussianBlur(b, bb, cv::Size(0, 0), sigma);
  const cv::Mat x = a - ba, y = b - bb;
  const double C1 = 1.0, C2 = 9.0;  // (0.01 * 100)^2, (0.03 * 100)^2: L* has a range of 100
  cv::Mat mx, my, sxx, syy, sxy;
  const cv::Size win(11, 11);
  cv::GaussianBlur(x, mx, win, 1.5);
  cv::GaussianBlur(y, my, win, 1.5);
  cv::GaussianBlur(x.mul(x), sxx, win, 1.5);
  cv::GaussianBlur(y.mul(y), syy, win, 1.5);
  cv::GaussianBlur(x.mul(y), sxy, win, 1.5);
  sxx -= mx.mul(mx);
  syy -= my.mul(my);
  sxy -= mx.mul(my);
  cv::Mat num = (2 * mx.mul(my) + C1).mul(2 * sxy + C2);
  cv::Mat den = (mx.mul(mx) + my.mul(my) + C1).mul(sxx + syy + C2);
  cv::Mat map;
  cv::divide(num, den, map);
  cv::Mat mask(a.size(), CV_8U, cv::Scalar(coverage ? 0 : 255));
  if (coverage && coverage->hasUvs()) {
    for (std::size_t t = 0; t < coverage->triangleCount(); ++t) {
      const std::uint32_t tex = coverage->faceTexture.size() == coverage->triangleCount() ? coverage->faceTexture[t] : 0;
      if (tex != textureIndex) continue;
      std::array<cv::Point, 3> pts;
      for (int k = 0; k < 3; ++k) {
        const std::size_t v = coverage->indices[3 * t + std::size_t(k)];
        pts[std::size_t(k)] = cv::Point(int(std::lround(coverage->uvs[2 * v] * float(a.cols) - 0.5f)),
                                        int(std::lround(coverage->uvs[2 * v + 1] * float(a.rows) - 0.5f)));
      }
      cv::fillConvexPoly(mask, pts.data(), 3, cv::Scalar(255));
    }
    if (cv::countNonZero(mask) == 0) mask.setTo(255);
  }
  return cv::mean(map, mask)[0];
}

SeamReport measureSeams(const TileSet& input, const TileSet* against, const SeamsOptions& options) {
  SeamReport rep;
  const std::uint32_t n = std::uint32_t(input.names.size());
  rep.tiles = n;
  std::vector<Box3> bounds(n);
  for (std::uint32_t i = 0; i < n; ++i) bounds[i] = input.read(i).bounds();
  const auto links = colour::collectBorders(bounds, input.read, options.border, options.cacheTiles);
  std::vector<double> all;
  for (const auto& l : links) {
    if (l.samples.samples.size() < options.minSamples) continue;
    std::vector<double> de;
    de.reserve(l.samples.samples.size());
    for (const auto& s : l.samples.samples) de.push_back(colour::ciede2000(s.labA, s.labB));
    BorderStat b;
    b.a = input.names[l.tileA];
    b.b = input.names[l.tileB];
    if (b.b < b.a) std::swap(b.a, b.b);
    b.samples = de.size();
    double sum = 0;
    for (double d : de) sum += d, b.max = std::max(b.max, d);
    b.mean = sum / double(de.size());
    b.p95 = percentile(de, 0.95);
    rep.max = std::max(rep.max, b.max);
    all.insert(all.end(), de.begin(), de.end());
    rep.borders.push_back(b);
  }
  std::sort(rep.borders.begin(), rep.borders.end(),
            [](const BorderStat& x, const BorderStat& y) { return std::tie(x.a, x.b) < std::tie(y.a, y.b); });
  rep.samples = all.size();
  if (!all.empty()) {
    double sum = 0;
    for (double d : all) sum += d;
    rep.mean = sum / double(all.size());
    rep.p95 = percentile(all, 0.95);
  }
  if (against) {
    std::map<std::string, std::uint32_t> byName;
    for (std::uint32_t i = 0; i < against->names.size(); ++i) byName[against->names[i]] = i;
    double sum = 0;
    std::size_t count = 0;
    rep.detailMin = 1;
    for (std::uint32_t i = 0; i < n; ++i) {
      auto it = byName.find(input.names[i]);
      if (it == byName.end()) {
        rep.diagnostics.warning(input.names[i], "no tile of this name in the original; detail not compared");
        continue;
      }
      const Mesh m = input.read(i), o = against->read(it->second);
      TileDetail d;
      d.name = input.names[i];
      double s = 0;
      for (std::uint32_t t = 0; t < std::min(m.textures.size(), o.textures.size()); ++t) {
        const double v = highPassSsim(o.textures[t], m.textures[t], options.highPassSigma, &o, t);
        if (v < -0.5) continue;
        s += v;
        ++d.textures;
      }
      if (d.textures == 0) {
        rep.diagnostics.warning(d.name, "textures differ in count or size from the original; detail not compared");
        continue;
      }
      d.ssim = s / double(d.textures);
      sum += d.ssim;
      ++count;
      rep.detailMin = std::min(rep.detailMin, d.ssim);
      rep.detail.push_back(d);
    }
    rep.detailMean = count ? sum / double(count) : 1;
  }
  return rep;
}

nlohmann::json SeamReport::toJson(std::size_t worstBorders) const {
  nlohmann::json j;
  j["tiles"] = tiles;
  j["borders"] = borders.size();
  j["samples"] = samples;
  j["deltaE2000"] = {{"mean", mean}, {"p95", p95}, {"max", max}};
  std::vector<BorderStat> worst = borders;
  std::stable_sort(worst.begin(), worst.end(), [](const BorderStat& x, const BorderStat& y) { return x.mean > y.mean; });
  worst.resize(std::min(worst.size(), worstBorders));
  j["worstBorders"] = nlohmann::json::array();
  for (const auto& b : worst)
    j["worstBorders"].push_back({{"a", b.a}, {"b", b.b}, {"samples", b.samples}, {"mean", b.mean}, {"p95", b.p95}, {"max", b.max}});
  j["perBorder"] = nlohmann::json::array();
  for (const auto& b : borders)
    j["perBorder"].push_back({{"a", b.a}, {"b", b.b}, {"samples", b.samples}, {"mean", b.mean}, {"p95", b.p95}});
  if (!detail.empty()) {
    j["highPassSsim"] = {{"mean", detailMean}, {"min", detailMin}, {"tiles", detail.size()}};
    j["perTileSsim"] = nlohmann::json::object();
    for (const auto& d : detail) j["perTileSsim"][d.name] = d.ssim;
  }
  j["diagnostics"] = nlohmann::json::array();
  for (const auto& d : diagnostics.items)
    j["diagnostics"].push_back({{"severity", severityName(d.severity)}, {"file", d.file}, {"message", d.message}});
  return j;
}

std::string SeamReport::toText(std::size_t worstBorders) const {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(2);
  s << "tiles " << tiles << ", borders " << borders.size() << ", samples " << samples << "\n";
  s << "seam CIEDE2000: mean " << mean << ", p95 " << p95 << ", max " << max << "\n";
  std::vector<BorderStat> worst = borders;
  std::stable_sort(worst.begin(), worst.end(), [](const BorderStat& x, const BorderStat& y) { return x.mean > y.mean; });
  worst.resize(std::min(worst.size(), worstBorders));
  if (!worst.empty()) s << "worst borders (mean / p95, samples):\n";
  for (const auto& b : worst) s << "  " << b.a << " | " << b.b << ": " << b.mean << " / " << b.p95 << " (" << b.samples << ")\n";
  if (!detail.empty()) {
    s.precision(4);
    s << "interior detail (high-pass SSIM vs original): mean " << detailMean << ", min " << detailMin << " over "
      << detail.size() << " tiles\n";
  }
  for (const auto& d : diagnostics.items) s << severityName(d.severity) << ": " << d.file << ": " << d.message << "\n";
  return s.str();
}

SeamsResult runSeams(const std::string& input, const std::string& against, const SeamsOptions& options) {
  SeamsResult r;
  Diagnostics diag;
  TileSet in = openTiles(input, diag);
  TileSet orig;
  if (!against.empty()) orig = openTiles(against, diag);
  if (diag.hasErrors()) {
    r.exitCode = 1;
    r.text = diag.summary();
    r.json = {{"error", diag.summary()}};
    return r;
  }
  SeamReport rep = measureSeams(in, against.empty() ? nullptr : &orig, options);
  rep.diagnostics.merge(diag);
  r.json = rep.toJson(options.worstBorders);
  r.text = rep.toText(options.worstBorders);
  return r;
}

}  // namespace citylod::seams
