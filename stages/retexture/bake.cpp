// Step 4 of retexture(): the bake (steps.h). Every texel within min(1, gutter/2) of a chart
// triangle gets the colour of the finer mesh at the point it stands for: ray along the face
// normal, both ways, nearest same-facing hit; closest point as fallback; area-filtered in the
// finer texture (TextureSampler::sampleFootprint). Reused charts with bakeReusedFromSource: a
// texel whose source UV lands on its own source chart's texels takes the source colour directly.
#include <algorithm>
#include <cmath>

#include <tbb/parallel_for.h>

#include "stages/retexture/steps.h"

namespace citylod::retex::steps {

namespace {

struct TexelJob {
  std::uint32_t page, x, y, face;
  float b1, b2;
  std::uint32_t tri;  ///< chart-local triangle (b1, b2 refer to its corners 1 and 2)
};

/// Per chart, the texels to bake (within `radius` of one of its triangles, the nearest
/// triangle's unclamped barycentrics) and the number of texels whose centre is inside one.
void texelJobs(const std::vector<Chart>& charts, const Layout& layout, double radius,
               std::vector<std::vector<TexelJob>>& jobs, std::vector<std::uint64_t>& inside) {
  const pack::PackResult& packed = layout.packed;
  jobs.assign(charts.size(), {});
  inside.assign(charts.size(), 0);
  tbb::parallel_for(std::size_t(0), charts.size(), [&](std::size_t ci) {
    const Chart& c = charts[ci];
    const auto& uv = layout.pageUv[ci];
    const auto& ps = packed.pageSizes[packed.placements[ci].page];
    float lo[2] = {1e30f, 1e30f}, hi[2] = {-1e30f, -1e30f};
    for (const auto& p : uv)
      for (int k = 0; k < 2; ++k) {
        lo[k] = std::min(lo[k], p[std::size_t(k)]);
        hi[k] = std::max(hi[k], p[std::size_t(k)]);
      }
    const int x0 = std::max(0, int(std::floor(lo[0] - float(radius))) - 1);
    const int y0 = std::max(0, int(std::floor(lo[1] - float(radius))) - 1);
    const int x1 = std::min(ps[0] - 1, int(std::ceil(hi[0] + float(radius))) + 1);
    const int y1 = std::min(ps[1] - 1, int(std::ceil(hi[1] + float(radius))) + 1);
    if (x1 < x0 || y1 < y0) return;
    const int W = x1 - x0 + 1, H = y1 - y0 + 1;
    struct Best {
      float dist = 1e30f;
      std::uint32_t tri = kNoTexture;
      float b1 = 0, b2 = 0;
    };
    std::vector<Best> best(std::size_t(W) * std::size_t(H));
    for (std::size_t t = 0; t < c.tris.size(); ++t) {
      const auto& tr = c.tris[t];
      const double a[3] = {uv[tr[0]][0], uv[tr[0]][1], 0}, b[3] = {uv[tr[1]][0], uv[tr[1]][1], 0},
                   d[3] = {uv[tr[2]][0], uv[tr[2]][1], 0};
      const double den = (b[0] - a[0]) * (d[1] - a[1]) - (d[0] - a[0]) * (b[1] - a[1]);
      if (!(std::abs(den) > 1e-12)) continue;
      // Edge lengths, for the distance to an edge's line: a texel farther than radius from the
      // line of an edge it lies outside of is farther than radius from the triangle (skipped
      // without the exact test; the margin covers rounding).
      auto len = [](const double* u, const double* v) { return std::sqrt((v[0] - u[0]) * (v[0] - u[0]) + (v[1] - u[1]) * (v[1] - u[1])); };
      const double lenAB = len(a, b), lenAD = len(a, d), lenBD = len(b, d);
      const double far = radius + 1e-6;
      const int bx0 = std::max(x0, int(std::floor(std::min({a[0], b[0], d[0]}) - radius)));
      const int bx1 = std::min(x1, int(std::ceil(std::max({a[0], b[0], d[0]}) + radius)));
      const int by0 = std::max(y0, int(std::floor(std::min({a[1], b[1], d[1]}) - radius)));
      const int by1 = std::min(y1, int(std::ceil(std::max({a[1], b[1], d[1]}) + radius)));
      for (int y = by0; y <= by1; ++y)
        for (int x = bx0; x <= bx1; ++x) {
          const double p[3] = {x + 0.5, y + 0.5, 0};
          // Unclamped barycentrics (planar extrapolation outside the triangle).
          const double n1 = (p[0] - a[0]) * (d[1] - a[1]) - (d[0] - a[0]) * (p[1] - a[1]);
          const double n2 = (b[0] - a[0]) * (p[1] - a[1]) - (p[0] - a[0]) * (b[1] - a[1]);
          const double l1 = n1 / den;
          const double l2 = n2 / den;
          double dist = 0;
          if (l1 < 0 || l2 < 0 || l1 + l2 > 1) {
            if (l1 < 0 && std::abs(n1) >= far * lenAD) continue;
            if (l2 < 0 && std::abs(n2) >= far * lenAB) continue;
            if (l1 + l2 > 1 && std::abs((d[0] - b[0]) * (p[1] - b[1]) - (d[1] - b[1]) * (p[0] - b[0])) >= far * lenBD) continue;
            const auto cb = retex::closestOnTriangle(p, a, b, d);
            const double qx = (1 - cb[0] - cb[1]) * a[0] + cb[0] * b[0] + cb[1] * d[0] - p[0];
            const double qy = (1 - cb[0] - cb[1]) * a[1] + cb[0] * b[1] + cb[1] * d[1] - p[1];
            dist = std::sqrt(qx * qx + qy * qy);
            if (dist >= radius) continue;
          }
          Best& bb = best[std::size_t(y - y0) * std::size_t(W) + std::size_t(x - x0)];
          if (float(dist) < bb.dist) {
            bb = {float(dist), std::uint32_t(t), float(l1), float(l2)};
          }
        }
    }
    const std::uint32_t page = packed.placements[ci].page;
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        const Best& bb = best[std::size_t(y) * std::size_t(W) + std::size_t(x)];
        if (bb.tri == kNoTexture) continue;
        if (bb.dist == 0) ++inside[ci];
        jobs[ci].push_back({page, std::uint32_t(x + x0), std::uint32_t(y + y0), c.faces[bb.tri], bb.b1, bb.b2, bb.tri});
      }
  });
}

/// The finer faces of every source chart that a reused chart keeps (CSR: faces of chart k are
/// faces[start[k] .. start[k + 1])); empty when no chart is baked from its source.
struct SourceFaces {
  std::vector<std::uint32_t> start, faces;
};

SourceFaces sourceChartFaces(const Finer& fi, const std::vector<Chart>& charts) {
  SourceFaces r;
  auto& srcStart = r.start;
  auto& srcFaces = r.faces;
  const auto& sourceChart = fi.sourceChart;
  const Mesh& finer = fi.mesh;
  std::vector<std::uint8_t> used(fi.sourceCharts, 0);
  for (const auto& c : charts)
    if (c.reused) used[c.sourceChart] = 1;
  srcStart.assign(fi.sourceCharts + 1, 0);
  for (std::size_t f = 0; f < finer.triangleCount(); ++f)
    if (used[sourceChart[f]]) ++srcStart[sourceChart[f] + 1];
  for (std::size_t k = 0; k < fi.sourceCharts; ++k) srcStart[k + 1] += srcStart[k];
  srcFaces.resize(srcStart.back());
  std::vector<std::uint32_t> fill(srcStart.begin(), srcStart.end() - 1);
  for (std::size_t f = 0; f < finer.triangleCount(); ++f)
    if (used[sourceChart[f]]) srcFaces[fill[sourceChart[f]]++] = std::uint32_t(f);
  return r;
}

/// A reused chart's own source texels: a mask over its source chart's UV box (source-texture
/// texels; a texel centre within ~0.7 texel of one of that chart's faces, as the sampler's
/// padding mask). Empty mask when the box is empty or too large.
struct SourceMask {
  int x0 = 0, y0 = 0, w = 0, h = 0;
  std::vector<std::uint8_t> mask;
};

SourceMask sourceMask(const Finer& fi, const SourceFaces& src, const Chart& ch) {
  SourceMask r;
  int &mx0 = r.x0, &my0 = r.y0, &mw = r.w, &mh = r.h;
  std::vector<std::uint8_t>& mask = r.mask;
  const Mesh& finer = fi.mesh;
  const auto& srcStart = src.start;
  const auto& srcFaces = src.faces;
  const int sw = fi.sampler.images()[ch.sourceTexture].cols, sh = fi.sampler.images()[ch.sourceTexture].rows;
  double lo[2] = {1e300, 1e300}, hi[2] = {-1e300, -1e300};
  for (std::uint32_t k = srcStart[ch.sourceChart]; k < srcStart[ch.sourceChart + 1]; ++k)
    for (int c = 0; c < 3; ++c) {
      const std::uint32_t v = finer.indices[3 * std::size_t(srcFaces[k]) + std::size_t(c)];
      lo[0] = std::min(lo[0], double(finer.uvs[2 * std::size_t(v)]) * sw);
      hi[0] = std::max(hi[0], double(finer.uvs[2 * std::size_t(v)]) * sw);
      lo[1] = std::min(lo[1], double(finer.uvs[2 * std::size_t(v) + 1]) * sh);
      hi[1] = std::max(hi[1], double(finer.uvs[2 * std::size_t(v) + 1]) * sh);
    }
  mx0 = std::max(0, int(std::floor(lo[0])) - 1);
  my0 = std::max(0, int(std::floor(lo[1])) - 1);
  mw = std::min(sw - 1, int(std::ceil(hi[0])) + 1) - mx0 + 1;
  mh = std::min(sh - 1, int(std::ceil(hi[1])) + 1) - my0 + 1;
  if (mw > 0 && mh > 0 && double(mw) * mh <= 16e6) {
    mask.assign(std::size_t(mw) * std::size_t(mh), 0);
    for (std::uint32_t k = srcStart[ch.sourceChart]; k < srcStart[ch.sourceChart + 1]; ++k) {
      double P[3][3];
      for (int c = 0; c < 3; ++c) {
        const std::uint32_t v = finer.indices[3 * std::size_t(srcFaces[k]) + std::size_t(c)];
        P[c][0] = double(finer.uvs[2 * std::size_t(v)]) * sw - mx0;
        P[c][1] = double(finer.uvs[2 * std::size_t(v) + 1]) * sh - my0;
        P[c][2] = 0;
      }
      const int bx0 = std::max(0, int(std::floor(std::min({P[0][0], P[1][0], P[2][0]}) - 1)));
      const int bx1 = std::min(mw - 1, int(std::ceil(std::max({P[0][0], P[1][0], P[2][0]}) + 1)));
      const int by0 = std::max(0, int(std::floor(std::min({P[0][1], P[1][1], P[2][1]}) - 1)));
      const int by1 = std::min(mh - 1, int(std::ceil(std::max({P[0][1], P[1][1], P[2][1]}) + 1)));
      for (int y = by0; y <= by1; ++y)
        for (int x = bx0; x <= bx1; ++x) {
          auto& m = mask[std::size_t(y) * std::size_t(mw) + std::size_t(x)];
          if (m) continue;
          const double q[3] = {x + 0.5, y + 0.5, 0};
          const auto b = retex::closestOnTriangle(q, P[0], P[1], P[2]);
          const double qx = (1 - b[0] - b[1]) * P[0][0] + b[0] * P[1][0] + b[1] * P[2][0] - q[0];
          const double qy = (1 - b[0] - b[1]) * P[0][1] + b[0] * P[1][1] + b[1] * P[2][1] - q[1];
          if (qx * qx + qy * qy < 0.5) m = 1;
        }
    }
  }
  return r;
}

/// The ray / closest-point bake of one texel into the page buffers; false when nothing was
/// found or the hit face has no texture. `fellBack`: no ray hit was accepted.
/// `reach`: how far a ray may travel (metres).
bool bakeTexel(const Mesh& S, const Finer& fi, const Chart& ch, const std::vector<std::array<float, 2>>& q,
               const TexelJob& job, double reach, int taps, std::vector<float>& rgbPage, std::vector<float>& wgtPage,
               int pageWidth, bool& fellBack) {
  const Mesh& finer = fi.mesh;
  const auto* I = &S.indices[3 * std::size_t(job.face)];
  const V3 a = pos(S, I[0]), b = pos(S, I[1]), c = pos(S, I[2]);
  const double b1 = job.b1, b2 = job.b2, b0 = 1 - b1 - b2;
  const V3 p{b0 * a[0] + b1 * b[0] + b2 * c[0], b0 * a[1] + b1 * b[1] + b2 * c[1], b0 * a[2] + b1 * b[2] + b2 * c[2]};
  V3 n = cross(sub(b, a), sub(c, a));
  const double ln = norm(n);
  SurfaceHit hit;
  bool rayHit = false;
  if (ln > 0) {
    n = {n[0] / ln, n[1] / ln, n[2] / ln};
    SurfaceHit bestRay;
    for (int sgn = -1; sgn <= 1; sgn += 2) {
      const V3 dir{sgn * n[0], sgn * n[1], sgn * n[2]};
      // The second ray only matters if it hits strictly nearer than the first accepted hit:
      // it need not travel past it (the nearest hit within the shorter reach is the same hit,
      // the BVH nodes holding it are never culled; a hit beyond it would lose anyway).
      const SurfaceHit h = fi.index.ray(p, dir, bestRay.found() ? std::min(reach, bestRay.t) : reach);
      if (!h.found()) continue;
      // Only surfaces facing the same way as the simplified face.
      if (dot(faceNormalArea(finer, h.face), n) <= 0) continue;
      if (!bestRay.found() || h.distance < bestRay.distance) bestRay = h;
    }
    if (bestRay.found()) {
      hit = bestRay;
      rayHit = true;
    }
  }
  if (!rayHit) hit = fi.closest(p);
  if (!hit.found()) return false;
  if (!rayHit) fellBack = true;
  // The texel's sides in 3D (page x and y through the face's affine map), for the
  // area-filtered lookup over its footprint in the finer texture.
  V3 ex{0, 0, 0}, ey{0, 0, 0};
  if (taps > 1) {
    const auto& tr = ch.tris[job.tri];
    const double bx1 = double(q[tr[1]][0]) - q[tr[0]][0], by1 = double(q[tr[1]][1]) - q[tr[0]][1];
    const double bx2 = double(q[tr[2]][0]) - q[tr[0]][0], by2 = double(q[tr[2]][1]) - q[tr[0]][1];
    const double d = bx1 * by2 - bx2 * by1;
    if (std::abs(d) > 1e-12) {
      const V3 ab = sub(b, a), ac = sub(c, a);
      for (std::size_t k = 0; k < 3; ++k) {
        ex[k] = (ab[k] * by2 - ac[k] * by1) / d;
        ey[k] = (ac[k] * bx1 - ab[k] * bx2) / d;
      }
    }
  }
  std::array<float, 3> col{0, 0, 0};
  if (!fi.sampler.sampleFootprint(hit.face, hit.b1, hit.b2, ex, ey, taps, col)) return false;
  const std::size_t idx = std::size_t(job.y) * std::size_t(pageWidth) + job.x;
  for (int k = 0; k < 3; ++k) rgbPage[3 * idx + std::size_t(k)] = col[std::size_t(k)];
  wgtPage[idx] = 1;
  return true;
}

}  // namespace

BakedPages bakePages(const Mesh& simplified, const Finer& finer, const std::vector<Chart>& charts,
                     const Layout& layout, const std::vector<double>& faceDistance, const RetextureOptions& options) {
  BakedPages r;
  const pack::PackResult& packed = layout.packed;
  const std::size_t nPages = packed.pageSizes.size();
  const int gutter = std::max(1, options.gutter);
  const double radius = std::min(1.0, 0.5 * gutter) - 1e-3;  // texels around a chart that get baked
  std::vector<std::vector<TexelJob>> jobs;
  std::vector<std::uint64_t> inside;
  texelJobs(charts, layout, radius, jobs, inside);
  // Page buffers.
  auto& rgb = r.rgb;
  auto& wgt = r.wgt;
  rgb.resize(nPages);
  wgt.resize(nPages);
  for (std::size_t p = 0; p < nPages; ++p) {
    const std::size_t n = std::size_t(packed.pageSizes[p][0]) * std::size_t(packed.pageSizes[p][1]);
    rgb[p].assign(3 * n, 0.f);
    wgt[p].assign(n, 0.f);
  }
  // Direct bake of reused charts: the finer faces of each reused source chart (CSR). A texel of
  // a reused chart whose source UV lands on a texel of its own source chart takes the bilinear
  // source colour there, without a surface query; the other texels take the rays.
  SourceFaces src;
  if (options.bakeReusedFromSource) src = sourceChartFaces(finer, charts);
  std::vector<std::uint8_t> direct;  // per job: baked from the source texture
  // Which corner of a chart-local triangle is which simplified vertex: bary (b1, b2) refer to
  // corners 1 and 2 of the face as stored in the simplified mesh (buildLocal keeps the order).
  std::vector<std::size_t> jobStart(charts.size() + 1, 0);
  for (std::size_t i = 0; i < charts.size(); ++i) jobStart[i + 1] = jobStart[i] + jobs[i].size();
  std::vector<std::uint8_t> fellBack(jobStart.back(), 0);
  direct.assign(jobStart.back(), 0);
  tbb::parallel_for(std::size_t(0), charts.size(), [&](std::size_t ci) {
    const Chart& ch = charts[ci];
    const bool fromSource = ch.reused && !src.start.empty();
    const SourceMask m = fromSource ? sourceMask(finer, src, ch) : SourceMask{};
    const double sw = fromSource ? finer.sampler.images()[ch.sourceTexture].cols : 1;
    const double sh = fromSource ? finer.sampler.images()[ch.sourceTexture].rows : 1;
    for (std::size_t j = 0; j < jobs[ci].size(); ++j) {
      const TexelJob& job = jobs[ci][j];
      const int pageWidth = packed.pageSizes[job.page][0];
      if (!m.mask.empty()) {
        const auto& tr = ch.tris[job.tri];
        const double b1 = job.b1, b2 = job.b2, b0 = 1 - b1 - b2;
        const V2 &A = ch.sourceUv[tr[0]], &B = ch.sourceUv[tr[1]], &C = ch.sourceUv[tr[2]];
        const double su = b0 * A[0] + b1 * B[0] + b2 * C[0], sv = b0 * A[1] + b1 * B[1] + b2 * C[1];
        const double fx = std::floor(su) - m.x0, fy = std::floor(sv) - m.y0;
        if (fx >= 0 && fy >= 0 && fx < m.w && fy < m.h && m.mask[std::size_t(fy) * std::size_t(m.w) + std::size_t(fx)]) {
          std::array<float, 3> col{0, 0, 0};
          finer.sampler.sampleUv(ch.sourceTexture, su / sw, sv / sh, col);
          const std::size_t idx = std::size_t(job.y) * std::size_t(pageWidth) + job.x;
          for (int k = 0; k < 3; ++k) rgb[job.page][3 * idx + std::size_t(k)] = col[std::size_t(k)];
          wgt[job.page][idx] = 1;
          direct[jobStart[ci] + j] = 1;
          continue;
        }
      }
      bool fell = false;
      const double reach = 2 * faceDistance[job.face] + options.rayReachTexels / layout.density;
      bakeTexel(simplified, finer, ch, layout.pageUv[ci], job, reach, options.bakeFootprintTaps, rgb[job.page],
                wgt[job.page], pageWidth, fell);
      if (fell) fellBack[jobStart[ci] + j] = 1;
    }
  });
  for (auto f : fellBack) r.closestPointFallbacks += f;
  for (auto d : direct) r.directTexels += d;
  for (const auto& j : jobs) r.bakedTexels += j.size();
  for (auto v : inside) r.insideTexels += v;
  return r;
}

}  // namespace citylod::retex::steps
