// Sampled Hausdorff distance: see hausdorff.h.
#include "stages/lod/hausdorff.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "stages/retexture/surface_query.h"

namespace citylod {

namespace {

/// splitmix64: a small, fully specified generator (identical sequences on every platform).
struct SplitMix {
  std::uint64_t s;
  std::uint64_t next() {
    std::uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform() { return double(next() >> 11) * 0x1.0p-53; }  ///< [0, 1)
};

double triangleArea(const Mesh& m, std::size_t f) {
  const auto* I = &m.indices[3 * f];
  const double* a = &m.positions[3 * std::size_t(I[0])];
  const double* b = &m.positions[3 * std::size_t(I[1])];
  const double* c = &m.positions[3 * std::size_t(I[2])];
  const double u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
  const double v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
  const double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
  return 0.5 * std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
}

constexpr std::uint32_t kVertexSample = ~0u;

/// The vertices used by a face (unless `only` is given), then `count` area-uniform points on the
/// faces (on those with only[f] set, when given). `faces`: the face of each point (kVertexSample
/// for a vertex).
std::vector<std::array<double, 3>> samplePoints(const Mesh& m, std::size_t count, std::uint64_t seed,
                                                std::vector<std::uint32_t>* faces = nullptr,
                                                const std::vector<char>* only = nullptr) {
  std::vector<std::array<double, 3>> pts;
  const std::size_t nf = m.triangleCount();
  if (nf == 0) return pts;
  pts.reserve(m.vertexCount() + count);
  if (!only) {
    std::vector<char> used(m.vertexCount(), 0);
    for (auto i : m.indices) used[i] = 1;
    for (std::size_t v = 0; v < m.vertexCount(); ++v)
      if (used[v]) pts.push_back({m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]});
    if (faces) faces->assign(pts.size(), kVertexSample);
  }
  std::vector<double> cum(nf);
  double total = 0;
  for (std::size_t f = 0; f < nf; ++f) cum[f] = total += (only && !(*only)[f]) ? 0.0 : triangleArea(m, f);
  if (!(total > 0)) return pts;
  SplitMix rng{seed};
  for (std::size_t i = 0; i < count; ++i) {
    const double r = rng.uniform() * total;
    const std::size_t f = std::min(std::size_t(std::upper_bound(cum.begin(), cum.end(), r) - cum.begin()), nf - 1);
    double u = rng.uniform(), v = rng.uniform();
    if (u + v > 1) u = 1 - u, v = 1 - v;
    const auto* I = &m.indices[3 * f];
    std::array<double, 3> p{};
    for (std::size_t k = 0; k < 3; ++k)
      p[k] = (1 - u - v) * m.positions[3 * std::size_t(I[0]) + k] + u * m.positions[3 * std::size_t(I[1]) + k] +
             v * m.positions[3 * std::size_t(I[2]) + k];
    pts.push_back(p);
    if (faces) faces->push_back(std::uint32_t(f));
  }
  return pts;
}

/// The indices of pts not divisible by `skipStride`, in Morton (Z-curve) order of their
/// positions over the points' bounding box (ties by index): neighbours in the list are
/// neighbours in space.
std::vector<std::uint32_t> mortonOrder(const std::vector<std::array<double, 3>>& pts, std::size_t skipStride) {
  double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
  for (const auto& p : pts)
    for (std::size_t k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], p[k]);
      hi[k] = std::max(hi[k], p[k]);
    }
  auto spread = [](std::uint64_t v) {  // 21 bits -> every third bit
    v &= 0x1FFFFFull;
    v = (v | v << 32) & 0x1F00000000FFFFull;
    v = (v | v << 16) & 0x1F0000FF0000FFull;
    v = (v | v << 8) & 0x100F00F00F00F00Full;
    v = (v | v << 4) & 0x10C30C30C30C30C3ull;
    v = (v | v << 2) & 0x1249249249249249ull;
    return v;
  };
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keyed;
  keyed.reserve(pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i) {
    if (i % skipStride == 0) continue;
    std::uint64_t code = 0;
    for (std::size_t k = 0; k < 3; ++k) {
      const double ext = hi[k] - lo[k];
      const double u = ext > 0 && std::isfinite(ext) ? (pts[i][k] - lo[k]) / ext : 0.0;
      const std::uint64_t q = std::isfinite(u) ? std::uint64_t(std::clamp(u, 0.0, 1.0) * double(0x1FFFFF)) : 0;
      code |= spread(q) << k;
    }
    keyed.push_back({code, std::uint32_t(i)});
  }
  std::sort(keyed.begin(), keyed.end());
  std::vector<std::uint32_t> order(keyed.size());
  for (std::size_t i = 0; i < keyed.size(); ++i) order[i] = keyed[i].second;
  return order;
}

constexpr std::size_t kStride = 16;

/// `far`: the distance of every point at least as far as every kStride-th point, -1 for the
/// others (known alike in both modes: maxOnly skips only points below that). `atLeast`: a
/// distance already reached (a second pass): points surely below it are skipped from the start.
SampledDistance measure(const std::vector<std::array<double, 3>>& pts, const Mesh& to, bool maxOnly,
                        std::vector<double>* far = nullptr, double atLeast = 0) {
  SampledDistance d;
  d.samples = pts.size();
  if (pts.empty()) return d;
  if (to.triangleCount() == 0) {
    d.max = d.mean = std::numeric_limits<double>::infinity();
    return d;
  }
  const retex::SurfaceIndex index(to);
  auto exact = [&](std::size_t i) {
    const retex::SurfaceHit h = index.closest(pts[i], std::numeric_limits<double>::infinity());
    return h.found() ? h.distance : std::numeric_limits<double>::infinity();
  };
  // Distances per point in parallel, then reduced in order: deterministic to the bit.
  std::vector<double> dist(pts.size());
  if (!maxOnly) {
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, pts.size(), 1024), [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t i = r.begin(); i != r.end(); ++i) dist[i] = exact(i);
    });
    double sum = 0;
    for (std::size_t i = 0; i < dist.size(); ++i) {
      if (dist[i] > d.max) d.max = dist[i], d.worst = pts[i];
      sum += dist[i];
    }
    d.mean = sum / double(pts.size());
    d.exact = pts.size();
    if (far) {
      double bound = 0;
      for (std::size_t k = 0; k * kStride < dist.size(); ++k) bound = std::max(bound, dist[k * kStride]);
      far->assign(dist.size(), -1.0);
      for (std::size_t i = 0; i < dist.size(); ++i)
        if (dist[i] >= bound) (*far)[i] = dist[i];
    }
    return d;
  }
  // Max only: every kStride-th sample exactly; their largest distance T is at most the max. A
  // sample with some face strictly closer than T is below the max and cannot be the first
  // sample at it: skipped. The face tried first is the one found for the previous sample in a
  // spatial (Morton) order, a plain point-triangle distance; then SurfaceIndex::anyWithin, a
  // query that stops at the first face closer than T; the rest exactly. Same max and worst as
  // measuring every sample.
  constexpr double kSkipped = -1;
  const std::size_t nFirst = (pts.size() + kStride - 1) / kStride;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nFirst, 256), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t k = r.begin(); k != r.end(); ++k) dist[k * kStride] = exact(k * kStride);
  });
  double bound = atLeast;
  for (std::size_t k = 0; k < nFirst; ++k) bound = std::max(bound, dist[k * kStride]);
  const std::vector<std::uint32_t> order = mortonOrder(pts, kStride);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, order.size(), 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    std::uint32_t cand = kNoTexture;
    for (std::size_t o = r.begin(); o != r.end(); ++o) {
      const std::size_t i = order[o];
      if (cand != kNoTexture && index.distanceToFace(pts[i], cand) < bound) {
        dist[i] = kSkipped;
        continue;
      }
      const std::uint32_t f = index.anyWithin(pts[i], bound);
      if (f != kNoTexture) {
        dist[i] = kSkipped;
        cand = f;
        continue;
      }
      const retex::SurfaceHit h = index.closest(pts[i], std::numeric_limits<double>::infinity());
      dist[i] = h.found() ? h.distance : std::numeric_limits<double>::infinity();
      if (h.found()) cand = h.face;
    }
  });
  for (std::size_t i = 0; i < dist.size(); ++i) {
    if (dist[i] == kSkipped) continue;
    ++d.exact;
    if (dist[i] > d.max) d.max = dist[i], d.worst = pts[i];
  }
  d.mean = std::numeric_limits<double>::quiet_NaN();
  if (far) {
    double stride = 0;
    for (std::size_t k = 0; k < nFirst; ++k) stride = std::max(stride, dist[k * kStride]);
    far->assign(dist.size(), -1.0);
    for (std::size_t i = 0; i < dist.size(); ++i)
      if (dist[i] != kSkipped && dist[i] >= stride) (*far)[i] = dist[i];
  }
  return d;
}

}  // namespace

SampledDistance sampledDistance(const Mesh& from, const Mesh& to, std::size_t samples, std::uint64_t seed, bool maxOnly) {
  std::vector<std::uint32_t> faces;
  std::vector<double> far;
  SampledDistance d = measure(samplePoints(from, samples, seed, &faces), to, maxOnly, &far);
  d.uniformMax = d.max;
  if (!(d.max > 0) || !std::isfinite(d.max)) return d;
  // Second pass: as many points again on the faces of the kHotPoints farthest area points (the
  // max of a simplified surface sits in a few small spots; a uniform sample of 20k points on a
  // Mars node missed them by up to 18%, more than the error's safety factor).
  constexpr std::size_t kHotPoints = 32;
  std::vector<std::uint32_t> order;
  for (std::size_t i = 0; i < faces.size(); ++i)
    if (faces[i] != kVertexSample && far[i] >= 0) order.push_back(std::uint32_t(i));
  if (order.empty()) return d;
  const std::size_t top = std::min(kHotPoints, order.size());
  std::partial_sort(order.begin(), order.begin() + std::ptrdiff_t(top), order.end(), [&](std::uint32_t a, std::uint32_t b) {
    return far[a] != far[b] ? far[a] > far[b] : a < b;
  });
  std::vector<char> hot(from.triangleCount(), 0);
  for (std::size_t k = 0; k < top; ++k) hot[faces[order[k]]] = 1;
  const SampledDistance e = measure(samplePoints(from, samples, seed ^ 0x2545F4914F6CDD1Dull, nullptr, &hot), to, true, nullptr, d.max);
  if (e.max > d.max) d.max = e.max, d.worst = e.worst;
  d.refined = e.samples;
  return d;
}

HausdorffResult sampledHausdorff(const Mesh& a, const Mesh& b, std::size_t samples, std::uint64_t seed, bool maxOnly) {
  HausdorffResult r;
  r.forward = sampledDistance(a, b, samples, seed, maxOnly);
  r.backward = sampledDistance(b, a, samples, seed ^ 0x5DEECE66Dull, maxOnly);
  return r;
}

}  // namespace citylod
