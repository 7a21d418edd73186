// Border sampling: pairs of coinciding surface points on two tiles and the colour each tile's own
// texture shows there. Candidates on a are points along its boundary edges (tiles that share border
// vertices, as in the JPL landform set) and the centroids of its triangles near b (tiles that
// overlap by a strip, as in ContextCapture); each is kept when the closest point on b (uniform
// grid, point-triangle distance after Ericson, "Real-Time Collision Detection" 5.1.5) lies within
// the tolerance. Done from both sides, so the finer side of a border sets the density.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <unordered_map>

#include "stages/colour/colour.h"
#include "stages/colour/internal.h"
#include "stages/colour/lab.h"

namespace citylod::colour {

using V3 = std::array<double, 3>;
namespace {

V3 sub(const V3& a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

// Closest point on triangle abc to p, as barycentric weights.
std::array<double, 3> closestOnTriangle(const V3& p, const V3& a, const V3& b, const V3& c) {
  const V3 ab = sub(b, a), ac = sub(c, a), ap = sub(p, a);
  const double d1 = dot(ab, ap), d2 = dot(ac, ap);
  if (d1 <= 0 && d2 <= 0) return {1, 0, 0};
  const V3 bp = sub(p, b);
  const double d3 = dot(ab, bp), d4 = dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return {0, 1, 0};
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double v = d1 / (d1 - d3);
    return {1 - v, v, 0};
  }
  const V3 cp = sub(p, c);
  const double d5 = dot(ab, cp), d6 = dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return {0, 0, 1};
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double w = d2 / (d2 - d6);
    return {1 - w, 0, w};
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return {0, 1 - w, w};
  }
  const double denom = 1.0 / (va + vb + vc);
  const double v = vb * denom, w = vc * denom;
  return {1 - v - w, v, w};
}

}  // namespace

namespace detail {
std::vector<std::uint32_t> weldExact(const Mesh& mesh, std::uint32_t& count) {
  struct Key {
    std::uint64_t x, y, z;
    bool operator<(const Key& o) const { return std::tie(x, y, z) < std::tie(o.x, o.y, o.z); }
  };
  std::map<Key, std::uint32_t> ids;
  std::vector<std::uint32_t> out(mesh.vertexCount());
  count = 0;
  for (std::size_t v = 0; v < out.size(); ++v) {
    Key k{};
    std::memcpy(&k.x, &mesh.positions[3 * v], 8);
    std::memcpy(&k.y, &mesh.positions[3 * v + 1], 8);
    std::memcpy(&k.z, &mesh.positions[3 * v + 2], 8);
    auto [it, inserted] = ids.emplace(k, count);
    if (inserted) ++count;
    out[v] = it->second;
  }
  return out;
}
}  // namespace detail

struct TileSampler::Impl {
  const Mesh* mesh = nullptr;
  Diagnostics diagnostics;
  std::vector<cv::Mat> images;  // decoded 8-bit, 1 or 3 channels (BGR); empty when unreadable
  Box3 box;
  double cell = 1;
  std::array<int, 3> dims{1, 1, 1};
  std::vector<std::uint32_t> cellStart, cellTris;  // CSR: triangles per grid cell
  std::vector<std::uint8_t> boundaryMask;

  std::array<int, 3> cellOf(const V3& p) const {
    std::array<int, 3> c{};
    for (int i = 0; i < 3; ++i)
      c[i] = std::clamp(int(std::floor((p[i] - box.min[i]) / cell)), 0, dims[i] - 1);
    return c;
  }
  std::size_t cellIndex(int x, int y, int z) const {
    return (std::size_t(z) * std::size_t(dims[1]) + std::size_t(y)) * std::size_t(dims[0]) + std::size_t(x);
  }
};

TileSampler::TileSampler(const Mesh& mesh) : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.mesh = &mesh;
  m.images.resize(mesh.textures.size());
  for (std::size_t i = 0; i < mesh.textures.size(); ++i) {
    const Texture& t = mesh.textures[i];
    try {
      cv::Mat img = cv::imdecode(cv::Mat(1, int(t.bytes.size()), CV_8U, const_cast<std::uint8_t*>(t.bytes.data())),
                                 cv::IMREAD_UNCHANGED);
      if (img.empty()) throw std::runtime_error("cannot decode");
      if (img.depth() != CV_8U) img.convertTo(img, CV_8U, img.depth() == CV_16U ? 1.0 / 257 : 255.0);
      if (img.channels() == 4) cv::cvtColor(img, img, cv::COLOR_BGRA2BGR);
      else if (img.channels() == 2) cv::cvtColor(img, img, cv::COLOR_GRAY2BGR);  // unusual; treat as colour
      m.images[i] = img;
    } catch (const std::exception& e) {
      m.diagnostics.warning("", "texture " + std::to_string(i) + " unreadable for colour sampling: " + e.what());
    }
  }
  const std::size_t nt = mesh.triangleCount();
  m.box = mesh.bounds();
  // Grid cell: twice the mean triangle box diagonal, at most ~4 cells per triangle.
  double diagSum = 0;
  for (std::size_t t = 0; t < nt; ++t) {
    Box3 b;
    for (int k = 0; k < 3; ++k) b.extend(&mesh.positions[3 * std::size_t(mesh.indices[3 * t + k])]);
    diagSum += std::sqrt(dot(sub(V3(b.max), V3(b.min)), sub(V3(b.max), V3(b.min))));
  }
  if (nt == 0) return;
  m.cell = std::max(2.0 * diagSum / double(nt), 1e-6);
  for (;;) {
    double cells = 1;
    for (int i = 0; i < 3; ++i) {
      m.dims[i] = std::max(1, int(std::ceil((m.box.max[i] - m.box.min[i]) / m.cell)));
      cells *= m.dims[i];
    }
    if (cells <= 4.0 * double(nt) + 64) break;
    m.cell *= 1.5;
  }
  const std::size_t nc = std::size_t(m.dims[0]) * m.dims[1] * m.dims[2];
  std::vector<std::uint32_t> counts(nc + 1, 0);
  auto forCells = [&](std::size_t t, auto&& fn) {
    Box3 b;
    for (int k = 0; k < 3; ++k) b.extend(&mesh.positions[3 * std::size_t(mesh.indices[3 * t + k])]);
    const auto lo = m.cellOf(b.min), hi = m.cellOf(b.max);
    for (int z = lo[2]; z <= hi[2]; ++z)
      for (int y = lo[1]; y <= hi[1]; ++y)
        for (int x = lo[0]; x <= hi[0]; ++x) fn(m.cellIndex(x, y, z));
  };
  for (std::size_t t = 0; t < nt; ++t) forCells(t, [&](std::size_t c) { ++counts[c + 1]; });
  for (std::size_t c = 0; c < nc; ++c) counts[c + 1] += counts[c];
  m.cellStart = counts;
  m.cellTris.resize(counts[nc]);
  for (std::size_t t = 0; t < nt; ++t) forCells(t, [&](std::size_t c) { m.cellTris[counts[c]++] = std::uint32_t(t); });

  // Boundary edges: welded edges used by exactly one triangle.
  std::uint32_t nw = 0;
  const auto weld = detail::weldExact(mesh, nw);
  std::unordered_map<std::uint64_t, std::uint32_t> edgeUse;
  edgeUse.reserve(nt * 3);
  auto key = [&](std::size_t t, int e) {
    std::uint64_t a = weld[mesh.indices[3 * t + e]], b = weld[mesh.indices[3 * t + (e + 1) % 3]];
    if (a > b) std::swap(a, b);
    return (a << 32) | b;
  };
  for (std::size_t t = 0; t < nt; ++t)
    for (int e = 0; e < 3; ++e) ++edgeUse[key(t, e)];
  m.boundaryMask.assign(nt, 0);
  for (std::size_t t = 0; t < nt; ++t)
    for (int e = 0; e < 3; ++e)
      if (edgeUse[key(t, e)] == 1) m.boundaryMask[t] |= std::uint8_t(1u << e);
}

TileSampler::~TileSampler() {
  impl_.reset();  // the decoded textures and the grid
  detail::releaseFreedMemory();
}
TileSampler::TileSampler(TileSampler&&) noexcept = default;
TileSampler& TileSampler::operator=(TileSampler&&) noexcept = default;
const Mesh& TileSampler::mesh() const { return *impl_->mesh; }
const Diagnostics& TileSampler::diagnostics() const { return impl_->diagnostics; }
Box3 TileSampler::bounds() const { return impl_->box; }
const std::vector<std::uint8_t>& TileSampler::boundaryEdgeMask() const { return impl_->boundaryMask; }

bool TileSampler::colourAt(const SurfacePoint& p, Lab& out) const {
  const Mesh& mesh = *impl_->mesh;
  const std::uint32_t tex = detail::faceTex(mesh, p.triangle);
  if (tex == kNoTexture || tex >= impl_->images.size() || impl_->images[tex].empty() || !mesh.hasUvs()) return false;
  const cv::Mat& img = impl_->images[tex];
  double u = 0, v = 0;
  for (int k = 0; k < 3; ++k) {
    const std::size_t vi = mesh.indices[3 * std::size_t(p.triangle) + k];
    u += p.bary[k] * mesh.uvs[2 * vi];
    v += p.bary[k] * mesh.uvs[2 * vi + 1];
  }
  const double x = std::clamp(u * img.cols - 0.5, 0.0, double(img.cols - 1));
  const double y = std::clamp(v * img.rows - 0.5, 0.0, double(img.rows - 1));
  const int x0 = int(x), y0 = int(y);
  const int x1 = std::min(x0 + 1, img.cols - 1), y1 = std::min(y0 + 1, img.rows - 1);
  const double fx = x - x0, fy = y - y0;
  const int ch = img.channels();
  std::array<double, 3> c{};
  for (int k = 0; k < ch; ++k) {
    auto at = [&](int yy, int xx) { return double(img.ptr<std::uint8_t>(yy)[xx * ch + k]); };
    c[std::size_t(k)] = ((1 - fy) * ((1 - fx) * at(y0, x0) + fx * at(y0, x1)) + fy * ((1 - fx) * at(y1, x0) + fx * at(y1, x1))) / 255.0;
  }
  if (ch == 1) out = {greyToL(float(c[0])), 0.f, 0.f};
  else out = srgbToLab(float(c[2]), float(c[1]), float(c[0]));
  return true;
}

SurfacePoint TileSampler::inset(const SurfacePoint& p, float texels) const {
  const Mesh& mesh = *impl_->mesh;
  const std::uint32_t tex = detail::faceTex(mesh, p.triangle);
  if (texels <= 0 || tex == kNoTexture || tex >= impl_->images.size() || impl_->images[tex].empty() || !mesh.hasUvs())
    return p;
  const cv::Mat& img = impl_->images[tex];
  double du = 0, dv = 0;  // centroid minus point, in texels
  for (int k = 0; k < 3; ++k) {
    const std::size_t vi = mesh.indices[3 * std::size_t(p.triangle) + k];
    const double w = 1.0 / 3 - p.bary[std::size_t(k)];
    du += w * mesh.uvs[2 * vi] * img.cols;
    dv += w * mesh.uvs[2 * vi + 1] * img.rows;
  }
  const double d = std::hypot(du, dv);
  const float t = d > 0 ? float(std::min(0.5, texels / d)) : 0.f;
  SurfacePoint q = p;
  for (auto& b : q.bary) b = (1 - t) * b + t / 3.f;
  return q;
}

bool TileSampler::closestPoint(const V3& q, double maxDistance, SurfacePoint& out, double& distance) const {
  const Impl& m = *impl_;
  const Mesh& mesh = *m.mesh;
  if (m.cellTris.empty()) return false;
  for (int i = 0; i < 3; ++i)
    if (q[i] < m.box.min[i] - maxDistance || q[i] > m.box.max[i] + maxDistance) return false;
  const auto lo = m.cellOf({q[0] - maxDistance, q[1] - maxDistance, q[2] - maxDistance});
  const auto hi = m.cellOf({q[0] + maxDistance, q[1] + maxDistance, q[2] + maxDistance});
  double best = maxDistance * maxDistance;
  bool found = false;
  for (int z = lo[2]; z <= hi[2]; ++z)
    for (int y = lo[1]; y <= hi[1]; ++y)
      for (int x = lo[0]; x <= hi[0]; ++x) {
        const std::size_t c = m.cellIndex(x, y, z);
        for (std::uint32_t k = m.cellStart[c]; k < m.cellStart[c + 1]; ++k) {
          const std::uint32_t t = m.cellTris[k];
          const V3 a = detail::position(mesh, mesh.indices[3 * std::size_t(t)]);
          const V3 b = detail::position(mesh, mesh.indices[3 * std::size_t(t) + 1]);
          const V3 cc = detail::position(mesh, mesh.indices[3 * std::size_t(t) + 2]);
          const auto w = closestOnTriangle(q, a, b, cc);
          V3 p{};
          for (int i = 0; i < 3; ++i) p[i] = w[0] * a[i] + w[1] * b[i] + w[2] * cc[i];
          const V3 d = sub(p, q);
          const double d2 = dot(d, d);
          if (d2 < best || (!found && d2 <= best) || (d2 == best && t < out.triangle)) {
            best = d2;
            found = true;
            out.triangle = t;
            out.bary = {float(w[0]), float(w[1]), float(w[2])};
          }
        }
      }
  if (found) distance = std::sqrt(best);
  return found;
}

namespace {


// Samples from a's side; appends pairs with `a` on `from`, `b` on `to` (or swapped if `swapped`).
void sampleFrom(const TileSampler& from, const TileSampler& to, const BorderOptions& o, bool swapped,
                std::vector<BorderSample>& out) {
  const Mesh& mesh = from.mesh();
  const Box3 tb = to.bounds();
  const auto& mask = from.boundaryEdgeMask();
  const double tol = o.tolerance;
  const auto& toMask = to.boundaryEdgeMask();
  // A point whose closest point on `to` lies on to's boundary is beside `to`, not on it: only
  // edge samples (which sit on a shared boundary) may pair with such points.
  auto onToBoundary = [&](const SurfacePoint& q) {
    if (q.triangle >= toMask.size()) return false;
    for (int e = 0; e < 3; ++e)
      if (((toMask[q.triangle] >> e) & 1) && q.bary[std::size_t((e + 2) % 3)] < 1e-5f) return true;
    return false;
  };
  auto tryPoint = [&](const SurfacePoint& sp, bool interior) {
    V3 p{0, 0, 0};
    for (int k = 0; k < 3; ++k) {
      const V3 v = detail::position(mesh, mesh.indices[3 * std::size_t(sp.triangle) + k]);
      for (int i = 0; i < 3; ++i) p[i] += sp.bary[k] * v[i];
    }
    SurfacePoint other;
    double dist = 0;
    if (!to.closestPoint(p, tol, other, dist)) return;
    if (interior && onToBoundary(other)) return;
    BorderSample s;
    Lab ca, cb;
    const SurfacePoint fi = from.inset(sp, o.insetTexels), ti = to.inset(other, o.insetTexels);
    if (!from.colourAt(fi, ca) || !to.colourAt(ti, cb)) return;
    s.distance = float(dist);
    if (!swapped) s.a = sp, s.b = other, s.labA = ca, s.labB = cb;
    else s.a = other, s.b = sp, s.labA = cb, s.labB = ca;
    out.push_back(s);
  };
  for (std::size_t t = 0; t < mesh.triangleCount(); ++t) {
    Box3 b;
    for (int k = 0; k < 3; ++k) b.extend(&mesh.positions[3 * std::size_t(mesh.indices[3 * t + k])]);
    bool near = true;
    for (int i = 0; i < 3; ++i)
      if (b.max[i] < tb.min[i] - tol || b.min[i] > tb.max[i] + tol) near = false;
    if (!near) continue;
    for (int e = 0; e < 3; ++e) {
      if (!(t < mask.size() && (mask[t] >> e) & 1)) continue;
      for (float f : o.edgeFractions) {
        SurfacePoint sp;
        sp.triangle = std::uint32_t(t);
        sp.bary = {0, 0, 0};
        sp.bary[std::size_t(e)] = 1 - f;
        sp.bary[std::size_t((e + 1) % 3)] = f;
        tryPoint(sp, false);
      }
    }
    if (o.sampleTriangleCentroids) {
      SurfacePoint sp;
      sp.triangle = std::uint32_t(t);
      tryPoint(sp, true);
    }
  }
}

}  // namespace

BorderSamples sampleBorder(const TileSampler& a, const TileSampler& b, const BorderOptions& options) {
  BorderSamples r;
  const Box3 ba = a.bounds(), bb = b.bounds();
  for (int i = 0; i < 3; ++i)
    if (ba.empty() || bb.empty() || ba.max[i] < bb.min[i] - options.tolerance || ba.min[i] > bb.max[i] + options.tolerance)
      return r;
  sampleFrom(a, b, options, false, r.samples);
  sampleFrom(b, a, options, true, r.samples);
  return r;
}

BorderSamples sampleBorder(const Mesh& a, const Mesh& b, double tolerance, const BorderOptions& options) {
  BorderOptions o = options;
  o.tolerance = tolerance;
  return sampleBorder(TileSampler(a), TileSampler(b), o);
}

}  // namespace citylod::colour
