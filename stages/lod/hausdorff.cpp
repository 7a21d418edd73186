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

/// The vertices used by a face, then `count` area-uniform points on the faces.
std::vector<std::array<double, 3>> samplePoints(const Mesh& m, std::size_t count, std::uint64_t seed) {
  std::vector<std::array<double, 3>> pts;
  const std::size_t nf = m.triangleCount();
  if (nf == 0) return pts;
  std::vector<char> used(m.vertexCount(), 0);
  for (auto i : m.indices) used[i] = 1;
  pts.reserve(m.vertexCount() + count);
  for (std::size_t v = 0; v < m.vertexCount(); ++v)
    if (used[v]) pts.push_back({m.positions[3 * v], m.positions[3 * v + 1], m.positions[3 * v + 2]});
  std::vector<double> cum(nf);
  double total = 0;
  for (std::size_t f = 0; f < nf; ++f) cum[f] = total += triangleArea(m, f);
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
  }
  return pts;
}

SampledDistance measure(const std::vector<std::array<double, 3>>& pts, const Mesh& to) {
  SampledDistance d;
  d.samples = pts.size();
  if (pts.empty()) return d;
  if (to.triangleCount() == 0) {
    d.max = d.mean = std::numeric_limits<double>::infinity();
    return d;
  }
  const retex::SurfaceIndex index(to);
  // Distances per point in parallel, then reduced in order: deterministic to the bit.
  std::vector<double> dist(pts.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, pts.size(), 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      const retex::SurfaceHit h = index.closest(pts[i], std::numeric_limits<double>::infinity());
      dist[i] = h.found() ? h.distance : std::numeric_limits<double>::infinity();
    }
  });
  double sum = 0;
  for (std::size_t i = 0; i < dist.size(); ++i) {
    if (dist[i] > d.max) d.max = dist[i], d.worst = pts[i];
    sum += dist[i];
  }
  d.mean = sum / double(pts.size());
  return d;
}

}  // namespace

SampledDistance sampledDistance(const Mesh& from, const Mesh& to, std::size_t samples, std::uint64_t seed) {
  return measure(samplePoints(from, samples, seed), to);
}

HausdorffResult sampledHausdorff(const Mesh& a, const Mesh& b, std::size_t samples, std::uint64_t seed) {
  HausdorffResult r;
  r.forward = sampledDistance(a, b, samples, seed);
  r.backward = sampledDistance(b, a, samples, seed ^ 0x5DEECE66Dull);
  return r;
}

}  // namespace citylod
