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

// ---- before/after picture of one border ----
namespace citylod::seams {
namespace {

using V3 = std::array<double, 3>;
V3 pos(const Mesh& m, std::uint32_t v) { return {m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]}; }
V3 cross(const V3& a, const V3& b) { return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]}; }
double dot3(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
V3 normalised(V3 v) {
  const double l = std::sqrt(dot3(v, v));
  if (l > 0)
    for (double& x : v) x /= l;
  return v;
}

// Per output pixel: which mesh (0/1, -1 none), its texture and the UV there.
struct Hit {
  int mesh = -1;
  std::uint32_t tex = 0;
  float u = 0, v = 0;
  double depth = -1e300;
};

void rasterise(const Mesh& m, int which, const V3& c, const V3& ex, const V3& ey, const V3& n, double scale, int S,
               std::vector<Hit>& hits) {
  for (std::size_t t = 0; t < m.triangleCount(); ++t) {
    std::array<double, 3> px{}, py{}, pz{};
    std::array<std::uint32_t, 3> vi{};
    for (int k = 0; k < 3; ++k) {
      vi[std::size_t(k)] = m.indices[3 * t + std::size_t(k)];
      V3 p = pos(m, vi[std::size_t(k)]);
      for (int i = 0; i < 3; ++i) p[std::size_t(i)] -= c[std::size_t(i)];
      px[std::size_t(k)] = dot3(p, ex) / scale + S / 2.0;
      py[std::size_t(k)] = S / 2.0 - dot3(p, ey) / scale;
      pz[std::size_t(k)] = dot3(p, n);
    }
    const double det = (px[1] - px[0]) * (py[2] - py[0]) - (px[2] - px[0]) * (py[1] - py[0]);
    if (std::abs(det) < 1e-12) continue;
    const int x0 = std::max(0, int(std::floor(std::min({px[0], px[1], px[2]})))), x1 = std::min(S - 1, int(std::ceil(std::max({px[0], px[1], px[2]}))));
    const int y0 = std::max(0, int(std::floor(std::min({py[0], py[1], py[2]})))), y1 = std::min(S - 1, int(std::ceil(std::max({py[0], py[1], py[2]}))));
    const std::uint32_t tex = m.faceTexture.size() == m.triangleCount() ? m.faceTexture[t] : 0;
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        const double cx = x + 0.5, cy = y + 0.5;
        const double b1 = ((cx - px[0]) * (py[2] - py[0]) - (px[2] - px[0]) * (cy - py[0])) / det;
        const double b2 = ((px[1] - px[0]) * (cy - py[0]) - (cx - px[0]) * (py[1] - py[0])) / det;
        const double b0 = 1 - b1 - b2;
        if (b0 < -1e-9 || b1 < -1e-9 || b2 < -1e-9) continue;
        const double z = b0 * pz[0] + b1 * pz[1] + b2 * pz[2];
        Hit& h = hits[std::size_t(y) * std::size_t(S) + std::size_t(x)];
        if (z <= h.depth) continue;
        h.depth = z, h.mesh = which, h.tex = tex;
        h.u = float(b0 * m.uvs[2 * vi[0]] + b1 * m.uvs[2 * vi[1]] + b2 * m.uvs[2 * vi[2]]);
        h.v = float(b0 * m.uvs[2 * vi[0] + 1] + b1 * m.uvs[2 * vi[1] + 1] + b2 * m.uvs[2 * vi[2] + 1]);
      }
  }
}

cv::Mat shade(const std::vector<Hit>& hits, int S, const std::array<const Mesh*, 2>& meshes) {
  std::array<std::vector<cv::Mat>, 2> images;
  for (int i = 0; i < 2; ++i)
    for (const Texture& t : meshes[std::size_t(i)]->textures) {
      cv::Mat img;
      try {
        img = cv::imdecode(cv::Mat(1, int(t.bytes.size()), CV_8U, const_cast<std::uint8_t*>(t.bytes.data())), cv::IMREAD_COLOR);
      } catch (const cv::Exception&) {
        img.release();
      }
      images[std::size_t(i)].push_back(img);
    }
  cv::Mat out(S, S, CV_8UC3, cv::Scalar(40, 40, 40));
  for (int y = 0; y < S; ++y)
    for (int x = 0; x < S; ++x) {
      const Hit& h = hits[std::size_t(y) * std::size_t(S) + std::size_t(x)];
      if (h.mesh < 0 || h.tex >= images[std::size_t(h.mesh)].size() || images[std::size_t(h.mesh)][h.tex].empty()) continue;
      const cv::Mat& img = images[std::size_t(h.mesh)][h.tex];
      const float fx = std::clamp(h.u * float(img.cols) - 0.5f, 0.f, float(img.cols - 1));
      const float fy = std::clamp(h.v * float(img.rows) - 0.5f, 0.f, float(img.rows - 1));
      cv::Mat px;
      cv::getRectSubPix(img, cv::Size(1, 1), cv::Point2f(fx, fy), px);
      out.at<cv::Vec3b>(y, x) = px.at<cv::Vec3b>(0, 0);
    }
  return out;
}

}  // namespace

PictureResult borderPicture(const TileSet& input, const PictureOptions& o, const SeamsOptions& metric) {
  PictureResult r;
  const std::uint32_t n = std::uint32_t(input.names.size());
  std::vector<Mesh> tiles;
  std::vector<Box3> bounds;
  for (std::uint32_t i = 0; i < n; ++i) bounds.push_back(input.read(i).bounds());
  // Balancing: all borders (its own sampling), the graph, then the field of the two tiles only.
  const auto links = colour::collectBorders(bounds, input.read, o.colour.border, metric.cacheTiles);
  const auto graph = colour::solveGraph(n, links, o.colour.graph);
  // The border: the named one, or the worst by the metric.
  const SeamReport before = measureSeams(input, nullptr, metric);
  std::uint32_t ia = n, ib = n;
  auto indexOf = [&](const std::string& name) {
    for (std::uint32_t i = 0; i < n; ++i)
      if (input.names[i] == name) return i;
    return n;
  };
  if (!o.a.empty()) {
    ia = indexOf(o.a), ib = indexOf(o.b);
  } else {
    const BorderStat* worst = nullptr;
    for (const auto& b : before.borders)
      if (!worst || b.mean * double(b.samples) > worst->mean * double(worst->samples)) worst = &b;
    if (worst) ia = indexOf(worst->a), ib = indexOf(worst->b);
  }
  if (ia >= n || ib >= n) {
    r.diagnostics.error("", o.a.empty() ? "no border between tiles" : "no tile named " + (indexOf(o.a) >= n ? o.a : o.b));
    return r;
  }
  r.a = input.names[ia], r.b = input.names[ib];
  for (const auto& b : before.borders)
    if ((b.a == r.a && b.b == r.b) || (b.a == r.b && b.b == r.a)) r.seamBefore = b.mean;
  const Mesh a0 = input.read(ia), b0 = input.read(ib);
  Mesh a1 = a0, b1 = b0;
  colour::balanceTile(a1, ia, graph, links, o.colour, &r.diagnostics);
  colour::balanceTile(b1, ib, graph, links, o.colour, &r.diagnostics);
  {
    const std::vector<Mesh> pair{a1, b1};
    const SeamReport after = measureSeams({{r.a, r.b}, [&](std::uint32_t i) { return pair[i]; }}, nullptr, metric);
    r.seamAfter = after.borders.empty() ? 0 : after.borders[0].mean;
  }
  // The border's points (metric sampling on the input) give the window's centre and extent.
  const colour::BorderSamples bs = colour::sampleBorder(a0, b0, metric.border.tolerance, metric.border);
  if (bs.samples.empty()) {
    r.diagnostics.error("", r.a + " and " + r.b + " share no border");
    return r;
  }
  std::vector<V3> pts;
  V3 c{0, 0, 0};
  for (const auto& s : bs.samples) {
    V3 p{0, 0, 0};
    for (int k = 0; k < 3; ++k) {
      const V3 v = pos(a0, a0.indices[3 * std::size_t(s.a.triangle) + std::size_t(k)]);
      for (int i = 0; i < 3; ++i) p[std::size_t(i)] += s.a.bary[std::size_t(k)] * v[std::size_t(i)];
    }
    pts.push_back(p);
    for (int i = 0; i < 3; ++i) c[std::size_t(i)] += p[std::size_t(i)] / double(bs.samples.size());
  }
  double len = 0;
  for (const V3& p : pts) len = std::max(len, std::sqrt(dot3({p[0] - c[0], p[1] - c[1], p[2] - c[2]}, {p[0] - c[0], p[1] - c[1], p[2] - c[2]})));
  const double radius = o.radius > 0 ? o.radius : std::max(len * 2 / 3, 1e-3);
  // Mean normal of both tiles' triangles within the window; the image x axis along the border.
  V3 nrm{0, 0, 0};
  for (const Mesh* m : {&a0, &b0})
    for (std::size_t t = 0; t < m->triangleCount(); ++t) {
      const V3 p0 = pos(*m, m->indices[3 * t]), p1 = pos(*m, m->indices[3 * t + 1]), p2 = pos(*m, m->indices[3 * t + 2]);
      const V3 d{p0[0] - c[0], p0[1] - c[1], p0[2] - c[2]};
      if (dot3(d, d) > 4 * radius * radius) continue;
      const V3 w = cross({p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]}, {p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]});
      for (int i = 0; i < 3; ++i) nrm[std::size_t(i)] += w[std::size_t(i)];
    }
  nrm = normalised(nrm);
  if (dot3(nrm, nrm) == 0) nrm = {0, 0, 1};
  // Border direction: principal axis of the border points (power iteration on their covariance).
  V3 dir{1, 0.3, 0.1};
  for (int it = 0; it < 30; ++it) {
    V3 next{0, 0, 0};
    for (const V3& p : pts) {
      const V3 d{p[0] - c[0], p[1] - c[1], p[2] - c[2]};
      const double k = dot3(d, dir);
      for (int i = 0; i < 3; ++i) next[std::size_t(i)] += k * d[std::size_t(i)];
    }
    if (dot3(next, next) == 0) break;
    dir = normalised(next);
  }
  const double along = dot3(dir, nrm);
  V3 ex{dir[0] - along * nrm[0], dir[1] - along * nrm[1], dir[2] - along * nrm[2]};
  ex = normalised(ex);
  if (dot3(ex, ex) == 0) ex = normalised(cross(nrm, {0.3, 1, 0.1}));
  const V3 ey = normalised(cross(nrm, ex));
  const int S = std::max(16, o.size);
  const double scale = 2 * radius / S;
  std::vector<Hit> hits(std::size_t(S) * std::size_t(S));
  rasterise(a0, 0, c, ex, ey, nrm, scale, S, hits);
  rasterise(b0, 1, c, ex, ey, nrm, scale, S, hits);
  const cv::Mat left = shade(hits, S, {&a0, &b0}), right = shade(hits, S, {&a1, &b1});
  cv::Mat both(S, 2 * S + 6, CV_8UC3, cv::Scalar(255, 255, 255));
  left.copyTo(both(cv::Rect(0, 0, S, S)));
  right.copyTo(both(cv::Rect(S + 6, 0, S, S)));
  if (!cv::imencode(".jpg", both, r.jpeg, {cv::IMWRITE_JPEG_QUALITY, o.jpegQuality}))
    r.diagnostics.error("", "JPEG encoding failed");
  return r;
}

}  // namespace citylod::seams
